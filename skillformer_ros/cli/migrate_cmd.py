"""``skillformer-bag migrate-checkpoint``: rewrite checkpoints of an older format as the current one.

::

    skillformer-bag migrate-checkpoint checkpoints/cpu_lamp_replacement [more dirs ...]
    skillformer-bag migrate-checkpoint old_run/model --background-subtraction true

Version 1 did not store the tactile encoder's ``background_subtraction``; a version-1 checkpoint whose
value cannot be known (a conv tactile encoder in use) needs ``--background-subtraction`` with the value
of the training config it was trained with. Only ``config.json`` is rewritten (atomically); the weights
and their hashes are untouched.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from skillformer_core.model.checkpoint import CHECKPOINT_VERSION, migrate_checkpoint

__all__ = ["add_parser", "run"]


def _bool(text: str) -> bool:
    value = text.strip().lower()
    if value in ("true", "1", "yes"):
        return True
    if value in ("false", "0", "no"):
        return False
    raise argparse.ArgumentTypeError(f"expected true or false, got {text!r}")


def add_parser(subparsers: Any) -> argparse.ArgumentParser:
    p = subparsers.add_parser("migrate-checkpoint", help="rewrite older checkpoints as the current format",
                              description=__doc__.splitlines()[0].replace("``", ""))
    p.add_argument("checkpoints", nargs="+", type=Path, help="checkpoint directories")
    p.add_argument("--background-subtraction", type=_bool, default=None, metavar="true|false",
                   help="what the tactile encoder was trained with, where a version-1 checkpoint does not say")
    p.set_defaults(run=run)
    return p


def run(args: argparse.Namespace) -> int:
    for path in args.checkpoints:
        changed = migrate_checkpoint(path, background_subtraction=args.background_subtraction)
        print(f"{path}: {'migrated to' if changed else 'already'} version {CHECKPOINT_VERSION}")
    return 0
