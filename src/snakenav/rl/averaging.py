"""A moving average of the actor's weights for SAC and TQC (``snakenav train --policy-ema RATE``).

The learner's actor moves with every gradient step, and a snapshot of it can be worse than the
ones before and after it (docs/results/learning.md: one evaluation 4.9 points below its
neighbours in a 200 000-step run).  With ``--policy-ema RATE`` the run keeps, beside the actor,
the exponential moving average of its weights, updated with rate RATE per gradient step
(``ema <- ema + (1 - (1 - RATE)^k) (actor - ema)`` after k steps), and that average is the policy
the run evaluates, keeps in ``best/`` and writes as ``policy.zip``; the learner itself trains
on its own actor as before, so the training is the same with and without it.  Each evaluation
also scores the live actor (``success_live`` in eval.csv), so one run shows both.  The average
is saved with every checkpoint (``policy_ema.safetensors``) and a resumed run continues it.
"""

from __future__ import annotations

from contextlib import contextmanager
from typing import Any

import numpy as np

from ..extras import require

EMA_FILE = "policy_ema.safetensors"


def attach(model, rate: float) -> None:
    """Start the average of ``model``'s actor at its current weights (``rate`` 0: no average)."""
    if not rate:
        return
    model.snakenav_ema = {name: p.detach().clone() for name, p in model.actor.named_parameters()}
    model.snakenav_ema_rate = float(rate)
    model.snakenav_ema_updates = int(getattr(model, "_n_updates", 0))


def active(model) -> bool:
    return getattr(model, "snakenav_ema", None) is not None


def update(model) -> None:
    """Fold the gradient steps taken since the last call into the average."""
    if not active(model):
        return
    torch = require("torch")

    k = int(getattr(model, "_n_updates", 0)) - model.snakenav_ema_updates
    if k <= 0:
        return
    w = 1.0 - (1.0 - model.snakenav_ema_rate) ** k
    with torch.no_grad():
        for name, p in model.actor.named_parameters():
            model.snakenav_ema[name].lerp_(p.detach(), w)
    model.snakenav_ema_updates += k


@contextmanager
def averaged(model):
    """Within the block, ``model``'s actor holds the averaged weights (its own ones after)."""
    if not active(model):
        yield model
        return
    torch = require("torch")

    params = dict(model.actor.named_parameters())
    live = {name: p.detach().clone() for name, p in params.items()}
    with torch.no_grad():
        for name, p in params.items():
            p.copy_(model.snakenav_ema[name])
    try:
        yield model
    finally:
        with torch.no_grad():
            for name, p in params.items():
                p.copy_(live[name])


def state(model) -> tuple[dict[str, np.ndarray], dict[str, Any]] | None:
    """(tensors, counters) of the average, for a checkpoint; None without one."""
    if not active(model):
        return None
    tensors = {name: t.detach().cpu().numpy().copy() for name, t in model.snakenav_ema.items()}
    return tensors, {"rate": model.snakenav_ema_rate, "updates": model.snakenav_ema_updates}


def restore(model, tensors: dict[str, np.ndarray], counters: dict[str, Any]) -> None:
    """Put a checkpoint's average back (after :func:`attach` made one of the right shapes)."""
    torch = require("torch")

    if not active(model):
        raise ValueError("the checkpoint has a policy average but the run keeps none")
    if set(tensors) != set(model.snakenav_ema):
        raise ValueError(f"the checkpoint's policy average has tensors {sorted(tensors)}, the actor "
                         f"{sorted(model.snakenav_ema)}")
    for name, t in tensors.items():
        if tuple(t.shape) != tuple(model.snakenav_ema[name].shape):
            raise ValueError(f"the checkpoint's policy average {name} has shape {t.shape}, the actor's "
                             f"{tuple(model.snakenav_ema[name].shape)}")
        model.snakenav_ema[name] = torch.from_numpy(np.array(t))
    model.snakenav_ema_updates = int(counters["updates"])


__all__ = ["attach", "active", "update", "averaged", "state", "restore", "EMA_FILE"]
