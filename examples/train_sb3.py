"""Train a navigation policy with plain Stable-Baselines3 PPO on ``SnakeVecEnv``, save it in
snakenav's policy format and load it back as a controller.

``SnakeVecEnv`` is a native SB3 ``VecEnv``: its N snakes advance in one engine call per step
(one step = one gait period), each reaching for a random target.  The trained model is saved
with its metadata (the training task, the snake and its sensing) as a code-free policy zip, the
file ``snakenav reach --policy FILE`` and ``load_controller`` take.  16 384 steps only start the
learning; the shipped policies had 196 608 with ``snakenav train``'s settings (docs/learning.md).

    python examples/train_sb3.py                         # 16 snakes, 16 384 steps: about 3 min
    python examples/train_sb3.py --envs 64 --n-steps 64 --steps 196608   # the shipped policies' budget
    python examples/train_sb3.py --tiny                  # 4 snakes, 64 steps (or SNAKENAV_EXAMPLE_TINY=1)

Writes into --out (default example-out/train): ``policy.zip`` (snakenav's policy format) and
``train.json`` (steps; the last episodes' mean return and success share).
"""

import argparse
import json
import os
from dataclasses import asdict
from pathlib import Path

import numpy as np
from stable_baselines3 import PPO

import snakenav as sn
from snakenav.rl.env import SnakeVecEnv
from snakenav.rl.policies import policy_meta
from snakenav.rl.policy_format import card_from_sb3


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--friction", default="anisotropic", help="ground: a friction preset or a court")
    ap.add_argument("--envs", type=int, default=16, help="snakes trained side by side")
    ap.add_argument("--steps", type=int, default=16384, help="total environment steps (snake periods)")
    ap.add_argument("--n-steps", type=int, default=128, help="PPO rollout length per snake")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", default="example-out/train", help="output folder")
    ap.add_argument("--tiny", action="store_true", default=os.environ.get("SNAKENAV_EXAMPLE_TINY") == "1",
                    help="a few seconds' run: 4 snakes, 64 steps")
    args = ap.parse_args(argv)
    envs, n_steps, steps = (4, 16, 64) if args.tiny else (args.envs, args.n_steps, args.steps)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)

    snake = sn.SnakeSpec()
    venv = SnakeVecEnv(envs, snake=snake, friction=args.friction, seed=args.seed)
    model = PPO("MlpPolicy", venv, n_steps=n_steps, batch_size=min(1024, envs * n_steps), seed=args.seed,
                device="cpu", verbose=0)
    model.learn(steps)
    episodes = list(model.ep_info_buffer)  # the last 100 finished episodes: return r, length l, success

    # snakenav's format: the SB3 network's tensors and a card with the env's metadata
    meta = policy_meta(venv.task.to_dict(), {"snake": snake.to_dict(), "sensing": asdict(venv.sensing)})
    card, tensors = card_from_sb3(model, meta, {"algorithm": "ppo", "trained_with": "examples/train_sb3.py"})
    path = sn.write_policy(out / "policy.zip", card, tensors)

    controller = sn.load_controller(str(path))  # acts with the mean of the policy's Gaussian
    obs = venv.reset()
    sb3_actions, _ = model.predict(obs, deterministic=True)
    same = np.allclose(controller.act(obs), np.clip(sb3_actions, -1, 1), atol=1e-6)
    summary = {"steps": int(model.num_timesteps), "envs": envs, "friction": args.friction,
               "episodes": len(episodes), "policy": path.name, "loaded_acts_as_sb3": bool(same),
               "mean_return": float(np.mean([e["r"] for e in episodes])) if episodes else None,
               "success_share": float(np.mean([e["success"] for e in episodes])) if episodes else None}
    (out / "train.json").write_text(json.dumps(summary, indent=1) + "\n")
    print(f"trained {summary['steps']} steps on {envs} snakes ({len(episodes)} recent episodes); "
          f"wrote {path}; the loaded policy acts as the SB3 model: {same}")
    return 0 if same else 1


if __name__ == "__main__":
    raise SystemExit(main())
