"""Hand-built controllers and sensing records for the controller tests (switch, adaptations)."""

from __future__ import annotations

import numpy as np

from snakenav.control import Decision, Sensed


class Fixed:
    """A stateless sub-controller with one fixed action and remap regime."""

    def __init__(self, action, regime):
        self.action, self.regime, self.meta, self.name = np.asarray(action, float), regime, {}, f"fixed{regime}"

    def start(self, n):
        pass

    def restart(self, idx):
        pass

    def keep(self, idx):
        pass

    def decide(self, sensed):
        n = sensed.n
        return Decision(np.tile(self.action, (n, 1)), np.full(n, self.regime), np.zeros(n, np.int64))


def sensed(H1, step):
    """The Sensed record of snakes with these H1 [N] at these period counts."""
    H1 = np.atleast_1d(np.asarray(H1, float))
    n = H1.size
    step = np.broadcast_to(np.asarray(step, np.int64), (n,)).copy()
    return Sensed(obs=np.zeros((n, 6), np.float32), H=np.stack([H1, np.zeros(n)]), time=step.astype(float),
                  step=step, keys=np.arange(n, dtype=np.int64))
