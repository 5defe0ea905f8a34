"""proxima's actor in Python: steps Gymnasium environments with the policy the Rust learner
broadcasts and publishes rollouts in the wire format of ``proxima-protocol``.

# Layout
- ``wire``: the ``#[repr(C)]`` headers and messages, the rollout payload's sections.
- ``spec``: the run spec and its bincode 2 codec.
- ``run``: a run's iceoryx2 isolation (prefix, root), nodes, leaving a run.
- ``services``: service names and settings, the ports an actor uses.
- ``policy``: the network's parameter layout, forward pass and distributions in numpy.
- ``envs``: Gymnasium vector environments (SAME_STEP autoreset), spaces, action conversion.
- ``collect``: stepping the environments into a rollout's sections.
- ``actor``: the actor process's driver; ``__main__`` its command line.
- ``evaluator``: greedy evaluation for Python-only environments (proposed services), and of
  checkpoints on Gymnasium's own environments.
- ``describe``: an environment's spaces, time limit and threshold as JSON, for the learner.
- ``bench``: steps/s of one actor and where its time goes.
"""

import os as _os

# One thread per process, as the Rust actors: a run's processes share the machine's cores,
# and OpenBLAS's threads spin (a 128 x 128 matmul took milliseconds instead of microseconds
# beside a busy core). Set before numpy is first imported; an explicit setting wins.
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    _os.environ.setdefault(_var, "1")
