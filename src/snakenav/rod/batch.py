"""A batch of snakes on one engine backend: the model, the state, and one call per control
interval, the same for the CPU and the CUDA driver.

    batch = engine_batch(model, state, backend="cpu")   # or "cuda"; None: get_backend()
    step = batch.advance(control)                        # an IntervalStep, whatever the backend
    batch.state                                          # the full RodState (downloaded on demand)

:class:`HostBatch` keeps the state on the host and advances it with the numba CPU driver
(:func:`snakenav.rod.interval.advance`). :class:`DeviceBatch` keeps it resident on the GPU
(:class:`snakenav.rod.cuda_engine.ResidentBatch`) and brings back only the 17-number summary
of each snake per interval; the host mirror, the full outputs and the centre-of-mass samples
are copied on demand. Callers (the navigation core, the envs, reach) never branch on the device.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .backends import check_backend, get_backend
from .engine import FAIL_NAMES
from .interval import Control, StepOutput, advance, advance_resident, step_output
from .model import RodModel
from .state import RodState, heading_of


@dataclass(frozen=True)
class IntervalStep:
    """What every backend gives back after one control interval, per snake (B,)."""

    head: np.ndarray  # (2, B) head positions [m]
    heading: np.ndarray  # (B,) tail-to-head heading [rad]
    com: np.ndarray  # (2, B) centre of mass [m]
    H: np.ndarray  # (2, B) the interval's mean sensed H1, H2 [N]
    failed: np.ndarray  # (B,) bool: flagged by the engine's guards (frozen)
    fail_reason: list  # (B,) the flag's name ("" where none)


class HostBatch:
    """The batch's state on the host, advanced by the numba CPU driver (``lanes`` snakes per SIMD block)."""

    backend = "cpu"

    def __init__(self, model: RodModel, state: RodState, lanes: int | None = None):
        self.model, self.lanes = model, lanes
        self.state = state

    @property
    def state(self) -> RodState:
        return self._state

    @state.setter
    def state(self, value: RodState) -> None:
        self._state = value
        self.last_output: StepOutput | None = None

    @property
    def host_state(self) -> RodState:
        """The host copy of the state: here, the state itself."""
        return self._state

    def write_slots(self, state: RodState, idx) -> None:
        """The slots ``idx`` of ``state`` (the host state, changed in place) are the batch's: nothing to copy."""

    @property
    def last_com_track(self) -> np.ndarray | None:
        """(K, 2, B) centre-of-mass samples of the last interval [m]."""
        return None if self.last_output is None else self.last_output.com_track[:, :2]

    def advance(self, control: Control) -> IntervalStep:
        self._state, out = advance(self.model, self._state, control, lanes=self.lanes, backend="cpu")
        self.last_output = out
        return IntervalStep(out.x[:2, -1, :], out.heading, out.com[:2], out.H, ~out.finite, out.fail_reason)


class DeviceBatch:
    """The batch's state resident on the GPU; the host mirror is downloaded when it is read after
    the device has moved on."""

    backend = "cuda"

    def __init__(self, model: RodModel, state: RodState):
        from .cuda_engine import ResidentBatch  # noqa: PLC0415 -- numba-cuda: only on the CUDA backend

        self.model = model
        self._resident = ResidentBatch(model, state)
        self._state, self._stale = state, False
        self._last_output: StepOutput | None = None

    @property
    def state(self) -> RodState:
        if self._stale:
            self._resident.download(self._state)
            self._stale = False
        return self._state

    @state.setter
    def state(self, value: RodState) -> None:
        self._state, self._stale = value, False
        self._resident.upload(value)
        self._last_output = None

    @property
    def host_state(self) -> RodState:
        """The host mirror as it stands (not downloaded: it lags the device after an interval)."""
        return self._state

    def write_slots(self, state: RodState, idx) -> None:
        """Copy the slots ``idx`` of the host ``state`` (reset there) to the device."""
        self._resident.write_slots(state, idx)

    @property
    def last_output(self) -> StepOutput | None:
        """The full StepOutput of the last interval (copied from the device on the first read)."""
        if self._last_output is None and self._resident.d_out is not None:
            self._last_output = step_output(self.model, self.state, self._resident.outputs(), self.model.spec.period)
        return self._last_output

    @property
    def last_com_track(self) -> np.ndarray | None:
        if self._resident.d_out is None:
            return None
        return self._resident.d_out.com_samples.copy_to_host()[:, :2]

    def advance(self, control: Control) -> IntervalStep:
        summary = advance_resident(self.model, self._resident, self._state, control)
        self._stale, self._last_output = True, None
        return IntervalStep(np.array(summary.head[:2]), heading_of(summary.head, summary.tail),
                            np.array(summary.com[:2]), summary.H_acc / self.model.spec.period,
                            ~summary.alive.astype(bool), [FAIL_NAMES[int(c)] for c in summary.fail_code])


def engine_batch(model: RodModel, state: RodState, backend: str | None = None,
                 lanes: int | None = None) -> HostBatch | DeviceBatch:
    """The batch of ``state`` on ``backend`` ("cpu", "cuda"; None: the process default,
    :func:`snakenav.rod.backends.get_backend`)."""
    backend = get_backend() if backend is None else check_backend(backend)
    return DeviceBatch(model, state) if backend == "cuda" else HostBatch(model, state, lanes)


__all__ = ["IntervalStep", "HostBatch", "DeviceBatch", "engine_batch"]
