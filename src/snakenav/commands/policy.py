"""``snakenav policy import|export|info``: policies between snakenav's code-free format and
Stable-Baselines3 zips.

    snakenav policy import MODEL.zip --trust --out POLICY.zip   # an SB3 PPO zip (a pickle) -> a policy
    snakenav policy import RUN --trust                          # a pickle-format training run, in place
    snakenav policy export anisotropic --out aniso/             # a policy (name, file, run, checkpoint)
    snakenav policy export anisotropic --sb3 --out aniso-sb3.zip  # ... as an SB3 zip, for SB3 users
    snakenav policy info anisotropic

Only ``import`` reads pickles, and only with ``--trust``; every other command refuses an SB3
zip with one line naming ``policy import`` (:mod:`snakenav.rl.policy_format`).
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ..config import output_options
from ..rl.policies import policy_file
from ..rl.policy_format import card_text, write_policy
from ..rl.policy_import import import_run, import_zip, sb3_model
from ..run_folders import InputError, atomic_file
from ..validation import opt
from . import Subcommand

ImportOutput = output_options("ImportOutput",
    "where to write the policy (a .zip, or a folder); for an SB3 zip only", metavar="PATH",
    overwrite="replace an existing --out")


@dataclass(frozen=True)
class ImportConfig(ImportOutput):
    """``snakenav policy import SOURCE --trust``: an SB3 zip to a policy, or a run folder in place."""

    source: str = field(default="", metadata=opt(
        "a Stable-Baselines3 PPO zip, or a training run folder of the pickle format (converted in place)",
        positional=True, metavar="SOURCE"))
    trust: bool = field(default=False, metadata=opt(
        "confirm that you trust SOURCE: loading an SB3 zip or a pickle can run code it carries"))

    def __post_init__(self) -> None:
        if not self.source:
            raise ValueError("policy import needs SOURCE (an SB3 zip or a training run folder)")


ExportOutput = output_options("ExportOutput", "where to write it: a .zip, or a folder", out_default="",
    metavar="PATH", overwrite="replace an existing --out")


@dataclass(frozen=True)
class ExportConfig(ExportOutput):
    """``snakenav policy export POLICY --out PATH``: write a policy in snakenav's format or as an SB3 zip."""

    policy: str = field(default="", metadata=opt(
        "a shipped policy name, a policy .zip or folder, a training run folder or one of its checkpoint folders",
        positional=True, metavar="POLICY"))
    sb3: bool = field(default=False, metadata=opt(
        "write a Stable-Baselines3 PPO zip instead (PPO.load reads it; snakenav itself reads it only through "
        "policy import --trust)"))

    def __post_init__(self) -> None:
        if not self.policy:
            raise ValueError("policy export needs POLICY")
        if not self.out:
            raise ValueError("policy export needs --out PATH")
        if self.sb3 and not self.out.endswith(".zip"):
            raise ValueError(f"--sb3 writes a zip archive: --out must end in .zip, got {self.out!r}")


@dataclass(frozen=True)
class InfoConfig:
    """``snakenav policy info POLICY``: what a policy's card says."""

    policy: str = field(default="", metadata=opt("a shipped policy name, a policy .zip or folder, a run folder",
                                                  positional=True, metavar="POLICY"))
    json: bool = field(default=False, metadata=opt("print the whole card as JSON"))

    def __post_init__(self) -> None:
        if not self.policy:
            raise ValueError("policy info needs POLICY")


def _free(out: Path, overwrite: bool) -> None:
    if out.exists() and not overwrite:
        raise InputError(f"--out {str(out)!r} exists; pass --overwrite to replace it")
    if out.exists() and out.is_dir() and not (out / "policy.json").is_file() and any(out.iterdir()):
        raise InputError(f"--out {str(out)!r} is a folder that is not a snakenav policy; it is left as it is")


def run_import(config: ImportConfig) -> Path:
    source = Path(config.source)
    if not source.exists():
        raise InputError(f"policy import: {config.source!r} does not exist")
    if source.is_dir():
        if config.out is not None:
            raise InputError("policy import of a run folder converts it in place; give no --out")
        for line in import_run(source, trust=config.trust):
            print(f"snakenav policy import: converted {line}")
        print(f"snakenav policy import: {source} resumes with `snakenav train --resume {source}`")
        return source
    out = Path(config.out) if config.out else source.with_name(f"{source.stem}-snakenav.zip")
    if out.resolve() == source.resolve():
        raise InputError(f"--out {str(out)!r} is the SB3 zip itself; choose another path")
    _free(out, config.overwrite)
    path = import_zip(source, out, trust=config.trust)  # refuses before reading anything without --trust
    print(f"snakenav policy import: wrote {path}")
    return path


def run_export(config: ExportConfig) -> Path:
    pf = policy_file(config.policy)
    out = Path(config.out)
    _free(out, config.overwrite)
    if config.sb3:
        model = sb3_model(pf)
        with atomic_file(out) as fh:
            model.save(fh)
    else:
        write_policy(out, pf.card, pf.tensors)
    print(f"snakenav policy export: wrote {out}")
    return out


def run_info(config: InfoConfig) -> dict[str, Any]:
    pf = policy_file(config.policy)
    if config.json:
        print(json.dumps({**pf.card, "weights_sha256_16": pf.digest()}, indent=2, sort_keys=True))
    else:
        print(card_text(pf.card))
        print(f"weights: {sum(t.size for t in pf.tensors.values())} numbers, sha256 {pf.digest()}")
    return pf.card


SUBCOMMANDS = {
    "import": Subcommand(ImportConfig, run_import, "convert a Stable-Baselines3 zip (or a pickle-format run folder) "
                         "to snakenav's code-free policy format; needs --trust", ImportConfig.__doc__ or ""),
    "export": Subcommand(ExportConfig, run_export, "write a policy in snakenav's format, or as an SB3 zip (--sb3)",
                         ExportConfig.__doc__ or ""),
    "info": Subcommand(InfoConfig, run_info, "show a policy's card", InfoConfig.__doc__ or ""),
}
HELP = "policies: import an SB3 zip (--trust), export, info"

__all__ = ["ImportConfig", "ExportConfig", "InfoConfig", "run_import", "run_export", "run_info", "SUBCOMMANDS"]
