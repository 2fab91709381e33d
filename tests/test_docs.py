"""The README is a short user guide that states current facts; src/ carries no history.

History (dates, "this release", superseded numbers) belongs in CHANGELOG.md, measurements with
their conditions in docs/results/.
"""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
README = ROOT / "README.md"
ISO_DATE = re.compile(r"20[0-9]{2}-[0-9]{2}-[0-9]{2}")
HISTORY = re.compile(r"this release|the former", re.IGNORECASE)


def _src_text_files():
    """Every file under src/ that holds text, except build output (*.egg-info, caches)."""
    for path in sorted((ROOT / "src").rglob("*")):
        if not path.is_file() or "__pycache__" in path.parts or any(p.endswith(".egg-info") for p in path.parts):
            continue
        try:
            yield path, path.read_text(encoding="utf-8")
        except UnicodeDecodeError:  # binary: compiled caches, zipped policies
            continue


def test_readme_is_short_and_undated():
    text = README.read_text(encoding="utf-8")
    assert len(text.splitlines()) <= 220
    assert not ISO_DATE.findall(text)
    assert not HISTORY.findall(text)


def test_readme_keeps_its_two_commands_and_links_what_exists():
    text = README.read_text(encoding="utf-8")
    assert "make demo" in text and "make test" in text
    for link in re.findall(r"\]\(([^)#]+)(?:#[^)]*)?\)", text):
        if not link.startswith("http"):
            assert (ROOT / link).exists(), link
    for doc in sorted((ROOT / "docs").glob("*.md")):  # the documentation index names every page
        assert f"docs/{doc.name}" in text, doc.name


def test_readme_names_every_command():
    """The commands table lists every subcommand of ``snakenav --help``."""
    out = subprocess.run([sys.executable, "-m", "snakenav", "--help"], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    names = re.findall(r"(?m)^    ([a-z][a-z-]*)\b", out.stdout.split("positional arguments:")[1].split("options:")[0])
    assert len(names) >= 10, out.stdout
    text = README.read_text(encoding="utf-8")
    for name in names:
        assert f"`snakenav {name}" in text, name


def test_src_holds_no_dates_or_release_talk():
    found = [f"{p.relative_to(ROOT)}:{n}: {line.strip()}"
             for p, text in _src_text_files() for n, line in enumerate(text.splitlines(), 1)
             if ISO_DATE.search(line) or HISTORY.search(line)]
    assert not found, "\n".join(found)
