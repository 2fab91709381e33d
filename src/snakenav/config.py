"""Frozen, validated specifications: the one source of defaults.

Every physical and numerical value of the snake and its ground lives here, with the
reason for its default in ``docs/parameters.md``.  Specs are plain frozen dataclasses;
``validate()`` runs in ``__post_init__`` so an invalid spec cannot exist.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field, fields, make_dataclass, replace
from typing import Any

import numpy as np

from .validation import check_range, check_real, opt

GRAVITY = 9.81  # m/s^2
# time steps in one period at most: past it a step count is no longer exact (and no run that long fits)
MAX_STEPS_PER_PERIOD = 1e9

# Default resolution, chosen by the convergence study (docs/convergence.md): the cheapest
# (n_elem, dt) within 5 % of the converged forward speed, turning rate and contact forces.
DEFAULT_N_ELEM = 50
DEFAULT_DT = 2.5e-4

# Lateral wave envelope (head -> tail), N m: the co-author's terrain-snake values.
LATERAL_COEFFS = tuple(20.0 * c for c in (3.4e-3, 3.3e-3, 5.7e-3, 2.8e-3, 3.0e-3, 3.0e-3))
# Vertical (lifting) wave envelope (head -> tail), N m, at activation ratio A = 1: the
# co-author's head-weighted lift (a uniform lift of the same size flips the snake over).
VERTICAL_COEFFS = tuple(20.0 * c for c in (2.0e-3, 1.5e-3, 1.0e-3, 0.0, 0.0, 0.0))


def output_options(name: str, out: str | None, *, out_default: str | None = None, metavar: str = "DIR",
                   overwrite: str | None = None, progress: str | None = None, progress_default: bool = True) -> type:
    """A frozen dataclass of a command's output options, for its config to inherit, so that the
    fields ``out``, ``overwrite`` and ``progress`` are declared here only.

    ``out``: the help of ``--out``, a run folder (``metavar`` DIR) or a file (FILE, PNG ...);
    ``out_default``: its default (None: the command picks one, and ``out`` may be None);
    ``overwrite``, ``progress``: the help of those options, or None for a command without them;
    ``progress_default``: whether a progress bar shows by default.  :class:`RunOptions` is the
    set of the commands that write one run folder."""
    specs: list[tuple[str, Any, Any]] = []
    if out is not None:
        specs.append(("out", str if out_default is not None else str | None,
                      field(default=out_default, metadata=opt(out, metavar=metavar))))
    if overwrite is not None:
        specs.append(("overwrite", bool, field(default=False, metadata=opt(overwrite))))
    if progress is not None:
        specs.append(("progress", bool, field(default=progress_default, metadata=opt(progress))))
    cls = make_dataclass(name, specs, frozen=True)
    cls.__module__ = __name__
    cls.__doc__ = f"The output options of a command's config ({', '.join(s[0] for s in specs)})."
    return cls


RunOptions = output_options(
    "RunOptions", "run folder (default: a new folder runs/<command>-...-<date>-<time>)",
    overwrite="replace an existing run folder of the same command (reach: instead of resuming it)",
    progress="show a progress bar")
RunOptions.__doc__ = """The options of every command that writes a run folder (``simulate``, ``sweep``, ``reach``,
    ``train``, ``calibrate``): its config inherits them, so they are defined once.  A command's
    ``seed`` stays its own, because it seeds different things (initial headings, sampled
    actions, env slots and the learner)."""


class _Spec:
    """Mixin: dict round trip for specs made of scalars and tuples."""

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)  # type: ignore[call-overload]

    @classmethod
    def from_dict(cls, data: dict[str, Any]):
        names = {f.name for f in fields(cls)}  # type: ignore[arg-type]
        unknown = set(data) - names
        if unknown:
            raise ValueError(f"unknown {cls.__name__} field(s): {sorted(unknown)}")
        kwargs = {k: tuple(v) if isinstance(v, list) else v for k, v in data.items()}
        return cls(**kwargs)

    def replace(self, **changes):
        return replace(self, **changes)  # type: ignore[type-var]


@dataclass(frozen=True)
class SnakeSpec(_Spec):
    """A corn snake as a discrete Cosserat rod (Gazzola et al. 2018).

    Lengths in m, masses in kg, times in s, moduli in Pa, torques in N m.
    The rod lies along +x with its tail (node 0) at ``tail`` and its head at node ``n_elem``.
    """

    length: float = 0.8
    radius: float = 0.009
    mass: float = 0.20358
    n_elem: int = DEFAULT_N_ELEM
    dt: float = DEFAULT_DT
    youngs_modulus: float = 1.0e6
    shear_modulus: float | None = None  # None: E / 3 (incompressible, Poisson ratio 0.5)
    damping: float = 1.0e-2  # Rayleigh dissipation rate of translation [1/s]
    # rotational dissipation rate [1/s]; None: equal dissipation coefficients per unit length,
    # i.e. damping * (element mass / J), as PyElastica's AnalyticalLinearDamper(damping_constant)
    rotational_damping: float | None = None
    period: float = 1.0
    gravity: float = GRAVITY
    # ground contact (Gazzola et al. 2018, eq. 4.8): penalty stiffness [N/m per element],
    # normal damping [N s/m per element], contact tolerance [m], slip velocity tolerance [m/s]
    contact_stiffness: float = 1.0e2
    contact_damping: float = 1.0e-1
    surface_tol: float = 1.0e-4
    slip_velocity_tol: float = 1.0e-4
    # two-wave actuation: B-spline control coefficients head -> tail, wavelength in body lengths
    lateral_coeffs: tuple[float, ...] = LATERAL_COEFFS
    lateral_wavelength: float = 0.5
    vertical_coeffs: tuple[float, ...] = VERTICAL_COEFFS
    vertical_wavelength: float = 0.5
    ramp_time: float = 1.0  # torques ramp linearly from 0 over this time after a reset [s]
    # sampling of outputs inside one control interval (centre-of-mass track, mid-body forces)
    samples_per_period: int = 20

    def __post_init__(self) -> None:
        self.validate()

    # -- derived quantities -------------------------------------------------------------
    @property
    def G(self) -> float:
        return self.youngs_modulus / 3.0 if self.shear_modulus is None else self.shear_modulus

    @property
    def density(self) -> float:
        return self.mass / (math.pi * self.radius**2 * self.length)

    @property
    def steps_per_period(self) -> int:
        return int(round(self.period / self.dt))

    def stable_dt(self) -> float:
        """Largest stable position-Verlet step, estimated from the stiffest modes.

        Verlet is stable for dt < 2 / omega_max.  The fastest modes of the discrete rod are
        the axial (E) and shear (G) waves between neighbouring nodes,
        omega = 2 c / dl with c = sqrt(E/rho) or sqrt(alpha_c G/rho), and the element
        rotation resisted by shear, omega = 2 sqrt(alpha_c G / rho) / R; the contact spring
        adds omega = sqrt(k / m_node).  A safety factor 0.7 covers their coupling
        (measured: docs/convergence.md).
        """
        rho = self.density
        dl = self.length / self.n_elem
        alpha_c = 27.0 / 28.0
        c_axial = math.sqrt(self.youngs_modulus / rho)
        c_shear = math.sqrt(alpha_c * self.G / rho)
        m_node = self.mass / self.n_elem
        omegas = (
            2.0 * c_axial / dl,
            2.0 * c_shear / dl,
            2.0 * c_shear / self.radius,
            math.sqrt(self.contact_stiffness / m_node),
        )
        return 0.7 * 2.0 / max(omegas)

    # -- validation ---------------------------------------------------------------------
    def validate(self) -> None:
        for name in ("length", "radius", "mass", "youngs_modulus", "period", "dt"):
            check_range(name, getattr(self, name), lo=0.0, lo_open=True)
        if self.shear_modulus is not None:
            check_range("shear_modulus", self.shear_modulus, lo=0.0, lo_open=True)
        if self.rotational_damping is not None:
            check_range("rotational_damping", self.rotational_damping, lo=0.0)
        for name in ("damping", "gravity", "contact_stiffness", "contact_damping",
                     "surface_tol", "ramp_time"):
            check_range(name, getattr(self, name), lo=0.0)
        check_range("slip_velocity_tol", self.slip_velocity_tol, lo=0.0, lo_open=True)
        if not isinstance(self.n_elem, int) or isinstance(self.n_elem, bool):
            raise TypeError(f"n_elem must be an int, got {self.n_elem!r}")
        if not 4 <= self.n_elem <= 1000:
            raise ValueError(f"n_elem must be in [4, 1000], got {self.n_elem}")
        if self.radius >= self.length / 4:
            raise ValueError(
                f"radius must be < length/4 = {self.length / 4:g} for a slender rod, got {self.radius}")
        for name in ("lateral_coeffs", "vertical_coeffs"):
            coeffs = getattr(self, name)
            if len(coeffs) < 4:
                raise ValueError(f"{name} needs at least 4 cubic B-spline coefficients, got {len(coeffs)}")
            for c in coeffs:
                check_real(name, c)
        check_range("lateral_wavelength", self.lateral_wavelength, lo=0.0, lo_open=True)
        check_range("vertical_wavelength", self.vertical_wavelength, lo=0.0, lo_open=True)
        bound = self.stable_dt()
        if self.dt > bound:
            raise ValueError(
                f"dt = {self.dt:g} s exceeds the stability bound {bound:.3g} s for n_elem = "
                f"{self.n_elem}, E = {self.youngs_modulus:g} Pa (see SnakeSpec.stable_dt)")
        steps = self.period / self.dt
        if not math.isfinite(steps) or steps > MAX_STEPS_PER_PERIOD:
            raise ValueError(
                f"period / dt = {self.period:g} s / {self.dt:g} s is {steps:.3g} time steps per period, more than "
                f"the {MAX_STEPS_PER_PERIOD:.0e} a run can count; use a shorter period or a larger dt")
        if abs(steps - round(steps)) > 1e-6 * steps:
            raise ValueError(
                f"dt = {self.dt:g} s must divide the period {self.period:g} s into a whole number of steps")
        if not isinstance(self.samples_per_period, int) or self.samples_per_period < 1:
            raise ValueError(f"samples_per_period must be an int >= 1, got {self.samples_per_period!r}")
        if round(steps) % self.samples_per_period:
            raise ValueError(
                f"samples_per_period = {self.samples_per_period} must divide the {round(steps)} "
                f"time steps of one period")


FRICTION_PRESETS = {"anisotropic": 10.0, "isotropic": 1.0}


def friction_scale(spec: "SnakeSpec | None") -> dict[str, float]:
    """The snake quantities every ground's friction is scaled by (mu_f = L / (T^2 g Fr)): the one
    rule for uniform maps, courts and mesh faces (``FrictionClass.preset(..., **friction_scale(spec))``)."""
    spec = spec if spec is not None else SnakeSpec()
    return {"length": float(spec.length), "period": float(spec.period), "gravity": float(spec.gravity)}


@dataclass(frozen=True)
class HeadRaiseSpec(_Spec):
    """The head-raising input (the paper's Figure 4; its sizes are left to the paper's
    supplement, so these are our choices, docs/parameters.md).

    At activation h in [0, 1] (``Control.head_raise``) the interior node at arc length s from
    the head gets a vertical couple that raises the anterior segment, -h gain w (a L)^2 / 2
    (s / a)^couple_shape f for s <= a = segment (w = m g / L, the body's weight per length:
    gain = 1 with couple_shape = 2 holds the segment up as a cantilever against its own weight,
    gain > 1 lifts it; couple_shape = 0 gives the whole segment the root's couple), falling
    linearly to 0 at (1 + recovery) a (the body behind carries the moment through its contact).
    f = clip(1 - sin(pitch) / sin(max_pitch), 0, 1) fades the couple out as the node's pitch
    approaches max_pitch, so the segment settles raised (a constant couple turns it past
    vertical).  On the segment the lateral wave is scaled by alpha(s) = 1 - h (1 - a_l(s)), a_l
    running linearly from ``lateral_min`` at the head to ``lateral_end`` at s = a (None: the
    same, a constant), and the vertical wave likewise from ``vertical_min`` to ``vertical_end``;
    both factors rise linearly to 1 at (1 + recovery) a (the raised head is held, not swept or
    flapped).  Measured with the shipped anisotropic policy's gait (docs/parameters.md): these
    defaults hold the head ~2.4 R up whenever h = 1 and never blew up in 8 x 20 periods,
    switched on and off at random; the first choice (segment 0.2 L, gain 1.5, waves kept) blew
    up every snake within 5 periods.  The controllers switch it on and off (h = 0 or 1).
    ``snakenav tune-reflex`` searches these values (docs/adaptations.md).
    """

    segment: float = 0.1      # anterior segment raised, fraction of L
    gain: float = 4.0         # raising couple / the segment's own weight moment
    lateral_min: float = 0.5  # alpha at the head at full activation
    vertical_min: float = 0.0  # the vertical wave's factor at the head at full activation
    max_pitch: float = 30.0   # deg: the raising couple fades out as a node's pitch approaches this
    couple_shape: float = 2.0  # exponent of the couple's rise along the segment (2: the cantilever's moment)
    lateral_end: float | None = None   # alpha at the segment's end (None: lateral_min, a constant)
    vertical_end: float | None = None  # the vertical wave's factor at the segment's end (None: vertical_min)
    recovery: float = 1.0     # the taper behind the segment, in segment lengths

    def __post_init__(self) -> None:
        check_range("segment", self.segment, lo=0.0, hi=0.5, lo_open=True)
        check_range("max_pitch", self.max_pitch, lo=0.0, hi=90.0, lo_open=True)
        check_range("gain", self.gain, lo=0.0, hi=10.0)
        check_range("lateral_min", self.lateral_min, lo=0.0, hi=1.0)
        check_range("vertical_min", self.vertical_min, lo=0.0, hi=1.0)
        check_range("couple_shape", self.couple_shape, lo=0.0, hi=4.0)
        check_range("recovery", self.recovery, lo=0.0, hi=3.0, lo_open=True)
        for name in ("lateral_end", "vertical_end"):
            if getattr(self, name) is not None:
                check_range(name, getattr(self, name), lo=0.0, hi=1.0)
        if self.segment * (1.0 + self.recovery) > 1.0:
            raise ValueError(f"the raised segment and its taper, segment (1 + recovery) = {self.segment:g} x "
                             f"(1 + {self.recovery:g}) = {self.segment * (1 + self.recovery):g} L, reach beyond "
                             f"the body (at most 1 L)")

    def profiles(self, s_head, length: float, weight_per_length: float):
        """(raise_torque [N m], raise_lateral = 1 - alpha, raise_vertical = 1 - the vertical wave's
        factor) at full activation, per interior node at arc lengths ``s_head`` (fractions of L
        from the head)."""
        s = np.asarray(s_head, dtype=np.float64)
        a = self.segment
        base = weight_per_length * (a * length) ** 2 / 2.0
        inside = base * np.clip(s / a, 0.0, 1.0) ** self.couple_shape
        taper = np.clip((a * (1.0 + self.recovery) - s) / (a * self.recovery), 0.0, 1.0)
        torque = self.gain * np.where(s <= a, inside, base * taper)
        frac = np.clip(s / a, 0.0, 1.0)

        def drop(head: float, end: float | None) -> np.ndarray:
            end = head if end is None else end
            on_segment = (1.0 - head) + ((1.0 - end) - (1.0 - head)) * frac
            return np.where(s <= a, on_segment, (1.0 - end) * taper)

        return torque, drop(self.lateral_min, self.lateral_end), drop(self.vertical_min, self.vertical_end)


@dataclass(frozen=True)
class LiftAmplificationSpec(_Spec):
    """How the lift gain zeta >= 1 (``Control.lift_gain``, the paper's lift amplification) reaches
    the whole body, and its stability guard (our choices, docs/parameters.md).

    The vertical envelope beta_v(s) is head-weighted (under 10 % of its peak over the rear third), so multiplying
    it would lift the head only.  At gain zeta the envelope becomes
    beta_v(s) + (zeta - 1) max(beta_v(s), floor mean(beta_v)), so the extra lift is spread over
    the entire body (at least ``floor`` x the envelope's mean at every node), capped per node at
    max(beta_v(s), cap) [N m]: measured, a uniform envelope of 0.04 N m (the head value of the
    default lift at A = 1) keeps every element in contact on both grounds for 10 s at any phase,
    one of 0.08 N m lifts the body off and blows it up (docs/parameters.md).
    """

    floor: float = 1.0   # the extra envelope is at least floor x mean(beta_v) at every node
    cap: float = 0.04    # most vertical envelope per node [N m] that the gain may reach

    def __post_init__(self) -> None:
        check_range("floor", self.floor, lo=0.0, hi=10.0)
        check_range("cap", self.cap, lo=0.0, hi=1.0)

    def profiles(self, beta_v):
        """(extra envelope per unit zeta - 1, per-node cap) [N m] for the interior nodes."""
        b = np.asarray(beta_v, dtype=np.float64)
        extra = np.maximum(b, self.floor * b.mean())
        return extra, np.maximum(b, self.cap)


def froude_mu(length: float = 0.8, period: float = 1.0, froude: float = 0.1,
              gravity: float = GRAVITY) -> float:
    """Forward kinetic friction coefficient from the Froude number, Fr = (L/T^2)/(g mu_f).

    A ground with friction needs gravity > 0 (the open bound: mu_f scales as 1/g).
    """
    if not gravity > 0:
        raise ValueError(f"gravity must be > 0 m/s^2 on a ground with friction (its coefficients scale as "
                         f"1/g: mu_f = L / (T^2 g Fr)), got {gravity!r}")
    if not froude > 0:
        raise ValueError(f"the Froude number must be > 0 (mu_f = L / (T^2 g Fr)), got {froude!r}")
    return length / (period**2 * gravity * froude)


@dataclass(frozen=True)
class FrictionClass(_Spec):
    """Kinetic Coulomb coefficients of one ground material (forward, backward, transverse)."""

    name: str
    mu_f: float
    mu_b: float
    mu_t: float

    def __post_init__(self) -> None:
        for n in ("mu_f", "mu_b", "mu_t"):
            check_range(f"{self.name}.{n}", getattr(self, n), lo=0.0)

    @classmethod
    def preset(cls, name: str, froude: float = 0.1, length: float = 0.8, period: float = 1.0,
               backward_ratio: float = 1.5, gravity: float = GRAVITY) -> "FrictionClass":
        """``anisotropic`` (mu_t/mu_f = 10) or ``isotropic`` (mu_t/mu_f = 1) ground for a snake of
        ``length`` and gait ``period`` under ``gravity`` (mu_f from the Froude number)."""
        if name not in FRICTION_PRESETS:
            raise ValueError(f"unknown friction preset {name!r}; choose from {sorted(FRICTION_PRESETS)}")
        check_range("froude", froude, lo=0.0, lo_open=True)
        mu_f = froude_mu(length, period, froude, gravity)
        return cls(name, mu_f, backward_ratio * mu_f, FRICTION_PRESETS[name] * mu_f)


def _default_classes() -> tuple[FrictionClass, ...]:
    return (FrictionClass.preset("anisotropic"), FrictionClass.preset("isotropic"))


@dataclass(frozen=True)
class Region(_Spec):
    """One region of a friction map, in metres.  Later regions override earlier ones.

    kind: ``disc`` (params cx, cy, r), ``strip_x`` (a strip along X: y0, y1),
    ``strip_y`` (a strip along Y: x0, x1) or ``rect`` (x0, x1, y0, y1).
    """

    kind: str
    params: tuple[float, ...]
    material: str

    _NPARAMS = {"disc": 3, "strip_x": 2, "strip_y": 2, "rect": 4}

    def __post_init__(self) -> None:
        if self.kind not in self._NPARAMS:
            raise ValueError(f"unknown region kind {self.kind!r}; choose from {sorted(self._NPARAMS)}")
        if len(self.params) != self._NPARAMS[self.kind]:
            raise ValueError(f"region {self.kind!r} needs {self._NPARAMS[self.kind]} parameters, "
                             f"got {len(self.params)}: {self.params}")
        for p in self.params:
            check_real(f"{self.kind} parameter", p)
        if self.kind == "disc" and self.params[2] <= 0:
            raise ValueError(f"disc radius must be > 0, got {self.params[2]}")


@dataclass(frozen=True)
class FrictionMap(_Spec):
    """Friction coefficients over the ground as data: a base material plus regions.

    ``materials`` lists the friction classes; ``base`` names the material everywhere no
    region covers.  The map is looked up per element inside the compiled loop.
    """

    materials: tuple[FrictionClass, ...] = field(default_factory=_default_classes)
    base: str = "anisotropic"
    regions: tuple[Region, ...] = ()
    name: str = ""

    def __post_init__(self) -> None:
        names = [m.name for m in self.materials]
        if len(set(names)) != len(names):
            raise ValueError(f"duplicate material names in friction map: {names}")
        for n in [self.base] + [r.material for r in self.regions]:
            if n not in names:
                raise ValueError(f"friction map refers to unknown material {n!r}; known: {names}")

    def index(self, name: str) -> int:
        return [m.name for m in self.materials].index(name)

    @classmethod
    def uniform(cls, preset: str, froude: float = 0.1, **kw) -> "FrictionMap":
        mat = FrictionClass.preset(preset, froude=froude, **kw)
        return cls(materials=(mat,), base=preset, name=preset)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> "FrictionMap":
        return cls(
            materials=tuple(FrictionClass.from_dict(m) for m in data["materials"]),
            base=data["base"],
            regions=tuple(Region(r["kind"], tuple(r["params"]), r["material"]) for r in data["regions"]),
            name=data.get("name", ""),
        )

    def coefficients_at(self, x: float, y: float) -> tuple[float, float, float]:
        """(mu_f, mu_b, mu_t) at a point; the slow reference of the compiled lookup."""
        name = self.base
        for r in self.regions:
            p = r.params
            inside = {
                "disc": lambda: (x - p[0]) ** 2 + (y - p[1]) ** 2 <= p[2] ** 2,
                "strip_x": lambda: p[0] <= y <= p[1],
                "strip_y": lambda: p[0] <= x <= p[1],
                "rect": lambda: p[0] <= x <= p[1] and p[2] <= y <= p[3],
            }[r.kind]()
            if inside:
                name = r.material
        m = self.materials[self.index(name)]
        return (m.mu_f, m.mu_b, m.mu_t)
