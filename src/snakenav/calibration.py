"""Sensing calibration: H1 thresholds and the phase remap, measured by ``snakenav sweep``.

The pre-training sweep (:mod:`snakenav.experiments.sweep`) runs the gait ``A = 1`` for every
vertical phase offset Phi on anisotropic and on isotropic ground and measures, per Phi, the
cycle-averaged sensing outputs H1 (lateral group) and H2 (vertical group) and the turning
rate.  From it :func:`calibrate` derives

* ``H_s``: the switching threshold, the mean of the two regimes' H1 levels (per friction
  the average over Phi of the H1 means, then the mean of the two frictions);
* ``H_r``: the lower bound of anisotropic H1, ``min over Phi of (H1_mean - H1_std)``;
* ``H_i``: the upper bound of isotropic H1, ``max over Phi of (H1_mean + H1_std)``
  (these three from the open-loop sweep; ``snakenav calibrate``
  (:mod:`snakenav.experiments.sensing_check`) replaces them by thresholds measured on the H1
  that the snake sees while it navigates, and records the rule and the data in ``thresholds``);
* per friction a **phase remap** Phi' -> Phi: a monotone piecewise-linear map that makes the
  turning rate vary linearly with the action Phi' in [0, 1].  The branch of the measured
  turning curve from the Phi of the strongest right turn (most negative rate) forward in Phi
  (modulo 1) to the Phi of the strongest left turn is forced monotone (running maximum) and
  inverted at turning rates evenly spaced between the two extremes: knot Phi'_k = k/(m-1)
  maps to Phi_k, so Phi' = 0 is the strongest right turn and Phi' = 1 the strongest left.

The calibration is saved as JSON with a fingerprint of the SnakeSpec, the FPFSpec and the
sweep settings that produced it, and the snakenav version.  A default one, produced by
``snakenav sweep`` with the default settings, ships with the package
(``snakenav/data/calibration.json``); :func:`load_calibration` reads it or a user's file and
refuses a stale one (made for other specs) with :class:`CalibrationError`.
"""

from __future__ import annotations

import hashlib
import json
import math
from dataclasses import asdict, dataclass, field, is_dataclass
from importlib.resources import files
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from .run_folders import atomic_write_text

CALIBRATION_NAME = "calibration.json"
FORMAT = "snakenav-calibration"
FORMAT_VERSION = 1
REGENERATE = "snakenav sweep --out DIR"


class CalibrationError(ValueError):
    """A calibration file cannot be read, is corrupt, or was made for other specs."""


class StaleCalibration(CalibrationError):
    """A calibration made for another SnakeSpec or FPFSpec: ``spec`` names which, ``differs`` how."""

    def __init__(self, spec: str, differs: str, message: str):
        super().__init__(message)
        self.spec, self.differs = spec, differs


def _spec_dict(spec: Any) -> dict[str, Any]:
    if spec is None:
        return {}
    if hasattr(spec, "to_dict"):
        data = spec.to_dict()
    elif is_dataclass(spec):
        data = asdict(spec)
    else:
        data = dict(spec)
    return json.loads(json.dumps(data, default=_plain))  # tuples -> lists, numpy -> python


def _plain(value: Any) -> Any:
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    raise TypeError(f"not JSON serialisable: {value!r}")


def digest(data: Any) -> str:
    """sha256 (first 16 hex digits) of the canonical JSON of ``data``."""
    text = json.dumps(data, sort_keys=True, separators=(",", ":"), default=_plain)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def fingerprint(snake: Any, sensing: Any, sweep: Mapping[str, Any]) -> dict[str, str]:
    """Hashes of the SnakeSpec, the FPFSpec, the sweep settings, and of all three together."""
    parts = {"snake": digest(_spec_dict(snake)), "sensing": digest(_spec_dict(sensing)),
             "sweep": digest(dict(sweep))}
    parts["combined"] = digest(parts)
    return parts


@dataclass(frozen=True)
class Calibration:
    """Thresholds on H1 [N] and the per-friction phase remaps (knots Phi' -> Phi).

    ``remaps[friction] = (phi_prime_knots, phi_knots)``: ``phi_prime_knots`` evenly spaced in
    [0, 1]; ``phi_knots`` non-decreasing and *unwrapped* (they may exceed 1 when the turning
    branch wraps past Phi = 1); :meth:`remap` interpolates and takes the result modulo 1.
    """

    H_s: float
    H_r: float
    H_i: float
    remaps: dict[str, tuple[tuple[float, ...], tuple[float, ...]]]
    turn_range: dict[str, tuple[float, float]] = field(default_factory=dict)
    snake: dict[str, Any] = field(default_factory=dict)
    sensing: dict[str, Any] = field(default_factory=dict)
    sweep: dict[str, Any] = field(default_factory=dict)
    fingerprint: dict[str, str] = field(default_factory=dict)
    version: str = "unknown"
    thresholds: dict[str, Any] = field(default_factory=dict)  # provenance of H_s, H_r, H_i (rule, data)

    @property
    def frictions(self) -> tuple[str, ...]:
        return tuple(self.remaps)

    def _knots(self, friction: str) -> tuple[np.ndarray, np.ndarray]:
        if friction not in self.remaps:
            raise KeyError(f"no phase remap for friction {friction!r}; calibrated: {sorted(self.remaps)}")
        xp, fp = self.remaps[friction]
        return np.asarray(xp, dtype=np.float64), np.asarray(fp, dtype=np.float64)

    def remap_unwrapped(self, phi_prime, friction: str) -> np.ndarray:
        """The monotone piecewise-linear map Phi' -> Phi before the modulo (non-decreasing)."""
        xp, fp = self._knots(friction)
        a = np.asarray(phi_prime, dtype=np.float64)
        if not np.all(np.isfinite(a)) or np.any(a < 0.0) or np.any(a > 1.0):
            raise ValueError(f"phi_prime must be in [0, 1], got {a!r}")
        return np.interp(a, xp, fp)

    def remap(self, phi_prime, friction: str) -> np.ndarray:
        """Gait phase Phi in [0, 1) for the action ``phi_prime`` in [0, 1] (vectorised)."""
        out = np.mod(self.remap_unwrapped(phi_prime, friction), 1.0)
        return out if np.ndim(out) else float(out)

    def separated(self) -> bool:
        """Whether the anisotropic H1 band lies wholly above the isotropic one (H_r > H_i)."""
        return self.H_r > self.H_i

    # ---- JSON ----------------------------------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        return {
            "format": FORMAT, "format_version": FORMAT_VERSION, "snakenav_version": self.version,
            "H_s": self.H_s, "H_r": self.H_r, "H_i": self.H_i,
            "remaps": {k: {"phi_prime": list(v[0]), "phi": list(v[1])} for k, v in self.remaps.items()},
            "turn_range": {k: list(v) for k, v in self.turn_range.items()},
            "fingerprint": dict(self.fingerprint),
            "snake": self.snake, "sensing": self.sensing, "sweep": self.sweep,
            "thresholds": self.thresholds or {"rule": "open-loop sweep (calibrate)", "source": "sweep"},
        }

    @classmethod
    def from_dict(cls, data: Mapping[str, Any], source: str = "calibration") -> "Calibration":
        if not isinstance(data, Mapping) or data.get("format") != FORMAT:
            raise CalibrationError(f"{source} is not a snakenav calibration file (no format {FORMAT!r}); "
                                   f"regenerate it with `{REGENERATE}`")
        try:
            H = {k: float(data[k]) for k in ("H_s", "H_r", "H_i")}
            remaps = {}
            for name, knots in dict(data["remaps"]).items():
                xp = tuple(float(v) for v in knots["phi_prime"])
                fp = tuple(float(v) for v in knots["phi"])
                if len(xp) < 2 or len(xp) != len(fp):
                    raise ValueError(f"remap {name!r} needs >= 2 matching knots")
                if np.any(np.diff(xp) <= 0) or np.any(np.diff(fp) < 0):
                    raise ValueError(f"remap {name!r} knots are not monotone")
                if not (all(map(math.isfinite, xp + fp)) and abs(xp[0]) < 1e-12 and abs(xp[-1] - 1) < 1e-12):
                    raise ValueError(f"remap {name!r} knots must span Phi' in [0, 1]")
                remaps[str(name)] = (xp, fp)
            if not all(map(math.isfinite, H.values())):
                raise ValueError("thresholds are not finite")
            turn = {str(k): (float(v[0]), float(v[1])) for k, v in dict(data.get("turn_range", {})).items()}
            fp_ = {str(k): str(v) for k, v in dict(data.get("fingerprint", {})).items()}
            parts = {k: data.get(k, {}) for k in ("snake", "sensing", "sweep", "thresholds")}
            for k, v in parts.items():
                if v is not None and not isinstance(v, Mapping):
                    raise TypeError(f"{k!r} must be an object, got {type(v).__name__}")
            if parts["snake"] is None or parts["sensing"] is None:
                raise TypeError("'snake' and 'sensing' must be objects, got null")
        except (KeyError, TypeError, ValueError, IndexError, AttributeError) as exc:
            raise CalibrationError(f"{source} is corrupt ({type(exc).__name__}: {exc}); "
                                   f"regenerate it with `{REGENERATE}`") from None
        return cls(remaps=remaps, turn_range=turn, snake=dict(parts["snake"]),
                   sensing=dict(parts["sensing"]), sweep=dict(parts["sweep"] or {}),
                   fingerprint=fp_, version=str(data.get("snakenav_version", "unknown")),
                   thresholds=dict(parts["thresholds"] or {}), **H)

    def save(self, path: str | Path) -> Path:
        return atomic_write_text(Path(path), json.dumps(self.to_dict(), indent=2) + "\n")

    def check(self, snake: Any = None, sensing: Any = None, source: str = "calibration") -> None:
        """Raise :class:`CalibrationError` if made for another ``snake`` or ``sensing`` spec."""
        for name, spec, stored in (("SnakeSpec", snake, self.snake), ("FPFSpec", sensing, self.sensing)):
            if spec is None:
                continue
            key = "snake" if name == "SnakeSpec" else "sensing"
            given = _spec_dict(spec)
            if digest(given) == self.fingerprint.get(key):
                continue
            diff = sorted(k for k in set(given) | set(stored) if given.get(k) != stored.get(k))
            shown = ", ".join(f"{k}: calibrated {stored.get(k)!r}, given {given.get(k)!r}" for k in diff[:6])
            raise StaleCalibration(
                name, shown or "fingerprint differs",
                f"{source} is stale: it was made for another {name} ({shown or 'fingerprint differs'}); "
                f"regenerate it for these specs with `{REGENERATE}` and pass its calibration.json")


def load_calibration(path: str | Path | None = None, snake: Any = None, sensing: Any = None,
                     shipped: str = CALIBRATION_NAME) -> Calibration:
    """The shipped default calibration (``path=None``) or the file ``path``.

    Given ``snake`` (a SnakeSpec) and/or ``sensing`` (an FPFSpec), the calibration must have
    been made for them, else :class:`CalibrationError` says which spec differs.  ``shipped``:
    which of the package's calibrations ``path=None`` reads (:func:`shipped_calibrations`).
    """
    if path is None:
        res = files("snakenav").joinpath("data").joinpath(shipped)
        source = f"the shipped {'default ' if shipped == CALIBRATION_NAME else ''}calibration ({res})"
        try:
            text = res.read_text()
        except (OSError, UnicodeDecodeError) as exc:
            raise CalibrationError(f"cannot read {source}: {exc}; regenerate it with `{REGENERATE}`") from None
    else:
        source = f"calibration file {str(path)!r}"
        try:
            text = Path(path).read_text()
        except (OSError, UnicodeDecodeError) as exc:
            raise CalibrationError(f"cannot read {source}: {exc}") from None
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise CalibrationError(f"{source} is corrupt (not JSON: {exc}); regenerate it with `{REGENERATE}`") from None
    cal = Calibration.from_dict(data, source=source)
    cal.check(snake, sensing, source=source)
    return cal


def shipped_calibrations() -> list[str]:
    """The package's calibration files: the default (for the shipped ``anisotropic`` and
    ``isotropic`` policies) first, then one per earlier policy generation
    (``calibration-ppo.json``: the thresholds measured with ``anisotropic-ppo`` and ``isotropic-ppo``)."""
    data = files("snakenav").joinpath("data")
    others = sorted(p.name for p in data.iterdir() if p.name.startswith("calibration-") and p.name.endswith(".json"))
    return [CALIBRATION_NAME, *others]


def calibration_for_policies(digests: Mapping[str, str], snake: Any = None, sensing: Any = None) -> Calibration:
    """The shipped calibration whose closed-loop thresholds were measured with these policies.

    ``digests``: ground ("anisotropic", "isotropic") -> the weights' digest of the policy a
    controller runs there (:meth:`snakenav.rl.policy_format.PolicyFile.digest`).  The H1 a
    snake senses depends on the gait its policy drives, so ``snakenav calibrate`` measures the
    thresholds per pair of policies and records their digests; the first shipped calibration
    (:func:`shipped_calibrations`) whose recorded digests agree on every given ground is
    returned, else the default one.
    """
    default, *others = shipped_calibrations()
    first = load_calibration(snake=snake, sensing=sensing, shipped=default)
    if not digests:
        return first
    for cal in (first, *(load_calibration(snake=snake, sensing=sensing, shipped=name) for name in others)):
        measured = dict((cal.thresholds or {}).get("policies") or {})
        if all(measured.get(g) == d for g, d in digests.items()):
            return cal
    return first


# ---- building -------------------------------------------------------------------------------

def phase_remap(phase: Sequence[float], turn_rate: Sequence[float],
                knots: int | None = None) -> tuple[tuple[float, ...], tuple[float, ...]]:
    """Knots (Phi'_k, Phi_k) of the monotone remap from a turning curve sampled on [0, 1].

    ``phase`` Phi values in [0, 1] (a sample at 1 is the same gait as 0: the two are merged),
    ``turn_rate`` the measured rates.  ``knots`` m (default: the number of samples on the
    branch).  Phi_k are unwrapped (non-decreasing, possibly past 1).
    """
    phi = np.asarray(phase, dtype=np.float64)
    rate = np.asarray(turn_rate, dtype=np.float64)
    ok = np.isfinite(phi) & np.isfinite(rate)
    phi, rate = phi[ok], rate[ok]
    order = np.argsort(phi)
    phi, rate = phi[order], rate[order]
    if phi.size and phi[-1] >= 1.0 - 1e-9 and phi[0] <= 1e-9 and phi.size > 1:
        rate[0] = 0.5 * (rate[0] + rate[-1])  # Phi = 1 is Phi = 0
        phi, rate = phi[:-1], rate[:-1]
    if phi.size < 2:
        raise ValueError("the phase remap needs the turning rate at >= 2 distinct phases")
    lo, hi = int(np.argmin(rate)), int(np.argmax(rate))
    if rate[hi] - rate[lo] <= 0.0:
        raise ValueError("the turning rate does not vary with the phase: no remap can be built")
    n = phi.size
    idx = [(lo + k) % n for k in range((hi - lo) % n + 1)]
    branch_phi = phi[idx] + np.floor_divide(np.arange(len(idx)) + lo, n)  # unwrap past 1
    branch_phi = np.maximum.accumulate(branch_phi)
    branch_rate = np.maximum.accumulate(rate[idx])
    m = len(idx) if knots is None else int(knots)
    if m < 2:
        raise ValueError(f"knots must be >= 2, got {m}")
    targets = np.linspace(branch_rate[0], branch_rate[-1], m)
    out = np.empty(m)
    for k, tau in enumerate(targets):
        j = int(np.searchsorted(branch_rate, tau, side="left"))
        if j == 0:
            out[k] = branch_phi[0]
        elif j >= len(idx):
            out[k] = branch_phi[-1]
        else:
            r0, r1 = branch_rate[j - 1], branch_rate[j]
            w = (tau - r0) / (r1 - r0)  # r0 < tau <= r1
            out[k] = branch_phi[j - 1] + w * (branch_phi[j] - branch_phi[j - 1])
    out = np.maximum.accumulate(out)
    return tuple(np.linspace(0.0, 1.0, m).tolist()), tuple(out.tolist())


def calibrate(rows: Sequence[Mapping[str, Any]], snake: Any = None, sensing: Any = None,
              sweep: Mapping[str, Any] | None = None, version: str = "unknown",
              knots: int | None = None) -> Calibration:
    """A :class:`Calibration` from sweep rows (``friction, phase, H1_mean, H1_std, turn_rate``,
    optional ``finite``); needs the ``anisotropic`` and ``isotropic`` frictions."""
    by: dict[str, list[Mapping[str, Any]]] = {}
    for r in rows:
        if str(r.get("finite", True)) in ("False", "false", "0") or r.get("finite", True) is False:
            continue
        if not all(math.isfinite(float(r[k])) for k in ("phase", "H1_mean", "H1_std", "turn_rate")):
            continue
        by.setdefault(str(r["friction"]), []).append(r)
    missing = [f for f in ("anisotropic", "isotropic") if not by.get(f)]
    if missing:
        raise ValueError(f"calibration needs finite sweep rows on anisotropic and isotropic ground; "
                         f"missing: {missing}")

    def col(f: str, k: str) -> np.ndarray:
        return np.array([float(r[k]) for r in by[f]])

    levels = [float(np.mean(col(f, "H1_mean"))) for f in ("anisotropic", "isotropic")]
    H_r = float(np.min(col("anisotropic", "H1_mean") - col("anisotropic", "H1_std")))
    H_i = float(np.max(col("isotropic", "H1_mean") + col("isotropic", "H1_std")))
    remaps, turn = {}, {}
    for f in by:
        remaps[f] = phase_remap(col(f, "phase"), col(f, "turn_rate"), knots)
        rate = col(f, "turn_rate")
        turn[f] = (float(rate.min()), float(rate.max()))
    sweep = dict(sweep or {})
    return Calibration(H_s=float(np.mean(levels)), H_r=H_r, H_i=H_i, remaps=remaps, turn_range=turn,
                       snake=_spec_dict(snake), sensing=_spec_dict(sensing), sweep=sweep,
                       fingerprint=fingerprint(snake, sensing, sweep), version=version)


__all__ = ["Calibration", "CalibrationError", "StaleCalibration", "calibrate", "phase_remap", "load_calibration", "fingerprint",
           "shipped_calibrations", "calibration_for_policies",
           "CALIBRATION_NAME"]
