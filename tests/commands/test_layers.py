"""The package's layer contract (``[tool.importlinter]`` in pyproject.toml): the library never
imports the commands or the CLI, and each layer imports only the layers below it. The contract
holds for the tree, and a planted violation breaks it."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
LINT = Path(sys.executable).with_name("lint-imports")

pytestmark = pytest.mark.skipif(not LINT.is_file(), reason="import-linter is not installed (the test extra)")


def _lint(cwd: Path, pythonpath: Path) -> subprocess.CompletedProcess:
    return subprocess.run([str(LINT), "--no-cache"], cwd=cwd, env={"PYTHONPATH": str(pythonpath), "PATH": "/usr/bin:/bin"},
                          capture_output=True, text=True, timeout=300)


def test_the_tree_keeps_the_layer_contract():
    done = _lint(ROOT, ROOT / "src")
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-2000:]
    assert "1 kept, 0 broken" in done.stdout


@pytest.mark.parametrize("module, planted, names", [
    ("rod/energy.py", "from snakenav.commands import main\n", "snakenav.rod is not allowed to import snakenav.commands"),
    ("rl/reach.py", "def _view():\n    from snakenav.viewer import html  # noqa\n",
     "snakenav.rl is not allowed to import snakenav.viewer"),
    ("config.py", "from snakenav.ground import plane\n", "snakenav.config is not allowed to import snakenav.ground"),
])
def test_a_planted_violation_breaks_the_contract(tmp_path, module, planted, names):
    tree = tmp_path / "src"
    shutil.copytree(ROOT / "src" / "snakenav", tree / "snakenav",
                    ignore=shutil.ignore_patterns("__pycache__", "data", "*.nbi", "*.nbc"))
    shutil.copy(ROOT / "pyproject.toml", tmp_path / "pyproject.toml")
    target = tree / "snakenav" / module
    target.write_text(target.read_text() + "\n" + planted)
    done = _lint(tmp_path, tree)
    assert done.returncode != 0 and names in done.stdout, done.stdout[-3000:]
