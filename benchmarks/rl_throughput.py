"""Throughput of the navigation VecEnv and of PPO training on it (env-steps per second).

    python benchmarks/rl_throughput.py [--batches 64 256] [--steps 6] [--threads N] [--json]

For each batch size B: the VecEnv alone (random actions, one engine call per step for the
whole batch, sensing on), then PPO collecting and learning from rollouts of B x 16 steps.
One env-step is one gait period (T = 1 s, 4000 engine steps at the default resolution).
The first call compiles (or loads from numba's cache) and is not timed.  On shared machines
compare numbers from one run only.
"""

from __future__ import annotations

import argparse
import json
import os
import time

import numpy as np


def vecenv_rate(B: int, steps: int) -> float:
    from snakenav.rl.env import SnakeVecEnv

    env = SnakeVecEnv(B, seed=0)
    env.reset()
    rng = np.random.default_rng(0)
    env.step(rng.uniform(-1, 1, (B, 2)))  # compile / cache load
    t0 = time.perf_counter()
    for _ in range(steps):
        env.step(rng.uniform(-1, 1, (B, 2)))
    return B * steps / (time.perf_counter() - t0)


def ppo_rate(B: int, rollouts: int) -> float:
    from stable_baselines3 import PPO

    from snakenav.rl.env import SnakeVecEnv

    env = SnakeVecEnv(B, seed=0)
    n_steps = 16
    model = PPO("MlpPolicy", env, n_steps=n_steps, batch_size=min(1024, B * n_steps), n_epochs=10, device="cpu",
                verbose=0, seed=0)
    model.learn(B * n_steps)  # warm-up rollout
    t0 = time.perf_counter()
    model.learn(B * n_steps * rollouts, reset_num_timesteps=False)
    return B * n_steps * rollouts / (time.perf_counter() - t0)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--batches", type=int, nargs="+", default=[64, 256])
    p.add_argument("--steps", type=int, default=6, help="timed VecEnv steps per batch size")
    p.add_argument("--rollouts", type=int, default=1, help="timed PPO rollouts (B x 16 steps each)")
    p.add_argument("--threads", type=int, default=None, help="numba threads (default: all cores)")
    p.add_argument("--json", action="store_true")
    a = p.parse_args()
    if a.threads:
        import numba

        numba.set_num_threads(a.threads)
    import numba

    rows = []
    for B in a.batches:
        rows.append({"batch": B, "threads": numba.get_num_threads(), "vecenv_env_steps_per_s": vecenv_rate(B, a.steps),
                     "ppo_env_steps_per_s": ppo_rate(B, a.rollouts)})
    from snakenav.run_folders import cpu_model

    info = {"machine": cpu_model(), "cores": os.cpu_count(), "rows": rows}
    if a.json:
        print(json.dumps(info, indent=2))
    else:
        print(f"{info['machine']}, {info['cores']} cores")
        print("batch threads vecenv[env-steps/s] ppo[env-steps/s]")
        for r in rows:
            print(f"{r['batch']:5d} {r['threads']:7d} {r['vecenv_env_steps_per_s']:18.1f} {r['ppo_env_steps_per_s']:16.1f}")


if __name__ == "__main__":
    main()
