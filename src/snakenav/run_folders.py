"""Run folders: one folder per command run, with its config, version and git commit.

A run folder holds ``config.json`` (the command's full typed config, the snakenav version
and the git commit of the source tree) next to the results (``.npz`` arrays, ``.csv``
tables, figures).  Folders are never silently overwritten.
"""

from __future__ import annotations

import contextlib
import csv
import fcntl
import io
import json
import math
import os
import platform
import re
import shutil
import subprocess
import time
from datetime import datetime, timezone
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path
from typing import Any, Iterable, Mapping

import numpy as np

CONFIG_NAME = "config.json"


class RunFolderExists(FileExistsError):
    """The run folder exists and is not empty, and overwriting was not asked for."""


class InputError(ValueError):
    """An input file (terrain, heightmap) cannot be read or used; the message says why.

    The CLI reports it as a usage error (exit status 2).
    """


def package_version(name: str = "snakenav") -> str:
    try:
        return version(name)
    except PackageNotFoundError:
        return "unknown"


def git_commit(where: str | Path | None = None) -> str:
    """``git rev-parse HEAD`` of the repository holding ``where`` (default: this package).

    A ``+dirty`` suffix marks uncommitted changes to tracked files; ``unknown`` when git or
    the repository is not available (an installed wheel).
    """
    where = Path(where) if where is not None else Path(__file__).resolve().parent
    try:
        head = subprocess.run(["git", "rev-parse", "HEAD"], cwd=where, capture_output=True,
                              text=True, timeout=10, check=True).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=where,
                               capture_output=True, text=True, timeout=10, check=True).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return "unknown"
    return head + ("+dirty" if dirty else "") if head else "unknown"


def cpu_model() -> str:
    """This machine's CPU model (``/proc/cpuinfo``, else what ``platform`` says)."""
    try:
        with open("/proc/cpuinfo") as fh:
            for line in fh:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine() or "unknown CPU"


def provenance() -> dict[str, Any]:
    """Version, commit, time and library versions recorded with every run."""
    return {
        "snakenav_version": package_version(),
        "git_commit": git_commit(),
        "created_utc": datetime.now(timezone.utc).isoformat(timespec="seconds"),
        "python": platform.python_version(),
        "numpy": package_version("numpy"),
        "numba": package_version("numba"),
        # the engine's working precision of the process (rod.backends.set_precision keeps it in the environment)
        "engine_precision": os.environ.get("SNAKENAV_PRECISION") or "float64",
    }


MARKER_NAME = ".snakenav-run.json"
LOCK_NAME = ".snakenav.lock"


class RunFolderBusy(RunFolderExists):
    """Another snakenav process is writing into the run folder (it holds the folder's lock)."""


def check_out_path(path: str | Path, what: str = "--out") -> Path:
    """``path`` as a Path, refused (InputError) when it cannot become a folder or file.

    Refused: an empty string, a path below an existing file, and a path whose nearest
    existing ancestor is not writable (``/proc/...``, a read-only mount).
    """
    if path is None or not str(path).strip():
        raise InputError(f"{what} must name a folder, got an empty string")
    path = Path(path)
    probe = path.parent if path.name else path
    while not probe.exists() and probe != probe.parent:
        probe = probe.parent
    if probe.exists() and not probe.is_dir():
        raise InputError(f"{what} {str(path)!r} lies below {str(probe)!r}, which is a file, not a folder")
    if not os.access(probe, os.W_OK | os.X_OK):
        raise InputError(f"{what} {str(path)!r}: cannot write into {str(probe)!r} (permission denied or "
                         f"read-only file system)")
    return path


def out_path(given: str | Path | None, default: str) -> Path:
    """The run folder to write: ``given`` (checked; an empty string is refused) or, when no
    ``--out`` was given, ``default`` formatted with the current time (``runs/reach-%Y%m%d-%H%M%S``)."""
    if given is None:
        return check_out_path(datetime.now().strftime(default))
    return check_out_path(given)


def read_marker(folder: str | Path) -> dict[str, Any] | None:
    """The run marker of ``folder`` (the command and status snakenav wrote), None if absent or unreadable.

    A run folder written before markers existed counts when its ``config.json`` carries
    snakenav's provenance (``command``, ``snakenav_version``, ``git_commit``, ``created_utc``);
    its status is then 'unknown'.
    """
    folder = Path(folder)
    try:
        data = json.loads((folder / MARKER_NAME).read_text())
    except (OSError, ValueError):
        try:
            cfg = json.loads((folder / CONFIG_NAME).read_text())
        except (OSError, ValueError):
            return None
        keys = ("command", "snakenav_version", "git_commit", "created_utc", "config")
        if isinstance(cfg, dict) and all(k in cfg for k in keys) and isinstance(cfg["command"], str):
            return {"command": cfg["command"], "status": "unknown", "legacy": True}
        return None
    return data if isinstance(data, dict) and isinstance(data.get("command"), str) else None


def write_marker(folder: str | Path, command: str, status: str = "running", failed: str | None = None) -> None:
    """Mark ``folder`` as a snakenav run of ``command``; ``status`` is 'running' or 'complete';
    ``failed`` (a complete run whose every snake the engine flagged) is recorded as ``"failed": why``."""
    atomic_write_text(Path(folder) / MARKER_NAME, json.dumps(
        {"command": command, "status": status, "pid": os.getpid(), "snakenav_version": package_version(),
         "updated_utc": datetime.now(timezone.utc).isoformat(timespec="seconds"),
         **({"failed": str(failed)} if failed else {})}) + "\n")


_LOCKS: dict[str, Any] = {}


def lock_run_folder(folder: str | Path) -> None:
    """Hold ``folder``'s lock until this process ends (RunFolderBusy if another process holds it).

    The lock is an advisory ``flock`` on ``.snakenav.lock``: the kernel releases it when the
    holder exits, killed or not, so a stale lock never blocks a resume.
    """
    folder = Path(folder)
    key = str(folder.resolve())
    if key in _LOCKS:
        return
    path = folder / LOCK_NAME
    fh = open(path, "a+")
    try:
        fcntl.flock(fh.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        fh.seek(0)
        holder = fh.read().strip() or "unknown"
        fh.close()
        raise RunFolderBusy(f"run folder {str(folder)!r} is in use by another snakenav process (pid {holder}); "
                            f"wait for it to finish or choose another --out") from None
    fh.seek(0)
    fh.truncate()
    fh.write(str(os.getpid()))
    fh.flush()
    _LOCKS[key] = fh
    _remove_stale_temporaries(folder)


_TEMPORARY = re.compile(r"^\..+\.tmp-\d+$")  # the names of `temporary_path`: .NAME.tmp-PID


def temporary_path(path: str | Path) -> Path:
    """Where to write ``path`` (a file or a folder) before renaming it into place: ``.NAME.tmp-PID``
    beside it. A process killed before the rename leaves it; the next process to take the run
    folder's lock removes it (:func:`lock_run_folder`)."""
    path = Path(path)
    return path.with_name(f".{path.name}.tmp-{os.getpid()}")


def _remove_stale_temporaries(folder: Path) -> None:
    """Delete every `temporary_path` under ``folder``. Called with the folder's lock just taken:
    no other snakenav process writes there, so each one is what a killed writer left."""
    for p in sorted(folder.rglob(".*.tmp-*")):
        if not _TEMPORARY.match(p.name):
            continue
        if p.is_dir():
            shutil.rmtree(p, ignore_errors=True)
        else:
            try:
                p.unlink()
            except OSError:  # gone already (inside a folder removed above)
                pass


def held_folders() -> list[Path]:
    """The run folders whose lock this process holds, in the order taken (relative to the
    current folder when below it)."""
    here = Path.cwd().resolve()
    out = []
    for key in _LOCKS:
        p = Path(key)
        out.append(p.relative_to(here) if p.is_relative_to(here) else p)
    return out


def discard_temporaries() -> None:
    """Delete this process's own `temporary_path` files and folders in every run folder it holds
    (the CLI does when a command fails: a write that failed on a full disk must not keep the
    space; a half-written checkpoint folder goes too)."""
    suffix = f".tmp-{os.getpid()}"
    for key in list(_LOCKS):
        for p in sorted(Path(key).rglob(f".*{suffix}")):
            if not _TEMPORARY.match(p.name):
                continue
            if p.is_dir():
                shutil.rmtree(p, ignore_errors=True)
            else:
                with contextlib.suppress(OSError):
                    p.unlink()


def unlock_run_folder(folder: str | Path) -> None:
    fh = _LOCKS.pop(str(Path(folder).resolve()), None)
    if fh is not None:
        fh.close()


# run folders replaced with --overwrite whose old content is kept aside until the new run has
# started cleanly: new folder -> the old folder's temporary name beside it
_REPLACED: dict[str, Path] = {}


def create_run_folder(path: str | Path, overwrite: bool = False, command: str | None = None) -> Path:
    """Create the run folder ``path`` of ``command`` (locked, marked) and return it.

    An existing empty folder is used as is.  A non-empty one is refused unless ``overwrite``,
    and even then only a snakenav run folder of the same command (one holding the marker
    ``.snakenav-run.json`` that names ``command``) is replaced, so that ``--out ~ --overwrite``
    cannot delete an unrelated folder.  The old run is not deleted at once: it is renamed
    beside the new one and removed by :func:`run_started` (when the new run has started
    cleanly) or put back by :func:`restore_replaced` (when it failed before that).
    """
    path = check_out_path(path)
    if path.exists() and not path.is_dir():
        raise RunFolderExists(f"run folder {str(path)!r} exists and is not a folder")
    # a folder holding only snakenav's own debris (its marker, lock, or the marker's temporary) is
    # a start killed or failed (a full disk) before it wrote anything: it is used as if empty
    if path.is_dir() and not all(_is_debris(p) for p in path.iterdir()):
        if not overwrite:
            raise RunFolderExists(
                f"run folder {str(path)!r} exists and is not empty; pass --overwrite to replace it "
                f"or choose another --out")
        marker = read_marker(path)
        if marker is None:
            raise RunFolderExists(
                f"refusing to overwrite {str(path)!r}: it is not a snakenav run folder (no {MARKER_NAME} "
                f"marker); it was left as it is")
        if command is not None and marker["command"] != command:
            raise RunFolderExists(
                f"refusing to overwrite {str(path)!r}: it holds a `snakenav {marker['command']}` run, not a "
                f"`snakenav {command}` run; it was left as it is")
        lock_run_folder(path)  # refuses while another process writes there
        unlock_run_folder(path)
        aside = path.parent / f".{path.name}.replaced-{os.getpid()}-{int(time.time() * 1000)}"
        os.replace(path, aside)
        _REPLACED[str(path.resolve())] = aside
    created = not path.is_dir()
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise InputError(f"cannot create run folder {str(path)!r}: {exc.strerror or exc}") from None
    lock_run_folder(path)
    if command is not None:
        try:
            write_marker(path, command)
        except BaseException:
            if created:  # nothing of the run exists yet: leave no folder behind
                unlock_run_folder(path)
                shutil.rmtree(path, ignore_errors=True)
            raise
    return path


def _is_debris(p: Path) -> bool:
    """Whether ``p`` (an entry of a run folder) is one of the files a start that wrote nothing leaves:
    the marker, the lock, or the marker's temporary."""
    if p.name in (MARKER_NAME, LOCK_NAME):
        return True
    return bool(_TEMPORARY.match(p.name)) and p.name.startswith(f".{MARKER_NAME}.tmp-") and not p.is_dir()


def run_started(folder: str | Path) -> None:
    """The run in ``folder`` has started cleanly: delete the run it replaced (if any)."""
    aside = _REPLACED.pop(str(Path(folder).resolve()), None)
    if aside is not None:
        shutil.rmtree(aside, ignore_errors=True)


# the exit status of a command whose run completed but failed: every snake flagged by the engine's
# guards (numerical blow-up, deep penetration), so that its results are all failures
EXIT_FAILED = 3
_FAILED: list[tuple[Path, str]] = []


def finish_run(folder: str | Path, command: str, failed: str | None = None) -> None:
    """Mark the run in ``folder`` complete (its marker's status; written last) and drop what it replaced.

    ``failed``: why the run failed although every result was written (every snake flagged). The
    marker stays ``complete`` (a rerun would compute the same) and says ``"failed": failed``; the
    CLI then ends with :data:`EXIT_FAILED` and one line (:func:`take_failed_runs`).
    """
    run_started(folder)
    write_marker(folder, command, status="complete", failed=failed)
    if failed:
        _FAILED.append((Path(folder), str(failed)))
    unlock_run_folder(folder)


def run_failed(folder: str | Path) -> str | None:
    """Why the complete run in ``folder`` failed (its marker's ``failed``), None if it did not."""
    marker = read_marker(folder) or {}
    return marker.get("failed") if marker.get("status") == "complete" else None


def take_failed_runs() -> list[tuple[Path, str]]:
    """(folder, why) of every run this process finished as failed since the last call."""
    out = list(_FAILED)
    _FAILED.clear()
    return out


def run_started_all() -> None:
    """Every run of this process has started cleanly: delete what they replaced."""
    for key in list(_REPLACED):
        run_started(key)


def release_all() -> None:
    """Release every run-folder lock this process holds (the CLI does at the end of a command)."""
    for key in list(_LOCKS):
        unlock_run_folder(key)


def restore_replaced() -> list[Path]:
    """Put back every run folder replaced by this process whose new run never started; returns them."""
    restored = []
    for key, aside in list(_REPLACED.items()):
        new = Path(key)
        unlock_run_folder(new)
        shutil.rmtree(new, ignore_errors=True)
        os.replace(aside, new)
        restored.append(new)
        del _REPLACED[key]
    return restored


def run_is_complete(folder: str | Path) -> bool:
    marker = read_marker(folder)
    return marker is not None and marker.get("status") == "complete"


def atomic_write_text(path: str | Path, text: str) -> Path:
    """Write ``text`` (UTF-8) to ``path`` through a temporary file and a rename: never a half-written file."""
    return atomic_write_bytes(path, text.encode("utf-8"))


@contextlib.contextmanager
def atomic_file(path: str | Path):
    """``with atomic_file(path) as fh:`` writes ``path`` atomically: ``fh`` is the binary file
    of its :func:`temporary_path`, renamed onto ``path`` when the block ends without an error (a
    file handle, so that writers which add a suffix to a name, numpy's savez or SB3's save,
    write exactly there).  On any error the temporary is removed, and an OSError that names no
    file (``No space left on device`` from a write) is raised again naming ``path``."""
    path = Path(path)
    tmp = temporary_path(path)
    try:
        with tmp.open("wb") as fh:
            yield fh
        os.replace(tmp, path)
    except BaseException as exc:
        # a failed write (a full disk, a kill by Ctrl-C) leaves neither the temporary nor a half file
        with contextlib.suppress(OSError):
            tmp.unlink()
        if isinstance(exc, OSError) and not exc.filename and exc.errno is not None:
            # write() and close() errors name no file: name the one being written
            raise OSError(exc.errno, exc.strerror or os.strerror(exc.errno), str(path)) from exc
        raise


def atomic_write_bytes(path: str | Path, data: bytes) -> Path:
    """Write ``data`` to ``path`` through a temporary file and a rename."""
    with atomic_file(path) as fh:
        fh.write(data)
    return Path(path)


def atomic_copy(src: str | Path, dst: str | Path) -> Path:
    """Copy the file ``src`` to ``dst`` through :func:`atomic_file`."""
    with open(src, "rb") as fin, atomic_file(dst) as fh:
        shutil.copyfileobj(fin, fh)
    return Path(dst)


def save_figure(fig, path: str | Path, **kwargs: Any) -> Path:
    """``fig.savefig(path, **kwargs)`` through :func:`atomic_file` (the format from the suffix)."""
    path = Path(path)
    kwargs.setdefault("format", path.suffix.lstrip(".").lower() or "png")
    with atomic_file(path) as fh:
        fig.savefig(fh, **kwargs)
    return path


# ---- limits: refuse runaway jobs up front --------------------------------------------------
# ``snakenav --allow-large`` (any command) or ``allow_large(True)`` lifts them.
LIMITS = {"allow_large": False, "memory_fraction": 0.6, "max_hours": 24.0}
# element-steps per second per core of the CPU engine (measured: 57 env-steps/s x 4 000 steps
# x 50 elements on one core of the 2-core Xeon); used only for the refusal estimate
NOMINAL_ELEMENT_STEPS_PER_S = 1.1e7


class TooLarge(InputError):
    """A job whose estimated memory or run time is past the limits (``--allow-large`` lifts them)."""


def allow_large(flag: bool = True) -> None:
    LIMITS["allow_large"] = bool(flag)


def total_memory_bytes() -> float:
    try:
        for line in Path("/proc/meminfo").read_text().splitlines():
            if line.startswith("MemTotal:"):
                return float(line.split()[1]) * 1024.0
    except OSError:
        pass
    try:
        return float(os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES"))
    except (ValueError, OSError, AttributeError):
        return 8.0 * 2 ** 30


def _bytes(n: float) -> str:
    for unit, size in (("TiB", 2 ** 40), ("GiB", 2 ** 30), ("MiB", 2 ** 20)):
        if n >= size:
            return f"{n / size:.3g} {unit}"
    return f"{n / 1024:.3g} KiB"


def check_budget(what: str, memory_bytes: float = 0.0, element_steps: float = 0.0, cores: int | None = None) -> None:
    """Refuse (TooLarge) a job estimated past ``LIMITS``: memory above a fraction of this machine's
    RAM, or a run time (``element_steps`` at the nominal CPU rate on ``cores``) above ``max_hours``.

    The message gives the estimate, the limit and the option that lifts it.
    """
    if LIMITS["allow_large"]:
        return
    mem_limit = LIMITS["memory_fraction"] * total_memory_bytes()
    if not math.isfinite(memory_bytes) or memory_bytes > mem_limit:
        need = f"about {_bytes(memory_bytes)}" if math.isfinite(memory_bytes) else "an unbounded amount"
        raise TooLarge(f"{what} would need {need} of memory, more than the limit of {_bytes(mem_limit)} "
                       f"({100 * LIMITS['memory_fraction']:.0f} % of this machine's RAM); make it smaller or pass "
                       f"--allow-large to run it anyway")
    cores = cores or os.cpu_count() or 1
    hours = element_steps / (NOMINAL_ELEMENT_STEPS_PER_S * cores) / 3600.0
    if not math.isfinite(hours) or hours > LIMITS["max_hours"]:
        raise TooLarge(f"{what} would take about {hours:.3g} h of compute on {cores} cores ({element_steps:.3g} "
                       f"element-steps), more than the limit of {LIMITS['max_hours']:g} h; make it smaller or "
                       f"pass --allow-large to run it anyway")


def _jsonable(value: Any) -> Any:
    if isinstance(value, Mapping):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return _jsonable(value.tolist())
    if isinstance(value, np.generic):
        return _jsonable(value.item())
    if isinstance(value, float) and not math.isfinite(value):
        return str(value)  # JSON has no NaN/inf
    if isinstance(value, Path):
        return str(value)
    return value


# config.json: where its absolute paths were, each written relative to the run folder
RELATIVE_PATHS = "relative_paths"


def relative_to(path: str | Path, folder: str | Path) -> str:
    """``path`` as a file in ``folder`` records it: an absolute path relative to ``folder``, any
    other path as given (a command line's ``--opt=/path`` keeps its ``--opt=``)."""
    text = os.fspath(path)
    head, eq, tail = text.partition("=")
    if eq and head.startswith("-") and os.path.isabs(tail):
        return head + eq + relative_to(tail, folder)
    return os.path.relpath(text, os.path.abspath(folder)) if os.path.isabs(text) else text


def resolve_from(path: str, folder: str | Path) -> str:
    """The inverse of :func:`relative_to` for a path it made relative: ``path`` read from ``folder``."""
    head, eq, tail = path.partition("=")
    if eq and head.startswith("-"):
        return head + eq + resolve_from(tail, folder)
    return os.path.normpath(os.path.join(os.path.abspath(folder), path))


def relative_record(data: Any, folder: str | Path) -> Any:
    """``data`` (a JSON-ready config record) with every absolute path in it written relative to
    ``folder``; the places changed are listed under :data:`RELATIVE_PATHS` (added to those it
    holds), so that :func:`read_config` gives them back as paths a process can open."""
    data = dict(data)
    changed = [list(k) for k in data.pop(RELATIVE_PATHS, [])]

    def walk(value: Any, key: list) -> Any:
        if isinstance(value, dict):
            return {k: walk(v, key + [k]) for k, v in value.items()}
        if isinstance(value, list):
            return [walk(v, key + [i]) for i, v in enumerate(value)]
        if isinstance(value, str) and relative_to(value, folder) != value:
            changed.append(key)
            return relative_to(value, folder)
        return value

    data = walk(data, [])
    if changed:
        data[RELATIVE_PATHS] = changed
    return data


def _resolved_record(data: dict[str, Any], folder: str | Path) -> dict[str, Any]:
    for key in data.get(RELATIVE_PATHS, []):
        *parents, last = key
        try:
            holder = data
            for k in parents:
                holder = holder[k]
            holder[last] = resolve_from(holder[last], folder)
        except (KeyError, IndexError, TypeError):
            continue  # an edited config.json: what can still be found is resolved
    return data


def write_config(folder: str | Path, command: str, config: Mapping[str, Any],
                 extra: Mapping[str, Any] | None = None) -> Path:
    """Write ``config.json``: the command, its full config and the provenance; absolute paths
    are written relative to ``folder`` (:func:`relative_record`)."""
    data = {"command": command, "config": dict(config), **provenance()}
    if extra:
        data.update(extra)
    data = relative_record(_jsonable(data), folder)
    return atomic_write_text(Path(folder) / CONFIG_NAME, json.dumps(data, indent=2, sort_keys=False) + "\n")


def read_config(folder: str | Path) -> dict[str, Any]:
    """A run folder's ``config.json``, its paths written relative to the folder given back as
    paths to open (relative to the folder given)."""
    return _resolved_record(json.loads((Path(folder) / CONFIG_NAME).read_text()), folder)


def open_resumable(out: str | Path, command: str, record: Mapping[str, Any], overwrite: bool = False,
                   comparable=None) -> tuple[Path, bool]:
    """The run folder of ``command`` at ``out``: (folder, resumed).

    An existing run folder with a config.json is resumed (and locked) when it holds the same
    command with the same ``record``, compared after ``comparable`` (a function of the config
    dict that drops what may differ between a run and its resume, e.g. the progress bar);
    a different run is refused, naming the keys that differ.  Otherwise (no folder, or
    ``overwrite``) a new folder is made with :func:`create_run_folder` and its config written.
    """
    out = Path(out)
    same = comparable or (lambda d: dict(d))
    if out.is_dir() and (out / CONFIG_NAME).is_file() and not overwrite:
        try:
            old = read_config(out)
        except (OSError, ValueError) as exc:
            raise RunFolderExists(f"run folder {str(out)!r} has an unreadable {CONFIG_NAME} ({exc}); pass "
                                  f"--overwrite to replace it or choose another --out") from None
        was = same(old.get("config") or {})
        # compared as it would be read back: its absolute paths through config.json's relative form
        now = json.loads(json.dumps(_jsonable({"config": dict(record)}), default=str))
        now = same(_resolved_record(relative_record(now, out), out)["config"])
        if old.get("command") != command or was != now:
            differ = sorted(k for k in set(was) | set(now) if was.get(k) != now.get(k))
            raise RunFolderExists(f"run folder {str(out)!r} holds a different run (differs in: "
                                  f"{', '.join(differ) or 'command'}); pass --overwrite to replace it or choose "
                                  f"another --out")
        lock_run_folder(out)
        return out, True
    folder = create_run_folder(out, overwrite=overwrite, command=command)
    write_config(folder, command, record)
    return folder, False


def write_npz(folder: str | Path, name: str, **arrays: Any) -> Path:
    """Compressed ``name`` (.npz) of the given arrays."""
    buf = io.BytesIO()
    np.savez_compressed(buf, **{k: np.asarray(v) for k, v in arrays.items()})
    return atomic_write_bytes(Path(folder) / name, buf.getvalue())


def write_csv(folder: str | Path, name: str, rows: Iterable[Mapping[str, Any]],
              columns: list[str] | None = None) -> Path:
    """A CSV table, one row per mapping; columns default to the first row's keys."""
    rows = list(rows)
    if columns is None:
        columns = list(rows[0]) if rows else []
    fh = io.StringIO(newline="")
    writer = csv.DictWriter(fh, fieldnames=columns, extrasaction="raise")
    writer.writeheader()
    for row in rows:
        writer.writerow({k: _format_cell(row[k]) for k in columns})
    return atomic_write_text(Path(folder) / name, fh.getvalue())


def read_csv(path: str | Path) -> list[dict[str, str]]:
    with Path(path).open(newline="") as fh:
        return list(csv.DictReader(fh))


def _format_cell(value: Any) -> Any:
    if isinstance(value, (bool, np.bool_)):
        return str(bool(value))
    if isinstance(value, (float, np.floating)):
        return repr(float(value))
    if isinstance(value, np.integer):
        return int(value)
    return value


__all__ = ["RunFolderExists", "RunFolderBusy", "InputError", "create_run_folder", "check_out_path", "out_path", "lock_run_folder",
           "run_started", "run_started_all", "finish_run", "release_all", "restore_replaced", "run_is_complete", "read_marker", "write_marker",
           "atomic_write_text", "atomic_write_bytes", "open_resumable", "check_budget", "allow_large", "TooLarge", "write_config", "read_config", "write_npz",
           "write_csv", "read_csv", "relative_to", "resolve_from", "relative_record", "RELATIVE_PATHS", "git_commit", "package_version", "provenance",
           "temporary_path", "atomic_file", "discard_temporaries", "save_figure", "atomic_copy",
           "held_folders", "EXIT_FAILED", "run_failed", "take_failed_runs"]
