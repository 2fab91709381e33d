"""House rules of src/ that no single module's test sees: imports at the top of the modules
(optional and slow packages through snakenav.extras.require), no import alias that renames a
class, one definition of each validation and option helper, and of the output options."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

from snakenav import extras

SRC = Path(__file__).resolve().parent.parent / "src" / "snakenav"
MAX_LOCAL_IMPORTS = 30
HELPERS = ("opt", "check_real", "check_range", "check_positive", "check_int", "check_choice")
OLD_HELPERS = ("_opt", "_finite", "_check_finite", "_check_range", "_int_at_least", "_positive")
OUTPUT_FIELDS = ("out", "overwrite", "progress")


def _modules():
    for path in sorted(SRC.rglob("*.py")):
        yield path.relative_to(SRC).as_posix(), ast.parse(path.read_text())


def function_local_imports(tree: ast.AST) -> list[int]:
    return [n.lineno for f in ast.walk(tree) if isinstance(f, (ast.FunctionDef, ast.AsyncFunctionDef))
            for n in ast.walk(f) if isinstance(n, (ast.Import, ast.ImportFrom))]


def class_renaming_aliases(tree: ast.AST) -> list[str]:
    return [f"{a.name} as {a.asname}" for n in ast.walk(tree) if isinstance(n, ast.ImportFrom) for a in n.names
            if a.asname and a.asname != a.name and a.name[:1].isupper() and not a.name.isupper()]


def test_imports_sit_at_the_top_of_the_modules():
    local = {name: lines for name, tree in _modules() if (lines := function_local_imports(tree))}
    total = sum(len(v) for v in local.values())
    assert total <= MAX_LOCAL_IMPORTS, local
    assert function_local_imports(ast.parse("def f():\n    import os\n    from . import x\n")) == [2, 3]


def test_no_import_alias_renames_a_class():
    found = {name: a for name, tree in _modules() if (a := class_renaming_aliases(tree))}
    assert not found, found
    assert class_renaming_aliases(ast.parse("from .control import Controller as BatchController"))


def test_each_validation_and_option_helper_is_defined_once():
    defined: dict[str, list[str]] = {}
    for name, tree in _modules():
        for node in ast.walk(tree):
            if isinstance(node, ast.FunctionDef) and (node.name in HELPERS or node.name in OLD_HELPERS):
                defined.setdefault(node.name, []).append(name)
    assert {k: v for k, v in defined.items() if k in OLD_HELPERS} == {}
    assert all(v == ["validation.py"] for v in defined.values()), defined
    assert set(defined) == set(HELPERS)


def class_fields_named(tree: ast.AST, names=OUTPUT_FIELDS) -> list[str]:
    """``Class.field`` of every class-body field (``name: type = ...``) with one of ``names``."""
    return [f"{c.name}.{n.target.id}" for c in ast.walk(tree) if isinstance(c, ast.ClassDef) for n in c.body
            if isinstance(n, ast.AnnAssign) and isinstance(n.target, ast.Name) and n.target.id in names]


def test_no_config_declares_the_output_options_itself():
    """``out``, ``overwrite`` and ``progress`` come from config.output_options (RunOptions and its
    variants): no class in src/ declares them."""
    found = {name: f for name, tree in _modules() if (f := class_fields_named(tree))}
    assert not found, found
    assert class_fields_named(ast.parse("class C:\n    out: str = 'x'\n    seed: int = 0\n")) == ["C.out"]


def test_a_missing_optional_package_names_its_extra(monkeypatch):
    monkeypatch.setitem(extras.EXTRAS, "snakenav_no_such_package", "geo")
    with pytest.raises(extras.MissingExtra, match=r"pip install 'snakenav\[geo\]'"):
        extras.require("snakenav_no_such_package.sub", "thing")
    with pytest.raises(ValueError, match="not an optional dependency"):
        extras.require("json")
    assert extras.require("scipy.interpolate", "BSpline").__name__ == "BSpline"
    assert extras.require("matplotlib", "colors").__name__ == "matplotlib.colors"  # a submodule by name


def test_every_public_name_resolves():
    import snakenav

    missing = [n for n in snakenav.__all__ if n != "__version__" and not hasattr(snakenav, n)]
    assert not missing, missing
    assert snakenav.ReachConfig.__module__ == "snakenav.rl.reach" and snakenav.engine_batch.__module__ == "snakenav.rod.batch"


def test_ci_runs_the_slow_tests_and_the_readme_says_how_to_skip_them():
    """`make test` (pytest with pyproject's addopts) deselects only the `long` tests, not the `slow` ones."""
    import tomllib

    root = SRC.parent.parent
    pytest_ini = tomllib.loads((root / "pyproject.toml").read_text())["tool"]["pytest"]["ini_options"]
    assert pytest_ini["addopts"] == "-m 'not long'"
    assert {m.split(":")[0] for m in pytest_ini["markers"]} >= {"slow", "long"}
    assert '-m "not slow"' in (root / "README.md").read_text()
