"""The ``snakenav`` commands: the registry, the parser built from the commands' configs, and the
runner (:func:`main`, the entry point of :mod:`snakenav.cli`); one module per command beside it.

A command is a module of this package, listed in :data:`SUBCOMMANDS`, that defines (and nothing
else; the library never imports this package, an import contract checked by the tests)

* ``Config``: a frozen dataclass, the command's one typed config.  Every field becomes an
  option ``--field-name`` (help, choices and metavar from the field's ``metadata``); a field
  whose type is itself a dataclass (such as ``SnakeSpec``) contributes all of its fields.
  Where a nested field's option name is already taken (a field of the config itself, or of
  an earlier nested spec: SnakeSpec and FPFSpec both have ``period``), the option gets the
  nested spec's prefix: ``--<prefix>-<field-name>``, the prefix being the nested field's
  ``metadata["option_prefix"]`` or else its name (``--fpf-period``).  The config's own
  fields are added first, so they keep the plain names;
* ``run(config)``: does the work;
* ``HELP``: one line for ``snakenav --help``.

A field whose metadata has ``positional=True`` becomes a positional argument instead, and
``option="name"`` spells its option ``--name`` instead of the field name; ``nargs="?"`` with
``const`` makes the option's value optional (``--ray`` alone means ``--ray local``).
A module may instead define its own ``SUBCOMMANDS`` (name -> :class:`Subcommand`), for
commands with sub-subcommands such as ``snakenav terrain generate``; each entry has the
same ``Config``/``run``/``HELP`` triple.

Defaults live only in the dataclasses: options that are not given are not passed, so the
config's own defaults apply.  Every failure (an invalid value, an unusable input file raised
by ``run`` as :class:`snakenav.run_folders.InputError`, any other error) is one line on stderr with
exit status 2; ``--debug`` shows the traceback.  A run that completes but whose every snake the
engine flagged (numerical blow-up, deep penetration) ends with exit status 3
(:data:`snakenav.run_folders.EXIT_FAILED`) and one line ``snakenav CMD: failed: ...``; its marker says
``"failed"``.  Ctrl-C ends with status 130 and a line saying how to go on (:data:`RESUME_HINTS`).  Adding a subcommand is one line in
:data:`SUBCOMMANDS`.
"""

from __future__ import annotations

import argparse
import dataclasses
import importlib
import shlex
import sys
import types
import typing
from typing import Any, Sequence

from .. import run_folders
from ..jit import CudaUnavailableError, environment_problem
from ..run_folders import package_version


@dataclasses.dataclass(frozen=True)
class Subcommand:
    """One entry of a command module's ``SUBCOMMANDS``: its config class, runner, help and description."""

    Config: type
    run: Any
    HELP: str
    description: str = ""


SUBCOMMANDS: dict[str, str] = {
    "demo": "snakenav.commands.demo",
    "simulate": "snakenav.commands.simulate",
    "bench": "snakenav.commands.bench",
    "compile": "snakenav.commands.compile",
    "terrain": "snakenav.commands.terrain",
    "sweep": "snakenav.commands.sweep",
    "train": "snakenav.commands.train",
    "reach": "snakenav.commands.reach",
    "policy": "snakenav.commands.policy",
    "calibrate": "snakenav.commands.calibrate",
    "sensing-check": "snakenav.commands.sensing_check",
    "court-trace": "snakenav.commands.court_trace",
    "court-compare": "snakenav.commands.court_compare",
    "tune-reflex": "snakenav.commands.tune_reflex",
    "reproduce": "snakenav.commands.reproduce",
    "view": "snakenav.commands.view",
    "video": "snakenav.commands.video",
}

# the commands that run the rod engine: they take --backend
ENGINE_COMMANDS = frozenset({"demo", "simulate", "bench", "sweep", "train", "reach", "calibrate", "sensing-check",
                             "court-trace", "reproduce", "tune-reflex"})


# what an interrupted (Ctrl-C) run of each command can do next; {folder} is its run folder. A
# command not listed keeps nothing that a rerun would pick up (``simulate`` starts again)
RESUME_HINTS = {
    "train": "resume it with: snakenav train --resume {folder}",
    "reach": "rerun the same command to resume it from its last saved chunk",
    "sweep": "rerun the same command to resume it from its last saved ground",
    "reproduce": "rerun the same command to resume it from its last complete stage",
    "tune-reflex": "rerun the same command to resume the search from its finished trials",
}


def _none_or(kind):
    def parse(text: str):
        if text.strip().lower() == "none":
            return None
        return kind(text)

    parse.__name__ = kind.__name__  # argparse names the type in its error message
    return parse


def _split_optional(tp) -> tuple[Any, bool]:
    """(base type, accepts None) of an annotation such as ``float | None``."""
    origin = typing.get_origin(tp)
    if origin is typing.Union or origin is types.UnionType:
        args = [a for a in typing.get_args(tp) if a is not type(None)]
        if len(args) != 1:
            raise TypeError(f"unsupported config field type {tp!r}")
        return args[0], True
    return tp, False


def _default_of(f: dataclasses.Field) -> Any:
    if f.default is not dataclasses.MISSING:
        return f.default
    if f.default_factory is not dataclasses.MISSING:  # type: ignore[misc]
        return f.default_factory()  # type: ignore[misc]
    return None


def _show(value: Any) -> str:
    if isinstance(value, tuple):
        return " ".join(f"{v:g}" if isinstance(v, float) else str(v) for v in value)
    if isinstance(value, float):
        return f"{value:g}"
    return str(value)


def add_config_options(parser, cls, prefix: str = "", owner: str | None = None,
                       taken: set[str] | None = None, option_prefix: str = "") -> None:
    """Add one option per field of the dataclass ``cls`` (nested dataclasses flattened).

    The option's ``dest`` is the dotted field path (``snake.dt``); its default is
    ``argparse.SUPPRESS`` so that only given options reach the config.  ``cls``'s own fields
    come first, then each nested dataclass in field order; a nested field whose option name
    is in ``taken`` (the names added so far) is spelled ``--<option_prefix>-<name>`` instead.
    """
    hints = typing.get_type_hints(cls)
    taken = set() if taken is None else taken
    flat = [f for f in dataclasses.fields(cls) if not dataclasses.is_dataclass(_split_optional(hints[f.name])[0])]
    nested = [f for f in dataclasses.fields(cls) if dataclasses.is_dataclass(_split_optional(hints[f.name])[0])]
    for f in flat + nested:
        tp, optional = _split_optional(hints[f.name])
        if dataclasses.is_dataclass(tp):
            group = parser.add_argument_group(
                f"{tp.__name__} options (every field of {tp.__module__}.{tp.__name__})")
            pre = str(f.metadata.get("option_prefix", f.name)).replace("_", "-")
            add_config_options(group, tp, prefix=f"{prefix}{f.name}.", owner=tp.__name__, taken=taken,
                               option_prefix=pre)
            continue
        meta = dict(f.metadata)
        default = _default_of(f)
        text = meta.pop("help", f"{owner}.{f.name}" if owner else f.name)
        if meta.pop("positional", False):
            item = typing.get_args(tp)[0] if typing.get_origin(tp) is tuple else tp
            parser.add_argument(prefix + f.name, metavar=meta.pop("metavar", f.name.upper()),
                                help=text.replace("%", "%%"), type=item, **meta)
            continue
        kw: dict[str, Any] = {"dest": prefix + f.name, "default": argparse.SUPPRESS}
        if tp is bool:
            kw["action"] = argparse.BooleanOptionalAction
        elif typing.get_origin(tp) is tuple:
            kw["nargs"] = "+"
            kw["type"] = typing.get_args(tp)[0]
        else:
            kw["type"] = _none_or(tp) if optional else tp
        if "choices" in meta:
            kw["choices"] = meta.pop("choices")
        if "nargs" in meta:  # an option whose value may be left out (--ray [ADDRESS]): the value is ``const``
            kw["nargs"], kw["const"] = meta.pop("nargs"), meta.pop("const")
        if tp is not bool and ("metavar" in meta or "choices" not in kw):  # argparse shows the choices
            kw["metavar"] = meta.pop("metavar", f.name.upper())
        if "(default" not in text:
            text += f" (default: {'none' if default is None else _show(default)})"
        kw["help"] = text.replace("%", "%%")
        name = str(meta.pop("option", f.name)).replace("_", "-")
        if name in taken and option_prefix:
            name = f"{option_prefix}-{name}"
        taken.add(name)
        parser.add_argument("--" + name, **kw)


def config_from_options(cls, values: dict[str, Any]):
    """Build ``cls`` from dotted option values, nested dataclasses first.

    Raises the dataclasses' own ``ValueError``/``TypeError`` for invalid values.
    """
    hints = typing.get_type_hints(cls)
    kwargs: dict[str, Any] = {}
    nested: dict[str, dict[str, Any]] = {}
    for key, value in values.items():
        if key.startswith("_"):  # argparse bookkeeping and the common options (--debug, --allow-large)
            continue
        head, _, rest = key.partition(".")
        if rest:
            nested.setdefault(head, {})[rest] = value
        else:
            kwargs[key] = tuple(value) if isinstance(value, list) else value
    for name, sub in nested.items():
        tp, _ = _split_optional(hints[name])
        kwargs[name] = config_from_options(tp, sub)
    return cls(**kwargs)


def _load(name: str):
    return importlib.import_module(SUBCOMMANDS[name])


def _first_paragraph(doc: str | None) -> str:
    return (doc or "").strip().split("\n\n")[0]


def _printable(text: str) -> str:
    """``text`` on one line: control characters (a pasted CR, a NUL in a value) shown escaped."""
    return "".join(c if c.isprintable() or c == " " else repr(c)[1:-1] for c in " ".join(text.split("\n")))


class _Parser(argparse.ArgumentParser):
    """argparse with one-line usage errors: ``snakenav CMD: error: MESSAGE (see snakenav CMD --help)``,
    and no abbreviated options: a prefix such as ``simulate --heading`` is refused instead of being
    taken silently for ``--heading-spread``."""

    def __init__(self, *args, **kwargs):
        kwargs.setdefault("allow_abbrev", False)
        super().__init__(*args, **kwargs)

    def error(self, message):  # noqa: D401
        self.exit(2, f"{self.prog}: error: {_printable(message)} (see {self.prog} --help)\n")


def _add_common(p, engine: bool = False, precision: bool = True) -> None:
    """Options every command has, outside its config: ``--debug`` and ``--allow-large``; and
    ``--backend`` and ``--precision`` for the commands that run the engine (``bench`` has its own
    ``--precision``, which can also time both)."""
    g = p.add_argument_group("common options")
    if engine:
        g.add_argument("--backend", dest="_backend", choices=("cpu", "cuda"), default=None,
                       help="the engine's backend: cpu (numba, parallel over snakes; the default, or "
                            "$SNAKENAV_BACKEND) or cuda (numba-cuda on an NVIDIA GPU, pip install -e '.[cuda]')")
        if precision:
            g.add_argument("--precision", dest="_precision", choices=("float64", "float32"), default=None,
                           help="the engine's working precision: float64 (the default, or $SNAKENAV_PRECISION) "
                                "or float32 (about 1.6-1.8x the rod-steps/s on the CPU; docs/engine.md)")
    g.add_argument("--debug", dest="_debug", action="store_true",
                   help="show the full traceback of an error instead of its one-line message")
    g.add_argument("--allow-large", dest="_allow_large", action="store_true",
                   help="run jobs whose estimated memory or run time is past the limits (see docs/reliability.md)")


def build_parser(commands: Sequence[str] | None = None) -> argparse.ArgumentParser:
    parser = _Parser(
        prog="snakenav", description="Batched Cosserat-rod snakes: simulate, benchmark, train, evaluate.")
    parser.add_argument("--version", action="version", version=f"snakenav {package_version()}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for name in commands or SUBCOMMANDS:
        module = _load(name)
        p = sub.add_parser(name, help=module.HELP, description=_first_paragraph(module.__doc__),
                           formatter_class=argparse.RawDescriptionHelpFormatter)
        nested = getattr(module, "SUBCOMMANDS", None)
        if nested:
            inner = p.add_subparsers(dest="subcommand", metavar="SUBCOMMAND", required=True)
            for inner_name, command in nested.items():
                q = inner.add_parser(inner_name, help=command.HELP,
                                     description=command.description or command.HELP,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
                add_config_options(q, command.Config)
                _add_common(q, engine=name in ENGINE_COMMANDS, precision=name != "bench")
                q.set_defaults(_module=command, _parser=q)
            continue
        add_config_options(p, module.Config)
        _add_common(p, engine=name in ENGINE_COMMANDS, precision=name != "bench")
        p.set_defaults(_module=module, _parser=p)
    return parser


def _one_line(exc: BaseException) -> str:
    """The message of ``exc`` on one line, naming the file of an OSError."""
    if isinstance(exc, OSError) and not isinstance(exc, FileExistsError) and exc.strerror:
        where = f"{exc.filename!r}: " if exc.filename else ""
        return f"{where}{exc.strerror}"
    if isinstance(exc, MemoryError):
        return "out of memory (make the job smaller; docs/reliability.md lists the limits)"
    return _printable(str(exc)).strip() or type(exc).__name__


def _interrupted(command: str, folders: list, restored: list) -> str:
    """The line of a run interrupted by Ctrl-C: what its run folder holds and how to go on."""
    if restored:
        return (f"interrupted before it started; the replaced run folder "
                f"{', '.join(repr(str(r)) for r in restored)} was put back")
    hint = RESUME_HINTS.get(command)
    if hint is None or not folders:
        where = f" (its run folder {str(folders[-1])!r} is incomplete)" if folders else ""
        return f"interrupted{where}; nothing of it can be resumed"
    return "interrupted; " + hint.format(folder=shlex.quote(str(folders[-1])))


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``snakenav COMMAND [options]``; returns 0, or raises SystemExit(2) on any error.

    Every failure is one line on stderr, ``snakenav COMMAND: error: ...``, and exit status 2;
    ``--debug`` shows the traceback instead.  A run folder replaced with ``--overwrite`` whose
    new run fails before it started cleanly is put back.
    """
    argv = list(sys.argv[1:] if argv is None else argv)
    # build only the named subcommand's parser when it is known (faster start-up)
    named = next((a for a in argv if not a.startswith("-")), None)
    problem = environment_problem()
    if problem is not None:
        prog = f"snakenav {named}" if named in SUBCOMMANDS else "snakenav"
        sys.stderr.write(f"{prog}: error: {_printable(problem)}\n")
        raise SystemExit(2)
    parser = build_parser([named] if named in SUBCOMMANDS else None)
    args = parser.parse_args(argv)
    values = {k: v for k, v in vars(args).items() if k not in ("command", "subcommand") and not k.startswith("_")}
    module, sub = args._module, args._parser
    debug = bool(getattr(args, "_debug", False))
    run_folders.allow_large(bool(getattr(args, "_allow_large", False)))
    try:
        config = config_from_options(module.Config, values)
    except (ValueError, TypeError, ArithmeticError) as exc:
        if debug:
            raise
        sub.error(_one_line(exc))
    try:
        backend = getattr(args, "_backend", None)
        if backend is not None:
            # the engine is imported only once the environment was checked (NUMBA_DISABLE_JIT breaks its import)
            from ..rod.backends import set_backend  # noqa: PLC0415

            set_backend(backend)
        precision = getattr(args, "_precision", None)
        if precision is not None:
            from ..rod.backends import set_precision  # noqa: PLC0415

            set_precision(precision)
        run_folders.take_failed_runs()
        module.run(config)
        run_folders.run_started_all()
        failed = run_folders.take_failed_runs()
        if failed:
            folder, why = failed[-1]
            sys.stderr.write(f"{sub.prog}: failed: {_printable(why)}; the results are in {str(folder)!r} "
                             f"(exit status {run_folders.EXIT_FAILED})\n")
            return run_folders.EXIT_FAILED
    except KeyboardInterrupt:
        folders = run_folders.held_folders()
        run_folders.discard_temporaries()
        restored = run_folders.restore_replaced()
        sub.exit(130, f"{sub.prog}: {_interrupted(args.command, folders, restored)}\n")
    except SystemExit:
        raise
    except BaseException as exc:  # noqa: BLE001 -- one error path for every failure
        run_folders.discard_temporaries()
        restored = run_folders.restore_replaced()
        if debug:
            raise
        known = isinstance(exc, (run_folders.RunFolderExists, run_folders.InputError, ValueError, OSError, MemoryError,
                                 CudaUnavailableError))
        msg = _one_line(exc) if known else (f"internal error ({type(exc).__name__}: {_one_line(exc)}); "
                                            f"run again with --debug for the traceback and please report it")
        if restored:
            msg += f" (the replaced run folder {', '.join(repr(str(r)) for r in restored)} was put back)"
        sub.exit(2, f"{sub.prog}: error: {_printable(msg)}\n")
    finally:
        run_folders.release_all()
    return 0


