"""``skillformer-bag``: the offline bag tool for recordings, exports, evaluation and checkpoints.

Subcommands: synth, info, export, eval, robustness, play, record, migrate-checkpoint, export-onnx.

Each subcommand lives in its own module under :mod:`skillformer_ros.cli`; this file only dispatches.
Errors of the core (:class:`skillformer_core.errors.SkillformerError`) are printed as one line naming
what was wrong, with exit status 2.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from typing import Sequence

from skillformer_core.errors import SkillformerError

__all__ = ["main", "SUBCOMMANDS"]

#: subcommand name -> module under skillformer_ros.cli
SUBCOMMANDS = {
    "synth": "synth_cmd",
    "info": "info_cmd",
    "export": "export_cmd",
    "eval": "eval_cmd",
    "robustness": "robustness_cmd",
    "play": "play_cmd",
    "record": "record_cmd",
    "migrate-checkpoint": "migrate_cmd",
    "export-onnx": "export_onnx_cmd",
}


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="skillformer-bag", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)
    for name, module_name in SUBCOMMANDS.items():
        try:
            module = importlib.import_module(f"skillformer_ros.cli.{module_name}")
        except ModuleNotFoundError as exc:
            if exc.name != f"skillformer_ros.cli.{module_name}":
                raise
            continue
        module.add_parser(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.run(args) or 0)
    except SkillformerError as exc:
        print(f"skillformer-bag {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"skillformer-bag {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
