"""Reads TensorBoard log folders with TensorBoard's own EventAccumulator (the loader behind
`tensorboard --logdir`) and prints on stdout, as one JSON object, what it sees:

    {"<dir>": {"file_version": 2.0, "tags": [...],
               "scalars": {"<tag>": [[step, wall_time_bits, value_bits], ...]}}}

The wall time and the value are given as the bit patterns of their float64 and float32, so
that the Rust side compares them exactly (NaN and -0.0 included).

Usage: python read_tensorboard.py DIR [DIR ...]   (tensorboard/tests/tensorboard_reader.rs)
"""

import json
import struct
import sys

try:
    from tensorboard.backend.event_processing.event_accumulator import (
        SCALARS,
        EventAccumulator,
    )
except ImportError as e:
    sys.exit(f"read_tensorboard.py: cannot import tensorboard ({e}); pip install tensorboard")


def bits64(x):
    return struct.unpack("<Q", struct.pack("<d", x))[0]


def bits32(x):
    return struct.unpack("<I", struct.pack("<f", x))[0]


out = {}
for d in sys.argv[1:]:
    # size_guidance 0: keep every scalar (the default samples 10,000 per tag).
    ea = EventAccumulator(d, size_guidance={SCALARS: 0})
    ea.Reload()
    tags = sorted(ea.Tags()["scalars"])
    out[d] = {
        "file_version": ea.file_version,
        "tags": tags,
        "scalars": {
            t: [[e.step, bits64(e.wall_time), bits32(e.value)] for e in ea.Scalars(t)]
            for t in tags
        },
    }
print(json.dumps(out))
