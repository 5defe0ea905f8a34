"""Python reference systems ("peers") for proxima's benchmark: one training run.

    scripts/peers --system tutorial|sb3|cleanrl --seed S [--env-id CartPole-v1] [--max-steps N]
                  [--eval-every N] [--eval-episodes 100] [--threshold T]

tutorial and cleanrl train CartPole-v1 only; sb3 trains any of the five classic-control
tasks with rl-baselines3-zoo's PPO hyperparameters (ZOO_PPO below).

Trains one run and prints exactly one JSON line on stdout; progress goes to stderr. Exit 0
whether or not the run solved the task, 1 (with a one-line message) on a failure, 2 on bad
arguments. What each system is, the hyperparameters and the timing rules: README.md here.
"""

import argparse
import json
import random
import sys
import time

SYSTEMS = ("tutorial", "sb3", "cleanrl")
ENV_ID = "CartPole-v1"

# Solved thresholds, as proxima's presets use them: Gymnasium's reward_threshold, and -200
# for Pendulum-v1, which has none (proxima's choice).
THRESHOLDS = {
    "CartPole-v1": 475.0,
    "Acrobot-v1": -100.0,
    "MountainCar-v0": -110.0,
    "MountainCarContinuous-v0": 90.0,
    "Pendulum-v1": -200.0,
    "InvertedPendulum-v5": 950.0,
}

# rl-baselines3-zoo hyperparams/ppo.yml, the entries of these five tasks, value for value
# (checked against the repository's file; unchanged between its 2022 and 2024 versions).
# Keys the zoo does not set are SB3's PPO defaults. "lin_x" is the zoo's linear schedule.
# normalize: True is the zoo's VecNormalize(env, gamma=gamma): observations and rewards.
ZOO_PPO = {
    "CartPole-v1": dict(
        n_envs=8, n_timesteps=100_000, n_steps=32, batch_size=256, gae_lambda=0.8,
        gamma=0.98, n_epochs=20, ent_coef=0.0, learning_rate="lin_0.001",
        clip_range="lin_0.2",
    ),
    "Acrobot-v1": dict(
        normalize=True, n_envs=16, n_timesteps=1_000_000, n_steps=256, gae_lambda=0.94,
        gamma=0.99, n_epochs=4, ent_coef=0.0,
    ),
    "MountainCar-v0": dict(
        normalize=True, n_envs=16, n_timesteps=1_000_000, n_steps=16, gae_lambda=0.98,
        gamma=0.99, n_epochs=4, ent_coef=0.0,
    ),
    "MountainCarContinuous-v0": dict(
        normalize=True, n_envs=1, n_timesteps=20_000, batch_size=256, n_steps=8,
        gamma=0.9999, learning_rate=7.77e-05, ent_coef=0.00429, clip_range=0.1, n_epochs=10,
        gae_lambda=0.9, max_grad_norm=5, vf_coef=0.19, use_sde=True,
        policy_kwargs=dict(log_std_init=-3.29, ortho_init=False),
    ),
    "Pendulum-v1": dict(
        n_envs=4, n_timesteps=100_000, n_steps=1024, gae_lambda=0.95, gamma=0.9,
        n_epochs=10, ent_coef=0.0, learning_rate=1e-3, clip_range=0.2, use_sde=True,
        sde_sample_freq=4,
    ),
    # The zoo's InvertedPendulum-v3 entry (its tuned MuJoCo set; the zoo keeps the same
    # values for later versions of the task), run on Gymnasium's v5.
    "InvertedPendulum-v5": dict(
        normalize=True, n_envs=1, n_timesteps=1_000_000, batch_size=64, n_steps=32,
        gamma=0.999, learning_rate=0.000222425, ent_coef=1.37976e-07, clip_range=0.4,
        n_epochs=5, gae_lambda=0.9, max_grad_norm=0.3, vf_coef=0.19816,
    ),
}

# Environment steps between solved checks for sb3 (the check runs at the first rollout end
# at or past each multiple): about one proxima update's worth on each task, and about one
# SB3 rollout where that is longer (Acrobot 16 x 256, Pendulum 4 x 1024).
EVAL_EVERY = {
    "CartPole-v1": 1024,
    "Acrobot-v1": 4096,
    "MountainCar-v0": 4096,
    "MountainCarContinuous-v0": 1024,
    "Pendulum-v1": 4096,
    "InvertedPendulum-v5": 1024,
}


def log(msg):
    print(f"peers: {msg}", file=sys.stderr, flush=True)


class Clock:
    """Training wall time: a perf_counter stopwatch that can be paused around evaluations."""

    def __init__(self):
        self.total = 0.0
        self.since = None
        # CPU time of this process over the same intervals (progress output only: on a busy
        # machine it shows how much of the wall time the run actually got).
        self.cpu_total = 0.0
        self.cpu_since = None

    def start(self):
        if self.since is None:
            self.since = time.perf_counter()
            self.cpu_since = time.process_time()

    def stop(self):
        if self.since is not None:
            self.total += time.perf_counter() - self.since
            self.cpu_total += time.process_time() - self.cpu_since
            self.since = None

    def seconds(self):
        extra = 0.0 if self.since is None else time.perf_counter() - self.since
        return self.total + extra


class Judge:
    """The solved check shared by all systems.

    `maybe_evaluate(env_steps, greedy)` is called by each system where its policy has just
    changed (after an update); when `env_steps` has reached the next multiple of
    `eval_every`, it pauses the training clock, plays `episodes` fresh greedy episodes at
    once and records the outcome. Episode seeds start far above every training seed and
    differ between evaluations.

    With `confirm` > 0 an evaluation that reaches the threshold is followed by `confirm`
    further fresh episodes, and the run counts as solved only when they average the
    threshold too (proxima's fast preset's rule: `confirm_episodes`); training goes on
    otherwise. The first evaluation that reached the threshold is recorded either way
    (`first_pass_*`).
    """

    def __init__(
        self, gym, torch, seed, eval_every, episodes, threshold, system, env_id=ENV_ID, confirm=0
    ):
        self.torch = torch
        self.env_id = env_id
        self.confirm = confirm
        self.confirms = 0
        self.first_pass_steps = None
        self.first_pass_seconds = None
        self.confirm_mean = None
        self.eval_every = eval_every
        self.threshold = threshold
        self.system = system
        self.next_at = eval_every
        self.seed_base = 1_000_000_000 + seed * 1_000_000
        # Created once, before the training clock starts.
        self.envs = [gym.make(env_id, disable_env_checker=True) for _ in range(episodes)]
        # Discrete actions are stepped as ints, Box actions as float32 arrays of its shape.
        space = self.envs[0].action_space
        self.box_shape = getattr(space, "shape", None) if not hasattr(space, "n") else None
        self.clock = Clock()
        self.evals = 0
        self.eval_seconds = 0.0
        self.solved = False
        self.solved_steps = None
        self.solved_seconds = None
        self.best_mean = None
        self.last_mean = None

    def due(self, env_steps):
        return not self.solved and env_steps >= self.next_at

    def maybe_evaluate(self, env_steps, greedy):
        """Returns True when the run is solved (now or earlier)."""
        if self.solved:
            return True
        if env_steps < self.next_at:
            return False
        was_running = self.clock.since is not None
        self.clock.stop()
        train_seconds = self.clock.seconds()
        t0 = time.perf_counter()
        mean = self._play(greedy, self.evals)
        self.eval_seconds += time.perf_counter() - t0
        self.evals += 1
        self.last_mean = mean
        if self.best_mean is None or mean > self.best_mean:
            self.best_mean = mean
        while self.next_at <= env_steps:
            self.next_at += self.eval_every
        log(f"{self.system}: {env_steps} steps, {train_seconds:.2f} s: greedy mean {mean:.1f}")
        if mean >= self.threshold and self.first_pass_steps is None:
            self.first_pass_steps = env_steps
            self.first_pass_seconds = train_seconds
        if mean >= self.threshold and self.confirm > 0:
            t0 = time.perf_counter()
            # Far from the evaluations' seeds (those use base + k * episodes, k < 5000).
            first = self.seed_base + 500_000 + self.confirms * self.confirm
            self.confirm_mean = self._play_seeds(greedy, range(first, first + self.confirm))
            self.eval_seconds += time.perf_counter() - t0
            self.confirms += 1
            log(f"{self.system}: confirmation over {self.confirm} more: {self.confirm_mean:.1f}")
            if self.confirm_mean < self.threshold:
                mean = float("-inf")
        if mean >= self.threshold:
            log(f"{self.system}: solved; training used {self.clock.cpu_total:.2f} s of CPU time")
            self.solved = True
            self.solved_steps = env_steps
            self.solved_seconds = train_seconds
            return True
        if was_running:
            self.clock.start()
        return False

    def _play(self, greedy, k):
        n = len(self.envs)
        first = self.seed_base + k * n
        return self._play_seeds(greedy, range(first, first + n))

    def _play_seeds(self, greedy, seeds):
        """Mean return of one greedy episode per seed, len(self.envs) at a time."""
        seeds = list(seeds)
        n = len(self.envs)
        totals = []
        for lo in range(0, len(seeds), n):
            totals.extend(self._play_batch(greedy, seeds[lo : lo + n]))
        return float(sum(totals) / len(totals))

    def _play_batch(self, greedy, seeds):
        import numpy as np

        envs = self.envs[: len(seeds)]
        n = len(envs)
        obs = np.stack([env.reset(seed=s)[0] for s, env in zip(seeds, envs)]).astype(np.float32)
        totals = np.zeros(n)
        live = np.arange(n)
        with self.torch.no_grad():
            while live.size:
                actions = greedy(self.torch.from_numpy(obs[live]))
                still = []
                for j, a in zip(live.tolist(), actions.tolist()):
                    if self.box_shape is None:
                        a = int(a)
                    else:
                        a = np.asarray(a, dtype=np.float32).reshape(self.box_shape)
                    o, r, terminated, truncated, _ = self.envs[j].step(a)
                    totals[j] += r
                    obs[j] = o
                    if not (terminated or truncated):
                        still.append(j)
                live = np.asarray(still, dtype=np.int64)
        return totals.tolist()

    def result(self, env_steps_total):
        self.clock.stop()
        steps = self.solved_steps if self.solved else env_steps_total
        secs = self.solved_seconds if self.solved else self.clock.seconds()
        return {
            "system": self.system,
            "solved": self.solved,
            "env_steps": int(steps),
            "train_seconds": round(secs, 3),
            "steps_per_second": round(steps / secs, 1) if secs > 0 else 0.0,
            "evals": self.evals,
            "eval_seconds": round(self.eval_seconds, 3),
            "cpu_seconds": round(self.clock.cpu_total, 3),
            "env_id": self.env_id,
            "best_eval_mean": None if self.best_mean is None else round(self.best_mean, 3),
            "last_eval_mean": None if self.last_mean is None else round(self.last_mean, 3),
            "confirm_episodes": self.confirm,
            "confirmations": self.confirms,
            "confirm_mean": None if self.confirm_mean is None else round(self.confirm_mean, 3),
            "first_pass_steps": self.first_pass_steps,
            "first_pass_seconds": (
                None if self.first_pass_seconds is None else round(self.first_pass_seconds, 3)
            ),
        }


# --------------------------------------------------------------------------------------
# tutorial: the tutorial's PPO, our own implementation of its algorithm.


def run_tutorial(args, gym, np, torch, judge):
    nn = torch.nn
    F = torch.nn.functional

    gamma = 0.99  # DISCOUNT_FACTOR
    epochs = 8  # PPO_STEPS
    clip = 0.2  # EPSILON
    ent_coef = 0.01  # ENTROPY_COEFFICIENT
    hidden = 64  # HIDDEN_DIMENSIONS
    dropout = 0.2  # DROPOUT
    lr = 1e-3  # LEARNING_RATE
    minibatch = 128  # BATCH_SIZE
    max_episodes = 500  # MAX_EPISODES

    def mlp(n_in, n_out):
        # Linear-ReLU-Dropout twice, then a linear head; PyTorch's default initialisation.
        return nn.Sequential(
            nn.Linear(n_in, hidden),
            nn.ReLU(),
            nn.Dropout(dropout),
            nn.Linear(hidden, hidden),
            nn.ReLU(),
            nn.Dropout(dropout),
            nn.Linear(hidden, n_out),
        )

    env = gym.make(ENV_ID)
    obs_dim = env.observation_space.shape[0]
    n_actions = env.action_space.n
    actor = mlp(obs_dim, n_actions)
    critic = mlp(obs_dim, 1)
    params = list(actor.parameters()) + list(critic.parameters())
    opt = torch.optim.Adam(params, lr=lr)

    def greedy(obs):
        actor.eval()
        try:
            return actor(obs).argmax(dim=-1)
        finally:
            actor.train()

    def normalise(x):
        return (x - x.mean()) / x.std()

    env_steps = 0
    episode = 0
    judge.clock.start()
    while episode < max_episodes and env_steps < args.max_steps:
        episode += 1
        # One whole episode with the current (stochastic, dropout on) policy.
        actor.train()
        critic.train()
        obs, _ = env.reset(seed=args.seed if episode == 1 else None)
        states, actions, logps, values, rewards = [], [], [], [], []
        done = False
        with torch.no_grad():
            while not done:
                s = torch.as_tensor(obs, dtype=torch.float32).unsqueeze(0)
                dist = torch.distributions.Categorical(logits=actor(s))
                a = dist.sample()
                v = critic(s)
                obs, r, terminated, truncated, _ = env.step(int(a.item()))
                done = terminated or truncated
                env_steps += 1
                states.append(s)
                actions.append(a)
                logps.append(dist.log_prob(a))
                values.append(v.view(-1))
                rewards.append(float(r))
        states = torch.cat(states)
        actions = torch.cat(actions)
        old_logps = torch.cat(logps)
        values = torch.cat(values)

        # Discounted returns of the episode, normalised; advantage = return - value, normalised.
        disc = np.zeros(len(rewards), dtype=np.float64)
        acc = 0.0
        for t in range(len(rewards) - 1, -1, -1):
            acc = rewards[t] + gamma * acc
            disc[t] = acc
        returns = normalise(torch.as_tensor(disc, dtype=torch.float32))
        advantages = normalise(returns - values)

        # PPO_STEPS passes over the episode in order, in minibatches of 128.
        n = states.shape[0]
        for _ in range(epochs):
            for lo in range(0, n, minibatch):
                sl = slice(lo, lo + minibatch)
                dist = torch.distributions.Categorical(logits=actor(states[sl]))
                v = critic(states[sl]).view(-1)
                ratio = (dist.log_prob(actions[sl]) - old_logps[sl]).exp()
                adv = advantages[sl]
                surrogate = torch.min(ratio * adv, ratio.clamp(1.0 - clip, 1.0 + clip) * adv)
                policy_loss = -(surrogate + ent_coef * dist.entropy()).sum()
                value_loss = F.smooth_l1_loss(returns[sl], v)  # a mean, as in the tutorial
                opt.zero_grad()
                policy_loss.backward()
                value_loss.backward()
                opt.step()

        if judge.maybe_evaluate(env_steps, greedy):
            break
    return env_steps


# --------------------------------------------------------------------------------------
# cleanrl: our own single-file implementation of CleanRL ppo.py's algorithm and defaults.


def run_cleanrl(args, gym, np, torch, judge):
    nn = torch.nn

    num_envs = 4
    num_steps = 128
    learning_rate = 2.5e-4
    gamma = 0.99
    gae_lambda = 0.95
    num_minibatches = 4
    update_epochs = 4
    clip_coef = 0.2
    ent_coef = 0.01
    vf_coef = 0.5
    max_grad_norm = 0.5
    batch_size = num_envs * num_steps
    minibatch_size = batch_size // num_minibatches
    # The learning rate anneals linearly to 0 over CleanRL's default total_timesteps
    # (500,000); the run itself stops at the --max-steps budget.
    anneal_iterations = 500_000 // batch_size
    num_iterations = max(1, args.max_steps // batch_size)

    def make():
        return gym.wrappers.RecordEpisodeStatistics(gym.make(ENV_ID))

    # Autoreset in the same step (gymnasium < 1.0's behaviour, which CleanRL was written for):
    # the observation returned with a finished episode is the next episode's first one.
    envs = gym.vector.SyncVectorEnv(
        [make for _ in range(num_envs)], autoreset_mode=gym.vector.AutoresetMode.SAME_STEP
    )
    obs_dim = envs.single_observation_space.shape[0]
    n_actions = envs.single_action_space.n

    def linear(n_in, n_out, gain):
        layer = nn.Linear(n_in, n_out)
        nn.init.orthogonal_(layer.weight, gain)
        nn.init.zeros_(layer.bias)
        return layer

    def tanh_mlp(n_out, head_gain):
        root2 = float(np.sqrt(2.0))
        return nn.Sequential(
            linear(obs_dim, 64, root2),
            nn.Tanh(),
            linear(64, 64, root2),
            nn.Tanh(),
            linear(64, n_out, head_gain),
        )

    critic = tanh_mlp(1, 1.0)
    actor = tanh_mlp(n_actions, 0.01)
    params = list(critic.parameters()) + list(actor.parameters())
    opt = torch.optim.Adam(params, lr=learning_rate, eps=1e-5)

    def greedy(obs):
        return actor(obs).argmax(dim=-1)

    buf_obs = torch.zeros((num_steps, num_envs, obs_dim))
    buf_act = torch.zeros((num_steps, num_envs), dtype=torch.long)
    buf_logp = torch.zeros((num_steps, num_envs))
    buf_rew = torch.zeros((num_steps, num_envs))
    buf_done = torch.zeros((num_steps, num_envs))
    buf_val = torch.zeros((num_steps, num_envs))

    env_steps = 0
    obs_np, _ = envs.reset(seed=args.seed)
    judge.clock.start()
    next_obs = torch.as_tensor(obs_np, dtype=torch.float32)
    next_done = torch.zeros(num_envs)
    for iteration in range(1, num_iterations + 1):
        opt.param_groups[0]["lr"] = (
            max(0.0, 1.0 - (iteration - 1.0) / anneal_iterations) * learning_rate
        )

        # Rollout: num_steps steps of every env with the current policy.
        with torch.no_grad():
            for t in range(num_steps):
                buf_obs[t] = next_obs
                buf_done[t] = next_done
                dist = torch.distributions.Categorical(logits=actor(next_obs))
                a = dist.sample()
                buf_act[t] = a
                buf_logp[t] = dist.log_prob(a)
                buf_val[t] = critic(next_obs).view(-1)
                obs_np, r, term, trunc, _ = envs.step(a.numpy())
                env_steps += num_envs
                buf_rew[t] = torch.as_tensor(r, dtype=torch.float32)
                next_obs = torch.as_tensor(obs_np, dtype=torch.float32)
                # Truncation counts as an episode end here, as in CleanRL: no bootstrapping.
                next_done = torch.as_tensor(np.logical_or(term, trunc), dtype=torch.float32)

            # GAE(lambda) backwards over the rollout, bootstrapped from the last observation.
            adv = torch.zeros_like(buf_rew)
            carry = torch.zeros(num_envs)
            following_value = critic(next_obs).view(-1)
            following_live = 1.0 - next_done
            for t in range(num_steps - 1, -1, -1):
                delta = buf_rew[t] + gamma * following_value * following_live - buf_val[t]
                carry = delta + gamma * gae_lambda * following_live * carry
                adv[t] = carry
                following_value = buf_val[t]
                following_live = 1.0 - buf_done[t]
            ret = adv + buf_val

        b_obs = buf_obs.reshape(-1, obs_dim)
        b_act = buf_act.reshape(-1)
        b_logp = buf_logp.reshape(-1)
        b_adv = adv.reshape(-1)
        b_ret = ret.reshape(-1)
        b_val = buf_val.reshape(-1)

        for _ in range(update_epochs):
            order = torch.from_numpy(np.random.permutation(batch_size))
            for lo in range(0, batch_size, minibatch_size):
                idx = order[lo : lo + minibatch_size]
                dist = torch.distributions.Categorical(logits=actor(b_obs[idx]))
                ratio = (dist.log_prob(b_act[idx]) - b_logp[idx]).exp()
                mb_adv = b_adv[idx]
                mb_adv = (mb_adv - mb_adv.mean()) / (mb_adv.std() + 1e-8)
                pg_loss = torch.max(
                    -mb_adv * ratio, -mb_adv * ratio.clamp(1.0 - clip_coef, 1.0 + clip_coef)
                ).mean()
                # Clipped value loss: the worse of the new value and the one kept within
                # clip_coef of the value recorded at collection time.
                v = critic(b_obs[idx]).view(-1)
                v_old = b_val[idx]
                v_clipped = v_old + (v - v_old).clamp(-clip_coef, clip_coef)
                v_loss = 0.5 * torch.max((v - b_ret[idx]) ** 2, (v_clipped - b_ret[idx]) ** 2).mean()
                loss = pg_loss - ent_coef * dist.entropy().mean() + vf_coef * v_loss
                opt.zero_grad()
                loss.backward()
                nn.utils.clip_grad_norm_(params, max_grad_norm)
                opt.step()

        if judge.maybe_evaluate(env_steps, greedy):
            break
    envs.close()
    return env_steps


# --------------------------------------------------------------------------------------
# sb3: Stable-Baselines3's PPO with rl-baselines3-zoo's hyperparameters for the task.


def zoo_arguments(env_id):
    """PPO keyword arguments, n_envs, normalize, n_timesteps of the zoo's entry, its schedules
    made functions as the zoo makes them (lin_x: progress_remaining * x)."""
    hp = dict(ZOO_PPO[env_id])
    n_envs = hp.pop("n_envs", 1)
    normalize = hp.pop("normalize", False)
    n_timesteps = int(hp.pop("n_timesteps"))
    for key in ("learning_rate", "clip_range"):
        v = hp.get(key)
        if isinstance(v, str):
            initial = float(v.split("_")[1])
            hp[key] = (lambda x: lambda progress_remaining: progress_remaining * x)(initial)
    return hp, n_envs, normalize, n_timesteps


def run_sb3(args, gym, np, torch, judge):
    from stable_baselines3 import PPO
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

    hp, n_envs, normalize, _ = zoo_arguments(args.env_id)
    n_timesteps = args.max_steps  # default: the zoo's n_timesteps

    # The zoo's create_envs: make_vec_env (Monitor-wrapped envs seeded S..S+n-1), DummyVecEnv,
    # then VecNormalize(gamma=the algorithm's gamma) when the entry says normalize.
    venv = make_vec_env(args.env_id, n_envs=n_envs, seed=args.seed, vec_env_cls=DummyVecEnv)
    if normalize:
        venv = VecNormalize(venv, gamma=hp["gamma"])
    model = PPO("MlpPolicy", venv, device="cpu", verbose=0, seed=args.seed, **hp)
    policy = model.policy

    def greedy(obs):
        # SB3's own greedy action: predict(deterministic=True) (the mode of the distribution;
        # Box actions clipped to the bounds), on observations normalised with the training
        # statistics as they are at this moment (frozen: normalize_obs does not update them),
        # as the zoo's evaluation env does.
        o = obs.numpy()
        if normalize:
            o = venv.normalize_obs(o)
        actions, _ = model.predict(o, deterministic=True)
        return actions

    class SolvedCheck(BaseCallback):
        """Starts the training clock; after each update (at the next rollout's start) runs
        the solved check; stops training once solved."""

        def _on_training_start(self):
            judge.clock.start()

        def _on_rollout_start(self):
            if judge.due(self.num_timesteps):
                was_training = policy.training
                policy.set_training_mode(False)
                judge.maybe_evaluate(self.num_timesteps, greedy)
                policy.set_training_mode(was_training)

        def _on_step(self):
            return not judge.solved

    model.learn(total_timesteps=n_timesteps, callback=SolvedCheck())
    judge.clock.stop()
    # The last update's policy, if its step count crossed a multiple not yet checked.
    if judge.due(model.num_timesteps):
        policy.set_training_mode(False)
        judge.maybe_evaluate(model.num_timesteps, greedy)
    venv.close()
    return model.num_timesteps


# --------------------------------------------------------------------------------------


class Parser(argparse.ArgumentParser):
    def error(self, message):
        print(f"peers: {message} (see --help)", file=sys.stderr)
        sys.exit(2)


def parse_args(argv):
    p = Parser(
        prog="scripts/peers",
        description="Train one Python reference PPO run; print one JSON line.",
    )
    p.add_argument("--system", required=True, choices=SYSTEMS)
    p.add_argument("--seed", required=True, type=int)
    p.add_argument(
        "--env-id",
        default=ENV_ID,
        choices=sorted(ZOO_PPO),
        help="the task (default CartPole-v1; tutorial and cleanrl: CartPole-v1 only)",
    )
    p.add_argument(
        "--max-steps",
        type=int,
        default=None,
        help="env step budget (default: sb3 the zoo's n_timesteps, cleanrl 100000, "
        "tutorial none besides its 500 episodes)",
    )
    p.add_argument(
        "--eval-every",
        type=int,
        default=None,
        help="env steps between solved checks (default 1024; sb3 off CartPole: EVAL_EVERY)",
    )
    p.add_argument("--eval-episodes", type=int, default=100)
    p.add_argument(
        "--confirm-episodes",
        type=int,
        default=0,
        help="further fresh episodes that must also average the threshold (default 0: none)",
    )
    p.add_argument(
        "--threshold",
        type=float,
        default=None,
        help="solved when the greedy mean reaches it (default: the task's, THRESHOLDS)",
    )
    args = p.parse_args(argv)
    if args.seed < 0 or args.seed >= 1000:
        p.error("--seed must be in 0..999")
    if args.system != "sb3" and args.env_id != ENV_ID:
        p.error(f"--system {args.system} trains {ENV_ID} only")
    if args.eval_every is None:
        args.eval_every = EVAL_EVERY[args.env_id]
    if args.threshold is None:
        args.threshold = THRESHOLDS[args.env_id]
    if args.confirm_episodes < 0:
        p.error("--confirm-episodes must not be negative")
    if args.eval_every < 1 or args.eval_episodes < 1:
        p.error("--eval-every and --eval-episodes must be positive")
    if args.max_steps is None:
        if args.system == "tutorial":
            args.max_steps = sys.maxsize
        elif args.system == "sb3":
            args.max_steps = zoo_arguments(args.env_id)[3]
        else:
            args.max_steps = 100_000
    elif args.max_steps < 1:
        p.error("--max-steps must be positive")
    return args


def main(argv):
    args = parse_args(argv)
    try:
        import gymnasium as gym
        import numpy as np
        import torch

        torch.set_num_threads(1)
        try:
            torch.set_num_interop_threads(1)
        except RuntimeError:
            pass
        random.seed(args.seed)
        np.random.seed(args.seed)
        torch.manual_seed(args.seed)

        judge = Judge(
            gym,
            torch,
            args.seed,
            args.eval_every,
            args.eval_episodes,
            args.threshold,
            args.system,
            args.env_id,
            args.confirm_episodes,
        )
        run = {"tutorial": run_tutorial, "sb3": run_sb3, "cleanrl": run_cleanrl}[args.system]
        total_steps = run(args, gym, np, torch, judge)
        out = judge.result(total_steps)
    except Exception as e:  # noqa: BLE001 - one line for the caller, not a traceback
        msg = str(e).strip().splitlines()[0] if str(e).strip() else ""
        print(f"peers: {args.system} seed {args.seed} failed: {type(e).__name__}: {msg}", file=sys.stderr)
        return 1
    out = {"system": out["system"], "seed": args.seed, **{k: v for k, v in out.items() if k != "system"}}
    print(json.dumps(out), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
