"""``snakenav compile``: the CPU engine's specializations compiled into numba's cache ahead of
their first run (:mod:`snakenav.rod.precompile`).

Run it once after an install or an update (``make test`` does), in a container build, or
before starting many processes at once (Ray workers, test workers), which would otherwise
each compile the same specialization before any has cached it."""

from __future__ import annotations

from dataclasses import dataclass, field

from ..rod.precompile import GROUNDS, PRECISIONS, precompile
from ..validation import check_choice, check_int, opt

HELP = "compile the CPU engine (planes and meshes, float64 and float32) into numba's cache ahead of its first run"
_CHOICES = (*PRECISIONS, "both")
_GROUND_CHOICES = (*GROUNDS, "both")
_NAMES = {"plane": "planes and courts", "mesh": "meshes"}


@dataclass(frozen=True)
class Config:
    """One ``snakenav compile`` run."""

    precision: str = field(default="both", metadata=opt("the precisions to compile", choices=_CHOICES))
    ground: str = field(default="both", metadata=opt(
        "the ground kinds to compile: plane (uniform planes and friction courts), mesh, or both",
        choices=_GROUND_CHOICES))
    jobs: int = field(default=1, metadata=opt("specializations compiled at a time, each in its own process",
                                              metavar="N"))

    def __post_init__(self) -> None:
        check_choice("precision", self.precision, _CHOICES)
        check_choice("ground", self.ground, _GROUND_CHOICES)
        check_int("jobs", self.jobs, lo=1)


def run(config: Config) -> list[dict]:
    """Compile (or find in the cache) each specialization; one line each on stdout."""
    precisions = PRECISIONS if config.precision == "both" else (config.precision,)
    grounds = GROUNDS if config.ground == "both" else (config.ground,)
    kinds = [(g, p) for p in precisions for g in grounds]

    def report(res: dict) -> None:
        how = "compiled and cached" if res["compiled"] else "already in the cache"
        print(f"snakenav compile: {_NAMES[res['ground']]}, {res['precision']}: {how} ({res['seconds']:.1f} s)",
              flush=True)

    return precompile(kinds, jobs=config.jobs, report=report)
