"""The worlds of ``snakenav train --terrains SPEC``: a weighted mix of grounds, sampled per
episode group, for one navigator policy that works wherever the snake goes.

A spec is a comma-separated list of ``KIND[:ARG][=WEIGHT]`` (weight 1 when left out)::

    anisotropic=1,isotropic=1,courts=1,asphalt=2,gravel-sand=2
    asphalt:100-115=3,mesh:scans/site.obj=1

==============  =============================================================  ==========  ======
kind            world                                                          court [L]   time
==============  =============================================================  ==========  ======
anisotropic     the anisotropic plane                                          +-3         40 s
isotropic       the isotropic plane                                            +-3         40 s
courts[:SEEDS]  a random friction court (:func:`random_court`), one per seed   +-5         80 s
asphalt[:SEEDS] generated rough asphalt (:func:`snakenav.ground.generators.asphalt`)  +-3  60 s
gravel-sand[:SEEDS]  generated gravel with a sandy basin (Figure 5's complex terrain)  +-5  100 s
mars[:SEEDS]    a generated Mars-like field: fractal relief and rocks (:func:`~snakenav.ground.generators.mars`)  +-2.5  60 s
mesh:FILE       a mesh file (z up, metres, as ``--terrain FILE`` reads it)     its region  60 s
==============  =============================================================  ==========  ======

SEEDS is ``A-B`` (inclusive) or ``A+B+C``; the defaults are 100-10099 for courts and 100-103
for the generated terrains (each generated terrain is generated once into the terrain cache,
:mod:`snakenav.ground.terrain_cache`, and stays resident in memory while the run trains).
Seeds 0-99 are **held out for evaluation** (the paper's experiments use seed 1) and the paper's
courts I-IV are evaluation layouts: a spec naming them is refused, so no evaluation world can
leak into training by mistake.

Every episode starts from a random pose: the tail uniform over the world's court shrunk by 1 L
(so the head lies on it whatever the heading), the heading uniform; its target is drawn over
the court (the task's rule: at least the success radius from the head).  All worlds share the
observation scales and the anisotropic phase remap, so a policy's actions mean the same on every
ground and the policy has to tell the grounds apart from what it senses (H1, H2).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from ..config import FrictionClass, FrictionMap, Region, SnakeSpec, friction_scale
from ..ground.contact import Ground
from ..ground.loading import MeshLoad, index_terrain
from ..ground.terrain_cache import cache_path, cached_terrain
from .task import EDGE_MARGIN, TaskSpec

KINDS = ("anisotropic", "isotropic", "courts", "asphalt", "gravel-sand", "mars", "mesh")
SEEDED = ("courts", "asphalt", "gravel-sand", "mars")
EVALUATION_SEEDS = range(0, 100)  # held out: never a training world
DEFAULT_SEEDS = {"courts": range(100, 10100), "asphalt": range(100, 104), "gravel-sand": range(100, 104),
                 "mars": range(100, 104)}
# kind -> (court half-width [L], time limit [s]); a mesh file's court is its region
WORLD_TASKS = {"anisotropic": (3.0, 40.0), "isotropic": (3.0, 40.0), "courts": (5.0, 80.0),
               "asphalt": (3.0, 60.0), "gravel-sand": (5.0, 100.0), "mars": (2.5, 60.0), "mesh": (None, 60.0)}
START_MARGIN = 1.0  # L: the tail starts this far inside the court, so the head lies on it for any heading
MAX_SEEDS = 100_000
DEFAULT_GROUP_SIZE = 8  # snakes per world at a time (docs/results/navigator.md: groups of 8 cost about 20 %)
DEFAULT_ROTATE_EPISODES = 4.0  # a group's world lasts this many of its time limits
EVALUATION_SEED = 1  # the held-out world of each generated kind: the paper's experiments' seed
# the complex terrain's evaluation protocol (Figure 5e) in L: the tail, the target square
COMPLEX_TAIL = (1.0, -3.75)
COMPLEX_TARGETS = (2.125, 4.125, -1.0, 1.0)
# the held-out world of each kind, by name (TerrainMix.evaluation_tasks builds them; figures and cards label by it)
HELD_OUT_WORLDS = {"anisotropic": "anisotropic", "isotropic": "isotropic", "courts": "court I",
                   "asphalt": f"asphalt seed {EVALUATION_SEED}",
                   "gravel-sand": f"gravel-sand seed {EVALUATION_SEED} (Figure 5e)", "mars": f"mars seed {EVALUATION_SEED}"}


class TerrainSpecError(ValueError):
    """A ``--terrains`` spec that cannot be used (the message names the bad item)."""


@dataclass(frozen=True)
class MixEntry:
    """One item of a spec: a world kind, its weight and its seeds (or mesh file)."""

    kind: str
    weight: float
    seeds: tuple[int, ...] = ()
    path: str | None = None

    @property
    def label(self) -> str:
        if self.kind == "mesh":
            return f"mesh:{self.path}"
        if self.kind in SEEDED:
            return f"{self.kind}:{_seed_text(self.seeds)}"
        return self.kind


@dataclass(frozen=True)
class World:
    """One world of the mix: its kind, name (``asphalt/seed=103``), task and seed or file."""

    kind: str
    name: str
    task: TaskSpec
    seed: int | None = None
    path: str | None = None


def _seed_text(seeds: tuple[int, ...]) -> str:
    if len(seeds) > 2 and list(seeds) == list(range(seeds[0], seeds[-1] + 1)):
        return f"{seeds[0]}-{seeds[-1]}"
    return "+".join(str(s) for s in seeds)


def _parse_seeds(text: str, item: str) -> tuple[int, ...]:
    try:
        if "-" in text:
            lo, _, hi = text.partition("-")
            a, b = int(lo), int(hi)
            if b < a:
                raise TerrainSpecError(f"--terrains item {item!r}: the seed range {text!r} is empty")
            if b - a + 1 > MAX_SEEDS:
                raise TerrainSpecError(f"--terrains item {item!r}: at most {MAX_SEEDS} seeds, got {b - a + 1}")
            seeds = tuple(range(a, b + 1))
        else:
            seeds = tuple(dict.fromkeys(int(t) for t in text.split("+")))
    except ValueError:
        raise TerrainSpecError(f"--terrains item {item!r}: seeds must be A-B or A+B+C (integers), got {text!r}") \
            from None
    held = [s for s in seeds if s in EVALUATION_SEEDS]
    if held:
        raise TerrainSpecError(f"--terrains item {item!r}: seed {held[0]} is an evaluation seed (seeds "
                               f"{EVALUATION_SEEDS.start}-{EVALUATION_SEEDS.stop - 1} are held out for evaluation); "
                               f"train on seeds >= {EVALUATION_SEEDS.stop}")
    if any(s < 0 for s in seeds):
        raise TerrainSpecError(f"--terrains item {item!r}: seeds must be >= 0")
    return seeds


def parse_terrains(spec: str) -> tuple[MixEntry, ...]:
    """The entries of a ``--terrains`` spec (see the module docstring); TerrainSpecError names
    the bad item: an unknown kind, a bad or negative weight, an evaluation seed, a missing file."""
    if not isinstance(spec, str) or not spec.strip():
        raise TerrainSpecError(f"--terrains needs KIND[:ARG][=WEIGHT] items separated by commas, got {spec!r}")
    entries = []
    for item in (t.strip() for t in spec.split(",")):
        if not item:
            raise TerrainSpecError(f"--terrains {spec!r}: an empty item (two commas in a row?)")
        head, eq, wtext = item.rpartition("=") if "=" in item else (item, "", "")
        weight = 1.0
        if eq:
            try:
                weight = float(wtext)
            except ValueError:
                raise TerrainSpecError(f"--terrains item {item!r}: the weight {wtext!r} is not a number") from None
            if not math.isfinite(weight) or weight < 0:
                raise TerrainSpecError(f"--terrains item {item!r}: a weight must be a finite number >= 0, "
                                       f"got {wtext}")
        kind, colon, arg = head.partition(":")
        kind = kind.strip().lower()
        if kind in ("court-i", "court-ii", "court-iii", "court-iv"):
            raise TerrainSpecError(f"--terrains item {item!r}: the paper's courts I-IV are evaluation layouts; train "
                                   f"on random courts ('courts') and evaluate on them")
        if kind not in KINDS:
            raise TerrainSpecError(f"--terrains item {item!r}: unknown kind {kind!r}; choose from {', '.join(KINDS)}")
        if kind == "mesh":
            path = arg.strip()
            if not colon or not path:
                raise TerrainSpecError(f"--terrains item {item!r}: give the mesh file as mesh:FILE")
            if not Path(path).expanduser().is_file():
                raise TerrainSpecError(f"--terrains item {item!r}: no mesh file {path!r}")
            entries.append(MixEntry(kind, weight, path=path))
        elif kind in SEEDED:
            seeds = _parse_seeds(arg.strip(), item) if colon else tuple(DEFAULT_SEEDS[kind])
            entries.append(MixEntry(kind, weight, seeds=seeds))
        else:
            if colon:
                raise TerrainSpecError(f"--terrains item {item!r}: the {kind} plane takes no argument")
            entries.append(MixEntry(kind, weight))
    labels = [e.label for e in entries]
    dup = [x for x in labels if labels.count(x) > 1]
    if dup:
        raise TerrainSpecError(f"--terrains {spec!r}: {dup[0]!r} is given twice")
    if sum(e.weight for e in entries) <= 0:
        raise TerrainSpecError(f"--terrains {spec!r}: every weight is 0; give at least one a weight > 0")
    return tuple(entries)


def random_court(seed: int, snake: SnakeSpec | None = None) -> FrictionMap:
    """A random friction court: a base material (anisotropic or isotropic) and one to three
    regions of the other one (discs of radius 1-4 L, strips and rectangles 1-4 L wide) placed
    within 3 L of the centre; sizes in the snake's L, friction scaled for it as on the paper's
    courts.  The same seed gives the same court."""
    spec = snake or SnakeSpec()
    L = spec.length
    rng = np.random.default_rng([int(seed), 0xC0_0C])
    base, other = ("anisotropic", "isotropic") if rng.random() < 0.5 else ("isotropic", "anisotropic")
    regions = []
    for _ in range(int(rng.integers(1, 4))):
        kind = ("disc", "strip_x", "strip_y", "rect")[int(rng.integers(0, 4))]
        cx, cy = rng.uniform(-3.0, 3.0, 2) * L
        if kind == "disc":
            params = (cx, cy, rng.uniform(1.0, 4.0) * L)
        elif kind == "rect":
            hx, hy = rng.uniform(0.5, 2.0, 2) * L
            params = (cx - hx, cx + hx, cy - hy, cy + hy)
        else:
            c, h = (cy, cx)[kind == "strip_y"], rng.uniform(0.5, 2.0) * L
            params = (c - h, c + h)
        regions.append(Region(kind, tuple(float(p) for p in params), other))
    scale = friction_scale(spec)
    materials = tuple(FrictionClass.preset(m, **scale) for m in ("anisotropic", "isotropic"))
    return FrictionMap(materials=materials, base=base, regions=tuple(regions), name=f"random-court-{seed}")


class TerrainMix:
    """The worlds of a spec for one snake: ``sample(rng)`` draws a world (kind by weight, then a
    seed uniformly), ``ground(world)`` its :class:`~snakenav.ground.contact.Ground` (meshes
    generated or loaded once and kept), ``start(world)`` its start-pose sampler."""

    def __init__(self, spec: str | tuple[MixEntry, ...], snake: SnakeSpec | None = None, base: TaskSpec | None = None):
        self.entries = parse_terrains(spec) if isinstance(spec, str) else tuple(spec)
        self.snake = snake or SnakeSpec()
        self.base = base or TaskSpec()
        w = np.array([e.weight for e in self.entries], dtype=np.float64)
        self.weights = w / w.sum()
        self._grounds: dict[str, Ground] = {}
        self._tasks: dict[str, TaskSpec] = {}

    def sample(self, rng: np.random.Generator) -> World:
        entry = self.entries[int(rng.choice(len(self.entries), p=self.weights))]
        seed = int(entry.seeds[int(rng.integers(0, len(entry.seeds)))]) if entry.kind in SEEDED else None
        return self.world(entry, seed)

    def world(self, entry: MixEntry, seed: int | None = None) -> World:
        name = entry.kind if seed is None and entry.path is None else (
            f"mesh:{entry.path}" if entry.kind == "mesh" else f"{entry.kind}/seed={seed}")
        task = self._tasks.get(name)
        if task is None:
            task = self._task(entry, name, seed)
            self._tasks[name] = task
        return World(entry.kind, name, task, seed, entry.path)

    def _task(self, entry: MixEntry, name: str, seed: int | None) -> TaskSpec:
        half, time_limit = WORLD_TASKS[entry.kind]
        L = self.snake.length
        fields = dict(remap="anisotropic", time_limit=time_limit, tail=(0.0, 0.0), heading=0.0, targets=None,
                      terrain=None, friction="isotropic" if entry.kind == "isotropic" else "anisotropic")
        if entry.kind == "mesh":
            x0, x1, y0, y1 = self.ground(World(entry.kind, name, self.base, seed, entry.path)).mesh.region
            m = (EDGE_MARGIN + START_MARGIN) * L
            sq = (x0 + m, x1 - m, y0 + m, y1 - m)
            if sq[0] >= sq[1] or sq[2] >= sq[3]:
                raise TerrainSpecError(f"--terrains mesh {entry.path!r}: its region {x1 - x0:g} x {y1 - y0:g} m is too "
                                       f"small for the snake (it needs more than {2 * m:g} m a side)")
            half = max(abs(v) for v in sq) / L
            if half > self.base.distance_max:
                raise TerrainSpecError(f"--terrains mesh {entry.path!r}: its region reaches {half:.3g} L from the "
                                       f"origin, past the observation's distance scale of {self.base.distance_max:g} L;"
                                       f" translate it to the origin (snakenav terrain) or crop it")
            fields.update(targets=tuple(float(v) for v in sq), tail=(0.5 * (sq[0] + sq[1]), 0.5 * (sq[2] + sq[3])))
        fields["target_half_width"] = half
        return replace(self.base, **fields)

    def ground(self, world: World) -> Ground:
        """The world's ground for the mix's snake (a mesh kept once built)."""
        g = self._grounds.get(world.name)
        if g is not None:
            return g
        scale = friction_scale(self.snake)
        sensing = self.base.lateral_sensing
        if world.kind in ("anisotropic", "isotropic"):
            g = Ground(friction=FrictionMap.uniform(world.kind, **scale), lateral_sensing=sensing)
        elif world.kind == "courts":
            g = Ground(friction=random_court(world.seed, self.snake), lateral_sensing=sensing)
        else:
            if world.kind == "mesh":
                mesh = MeshLoad().load(str(Path(world.path).expanduser()), default_class="anisotropic")
            else:
                mesh, _ = cached_terrain(world.kind, world.seed)
            g = Ground(friction=FrictionMap.uniform("anisotropic", **scale), mesh=index_terrain(mesh, snake=self.snake),
                       lateral_sensing=sensing)
        self._grounds[world.name] = g
        return g

    def start(self, world: World):
        """The world's start-pose sampler rng -> (tail (2,) [m], heading [rad]): the tail uniform
        over its start square (the court shrunk by 1 L), the heading uniform."""
        L = self.snake.length
        x0, x1, y0, y1 = world.task.target_square(L)
        m = START_MARGIN * L
        lo, hi = np.array([x0 + m, y0 + m]), np.array([x1 - m, y1 - m])

        def draw(rng: np.random.Generator):
            return rng.uniform(lo, hi), float(rng.uniform(-math.pi, math.pi))

        return draw

    def evaluation_tasks(self) -> dict[str, TaskSpec]:
        """The held-out evaluation world of each kind in the mix, as a task (the start and targets of
        the paper's protocol there): the planes' flat task; court I for the random courts; asphalt
        and gravel-sand seed 1 (the paper's experiments' terrains, held out of training), the latter
        with Figure 5e's start and target square; mars seed 1 (tail at the origin, +-2.5 L, 60 s).
        A mesh file has none (it is a training world)."""
        L = self.snake.length
        common = dict(remap="anisotropic", heading=0.0, tail=(0.0, 0.0), targets=None, terrain=None)
        out: dict[str, TaskSpec] = {}
        for kind in dict.fromkeys(e.kind for e in self.entries if e.weight > 0):
            half, time_limit = WORLD_TASKS[kind]
            if kind in ("anisotropic", "isotropic"):
                fields = dict(friction=kind)
            elif kind == "courts":
                fields = dict(friction="court-I")
            elif kind in ("asphalt", "mars"):
                fields = dict(friction="anisotropic", terrain=str(cache_path(kind, EVALUATION_SEED)))
            elif kind == "gravel-sand":
                fields = dict(friction="anisotropic", terrain=str(cache_path(kind, EVALUATION_SEED)),
                              tail=tuple(v * L for v in COMPLEX_TAIL), targets=tuple(v * L for v in COMPLEX_TARGETS))
            else:
                continue
            out[kind] = replace(self.base, **{**common, **fields, "target_half_width": half, "time_limit": time_limit})
        return out

    def describe(self) -> list[dict]:
        """The entries as data (for the model card and config)."""
        return [{"kind": e.kind, "weight": e.weight, "share": float(p),
                 **({"seeds": _seed_text(e.seeds)} if e.seeds else {}), **({"path": e.path} if e.path else {})}
                for e, p in zip(self.entries, self.weights)]


__all__ = ["DEFAULT_GROUP_SIZE", "DEFAULT_ROTATE_EPISODES", "HELD_OUT_WORLDS", "KINDS", "EVALUATION_SEEDS", "DEFAULT_SEEDS", "WORLD_TASKS", "MixEntry", "World", "TerrainMix",
           "TerrainSpecError", "parse_terrains", "random_court"]
