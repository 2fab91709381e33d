"""Nested config specs on the command line: clashing field names get prefixed options."""

from __future__ import annotations

import argparse
from dataclasses import dataclass, field

import pytest

from snakenav import cli
from snakenav.experiments.sweep import SweepConfig


@dataclass(frozen=True)
class _Inner:
    period: float = 1.0
    gain: float = 2.0


@dataclass(frozen=True)
class _Other:
    period: float = 3.0
    gain: float = 4.0
    extra: int = 5


@dataclass(frozen=True)
class _Outer:
    first: _Inner = field(default_factory=_Inner)
    second: _Other = field(default_factory=_Other, metadata={"option_prefix": "two"})
    gain: float = 0.5  # a field of the config itself: keeps the plain name although declared last


def _parse(cls, argv):
    p = argparse.ArgumentParser()
    cli.add_config_options(p, cls)
    values = vars(p.parse_args(argv))
    return p, cli.config_from_options(cls, values)


def test_clashing_nested_fields_get_prefixed_options():
    p, cfg = _parse(_Outer, ["--period", "7", "--two-period", "8", "--gain", "9", "--first-gain", "10",
                             "--two-gain", "11", "--extra", "12"])
    assert cfg == _Outer(first=_Inner(period=7.0, gain=10.0), second=_Other(period=8.0, gain=11.0, extra=12),
                         gain=9.0)
    opts = {s for a in p._actions for s in a.option_strings}
    assert {"--period", "--two-period", "--gain", "--first-gain", "--two-gain", "--extra"} <= opts
    assert "--two-extra" not in opts  # no clash, no prefix
    _, cfg = _parse(_Outer, [])
    assert cfg == _Outer()


def test_sweep_has_separate_gait_and_filter_periods():
    parser = cli.build_parser(["sweep"])
    args = parser.parse_args(["sweep", "--period", "2", "--fpf-period", "2", "--sigma-w", "0.2",
                              "--time", "20", "--window", "10"])
    values = {k: v for k, v in vars(args).items() if k not in ("command", "subcommand", "_module", "_parser")}
    cfg = cli.config_from_options(SweepConfig, values)
    assert cfg.snake.period == 2.0 and cfg.sensing.period == 2.0 and cfg.sensing.sigma_w == 0.2


def test_sweep_refuses_a_filter_period_that_differs_from_the_gait(tmp_path, capsys):
    with pytest.raises(SystemExit) as exc:
        cli.main(["sweep", "--period", "2", "--time", "20", "--window", "10", "--out", str(tmp_path / "x"),
                  "--no-progress"])
    assert exc.value.code == 2
    assert "--fpf-period" in capsys.readouterr().err
    assert not (tmp_path / "x").exists()


def test_an_abbreviated_option_is_refused_not_taken_for_a_longer_one(tmp_path, capsys):
    # argparse's prefix matching took `simulate --heading 0.5` (before simulate had --heading) for
    # --heading-spread; an abbreviation is now refused
    with pytest.raises(SystemExit) as exc:
        cli.main(["simulate", "--heading-spr", "0.5", "--time", "1", "--out", str(tmp_path / "x")])
    assert exc.value.code == 2
    assert "unrecognized arguments: --heading-spr 0.5" in capsys.readouterr().err
    assert not (tmp_path / "x").exists()
    args = cli.build_parser(["simulate"]).parse_args(["simulate", "--heading", "0.5"])
    assert args.heading == 0.5 and "heading_spread" not in vars(args)  # not given: the config default
