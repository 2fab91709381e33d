"""Reinforcement learning of target-reaching policies (PPO, Stable-Baselines3).

The task itself (:mod:`snakenav.rl.task`) needs only NumPy and the engine; the Gymnasium and
SB3 adapters (:mod:`snakenav.rl.env`), training (:mod:`snakenav.rl.train`) and the
reachability test (:mod:`snakenav.rl.reach`) need the ``rl`` extra.
"""
