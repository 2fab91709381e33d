"""Scale-out on Ray: the ``--ray [ADDRESS]`` option of ``reach``, ``sweep``, ``reproduce`` and ``train``.

    snakenav reach --policy anisotropic --grid 49 --ray local       # a Ray instance on this machine
    ray start --head; snakenav reach ... --ray auto                  # the running cluster
    snakenav reach ... --ray 10.0.0.1:6379                           # a cluster's head node

The work of a command is cut into independent pieces (a chunk of targets, a ground's batch of
phases), each sent as one Ray task that runs the same function a local run calls and returns
its arrays; the driver (the process that runs ``snakenav``) writes each finished piece into the
run folder as the local run does, so a rerun resumes from them whatever ran them.  A task whose
worker dies is rerun by Ray (``--ray-retries``); every engine result is a pure function of its
snake's inputs (docs/engine.md), so the files are bit for bit those of a local run.  One progress
bar adds up what every task has reported.  Ray is imported only when ``--ray`` is given; it is the
optional extra ``pip install -e '.[ray]'``.  docs/cluster.md shows how to start a cluster.
"""

from __future__ import annotations

import logging
import re
import socket
import sys
import time
from contextlib import contextmanager
from dataclasses import asdict, dataclass, field
from typing import Any, Callable, Iterable, Iterator

import numba

from .extras import require
from .run_folders import InputError
from .validation import opt

RAY_INSTALL = "pip install -e '.[ray]'"
_HOST_PORT = re.compile(r"^(?:ray://)?(?P<host>[A-Za-z0-9]([A-Za-z0-9.-]*[A-Za-z0-9])?|\[[0-9A-Fa-f:.]+\]):(?P<port>\d{1,5})$")


class ClusterError(InputError):
    """Ray is missing, the cluster cannot be reached, or it lost a task for good; the message says which."""


def check_address(address: str | None) -> None:
    """Refuse (ValueError) an address that is not ``local``, ``auto``, ``HOST:PORT`` or ``ray://HOST:PORT``."""
    if address is None or address in ("local", "auto"):
        return
    m = _HOST_PORT.match(address) if isinstance(address, str) else None
    if m is None or not 1 <= int(m.group("port")) <= 65535:
        raise ValueError(f"--ray must be 'local' (start Ray on this machine), 'auto' (the cluster started here "
                         f"with `ray start`), HOST:PORT or ray://HOST:PORT with a port in 1..65535, got {address!r}")


@dataclass(frozen=True)
class RaySpec:
    """Where and how a command's tasks run on Ray (``address`` None: locally, without Ray)."""

    address: str | None = field(default=None, metadata=opt(
        "run the work as Ray tasks: 'local' (start Ray on this machine; the default when --ray has no value), "
        "'auto' (the cluster that `ray start` joined this machine to), HOST:PORT of a head node, or "
        "ray://HOST:PORT (Ray client); needs pip install -e '.[ray]' (default: no Ray, one process)",
        option="ray", nargs="?", const="local", metavar="ADDRESS"))
    cpus: int = field(default=1, metadata=opt(
        "CPUs (numba threads) per Ray task; a cluster of C CPUs runs C / N tasks at once", option="ray-cpus",
        metavar="N"))
    retries: int = field(default=3, metadata=opt(
        "times Ray reruns a task whose worker process or node died", option="ray-retries", metavar="N"))

    def __post_init__(self) -> None:
        check_address(self.address)
        if isinstance(self.cpus, bool) or not isinstance(self.cpus, int) or self.cpus < 1:
            raise ValueError(f"ray-cpus must be an int >= 1, got {self.cpus!r}")
        if isinstance(self.retries, bool) or not isinstance(self.retries, int) or self.retries < 0:
            raise ValueError(f"ray-retries must be an int >= 0, got {self.retries!r}")

    @property
    def enabled(self) -> bool:
        return self.address is not None

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def import_ray():
    """The ``ray`` module, or ClusterError naming the install command when it is missing."""
    try:
        ray = require("ray")
    except ImportError as exc:
        raise ClusterError(f"--ray needs Ray, which is not installed ({exc}); install it with {RAY_INSTALL}") from None
    return ray


def _probe(address: str, timeout: float = 5.0) -> None:
    """Fail fast (ClusterError) when nothing listens at HOST:PORT: ray.init would retry for a minute."""
    m = _HOST_PORT.match(address)
    host, port = m.group("host").strip("[]"), int(m.group("port"))
    try:
        socket.create_connection((host, port), timeout=timeout).close()
    except OSError as exc:
        raise ClusterError(f"cannot reach the Ray cluster at {address!r} ({exc.strerror or exc}); start its head "
                           f"node with `ray start --head --port {port}` (docs/cluster.md)") from None


class Cluster:
    """A connection to Ray, and the one way this package sends it work (:meth:`map`)."""

    def __init__(self, ray, spec: RaySpec):
        self.ray, self.spec = ray, spec

    @property
    def cpus(self) -> int:
        """CPUs of the whole cluster (at least 1)."""
        return max(1, int(self.ray.cluster_resources().get("CPU", 1)))

    @property
    def slots(self) -> int:
        """Tasks of ``spec.cpus`` CPUs that run at once."""
        return max(1, self.cpus // self.spec.cpus)

    def map(self, fn: Callable[..., Any], shared: dict[str, Any], jobs: Iterable[tuple[Any, dict[str, Any], float]],
            on_done: Callable[[Any, Any], None], bar=None, what: str = "task") -> None:
        """Run ``fn(**shared, **kwargs, bar=...)`` as one Ray task per job ``(key, kwargs, units)``.

        ``shared`` goes into Ray's object store once for all tasks (the controller, the task);
        ``units`` is the job's share of ``bar``'s total.  ``on_done(key, result)`` runs in the
        driver as each task finishes, in any order.  ``bar`` (a tqdm bar, or None) shows the
        sum of what the tasks report through their own bar (``update``; a lowered ``total``
        when a snake finishes early).  A task's exception is raised here as itself; a task
        lost ``spec.retries + 1`` times (its worker or node died) raises ClusterError.
        """
        self.submit(fn, shared, jobs, what).wait(on_done, bar)

    def submit(self, fn: Callable[..., Any], shared: dict[str, Any],
               jobs: Iterable[tuple[Any, dict[str, Any], float]], what: str = "task") -> "Batch":
        """Send the tasks of :meth:`map` and return at once; :meth:`Batch.wait` collects them."""
        ray = self.ray
        board = ray.remote(num_cpus=0)(ProgressBoard).remote()
        ref_shared = ray.put(shared)
        body = ray.remote(_task_body).options(num_cpus=self.spec.cpus, max_retries=self.spec.retries,
                                              retry_exceptions=False)
        pending: dict[Any, Any] = {}
        units: dict[Any, float] = {}
        for key, kwargs, share in jobs:
            pending[body.remote(fn, ref_shared, kwargs, board, key, self.spec.cpus, share)] = key
            units[key] = float(share)
        return Batch(self, board, pending, units, what)


class Batch:
    """Tasks sent by :meth:`Cluster.submit`, not collected yet."""

    def __init__(self, cluster: Cluster, board, pending: dict[Any, Any], units: dict[Any, float], what: str):
        self.cluster, self.board, self.pending, self.units, self.what = cluster, board, pending, units, what

    def wait(self, on_done: Callable[[Any, Any], None], bar=None) -> None:
        """Collect every task as :meth:`Cluster.map` describes; cancels the rest on an error."""
        ray, spec, pending, units = self.cluster.ray, self.cluster.spec, self.pending, self.units
        base_n = bar.n if bar is not None else 0.0
        base_total = (bar.total - sum(units.values())) if bar is not None else 0.0
        finished: dict[Any, tuple[float, float]] = {}  # key -> (done, lowered by)
        try:
            while pending:
                ready, _ = ray.wait(list(pending), num_returns=1, timeout=0.5)
                for ref in ready:
                    key = pending.pop(ref)
                    try:
                        result, done, lowered = ray.get(ref)
                    except ray.exceptions.RayTaskError as exc:
                        raise exc.as_instanceof_cause() from None
                    except (ray.exceptions.WorkerCrashedError, ray.exceptions.NodeDiedError,
                            ray.exceptions.ObjectLostError) as exc:
                        raise ClusterError(f"{self.what} {key} was lost {spec.retries + 1} times on the Ray cluster "
                                           f"(its worker or node died: {type(exc).__name__}); rerun the same "
                                           f"command to resume from the finished ones") from None
                    finished[key] = (done, lowered)
                    on_done(key, result)
                if bar is not None:
                    reported = ray.get(self.board.read.remote())
                    now = {**{k: v for k, v in reported.items() if k in units}, **finished}
                    total = base_total + sum(units[k] - now.get(k, (0.0, 0.0))[1] for k in units)
                    n = base_n + sum(v[0] for v in now.values())
                    if (n, total) != (bar.n, bar.total):  # redraw on news only (a log file gets no repeats)
                        bar.total, bar.n = total, n
                        bar.refresh()
        finally:
            self.cancel()

    def cancel(self) -> None:
        """Stop the tasks not collected yet (after an error or an interrupt)."""
        for ref in self.pending:
            self.cluster.ray.cancel(ref, force=True)
        self.pending = {}
        if self.board is not None:
            self.cluster.ray.kill(self.board)
            self.board = None


class ProgressBoard:
    """A Ray actor holding each task's progress: key -> (units done, total lowered by)."""

    def __init__(self):
        self.progress: dict[Any, tuple[float, float]] = {}

    def report(self, key, done: float, lowered: float) -> None:
        self.progress[key] = (float(done), float(lowered))

    def read(self) -> dict[Any, tuple[float, float]]:
        return dict(self.progress)


class _TaskBar:
    """The ``bar`` a task's function sees: counts like tqdm's, reported to the board at most twice a second."""

    def __init__(self, board, key, total: float):
        self.board, self.key = board, key
        self.n, self.total, self._total0, self._sent = 0.0, float(total), float(total), 0.0
        board.report.remote(key, 0.0, 0.0)  # a rerun task starts its count again

    @property
    def lowered(self) -> float:
        return self._total0 - self.total

    def update(self, n: float = 1) -> None:
        self.n += n
        self._maybe_send()

    def refresh(self) -> None:
        self._maybe_send()

    def set_description(self, *args, **kwargs) -> None:
        pass

    def _maybe_send(self) -> None:
        now = time.monotonic()
        if now - self._sent > 0.5:
            self._sent = now
            self.board.report.remote(self.key, self.n, self.lowered)


def _task_body(fn, shared: dict[str, Any], kwargs: dict[str, Any], board, key, cpus: int, units: float):
    """What one Ray task runs: ``fn`` with the engine on ``cpus`` threads; (result, done, lowered)."""
    numba.set_num_threads(max(1, min(int(cpus), numba.config.NUMBA_NUM_THREADS)))
    bar = _TaskBar(board, key, units)
    result = fn(**shared, **kwargs, bar=bar)
    return result, bar.n, bar.lowered


@contextmanager
def cluster_session(spec: RaySpec | None, command: str) -> Iterator[Cluster | None]:
    """A :class:`Cluster` for ``spec`` (None when it asks for no Ray), shut down afterwards.

    Connect before writing anything, so that an unreachable cluster leaves no run folder.  A
    process that is already connected (``ray.init`` called by a test or a notebook, or an
    outer ``snakenav reproduce``) keeps its connection and is not shut down here.
    """
    if spec is None or not spec.enabled:
        yield None
        return
    ray = import_ray()
    if ray.is_initialized():
        yield Cluster(ray, spec)
        return
    address = spec.address
    if address not in ("local", "auto"):
        _probe(address)
    try:
        ray.init(address=address, include_dashboard=False, logging_level=logging.WARNING,
                 configure_logging=True)
    except (ConnectionError, RuntimeError, ValueError, TimeoutError) as exc:
        hint = ("no cluster runs on this machine: start one with `ray start --head`, or give --ray local"
                if address == "auto" else "a cluster with token authentication, the default of `ray start --head` "
                "since Ray 2.59, needs RAY_AUTH_MODE=token here and its token in ~/.ray/auth_token or "
                "$RAY_AUTH_TOKEN; docs/cluster.md")
        msg = " ".join(str(exc).split()) or type(exc).__name__
        raise ClusterError(f"cannot reach the Ray cluster at {address!r}: {msg[:300]} ({hint})") from None
    print(f"snakenav {command}: on Ray ({address}): {int(ray.cluster_resources().get('CPU', 0))} CPUs, "
          f"{len([n for n in ray.nodes() if n.get('Alive')])} node(s)", file=sys.stderr)
    try:
        yield Cluster(ray, spec)
    finally:
        ray.shutdown()


__all__ = ["RaySpec", "Cluster", "Batch", "ClusterError", "cluster_session", "check_address", "import_ray", "RAY_INSTALL"]
