"""The run directory: resolved config, logs, atomic checkpoints with resumable state, the final model.

Layout of ``<out>/``::

    config.yaml                 the resolved training config (base chain merged)
    train_log.jsonl             one JSON object per log line (step, epoch, loss, lr, ...)
    events.json                 the latest event selection (per episode: tick, skill, outcome, progress)
    checkpoints/
      step_00000420/            one complete checkpoint
        model/                  the model package's checkpoint (config.json + safetensors + skill embeddings)
        optimizer.safetensors   AdamW moments per parameter name
        optimizer.json          param-group hyper-parameters and parameter names
        rng.safetensors         torch RNG states (uint8 tensors)
        state.json              epoch, step, selected events, config fingerprint
      LATEST                    the name of the newest complete checkpoint
    model/                      the final model (a copy of the last checkpoint's model/)

Atomicity: a checkpoint is written into ``checkpoints/.tmp-step_N`` and renamed to ``step_N`` only
when complete; ``LATEST`` is replaced atomically afterwards. A run killed at any moment therefore
leaves either the previous checkpoint or the new one as ``LATEST``, never a partial one. Older
checkpoints beyond ``keep`` are deleted after ``LATEST`` points at the new one.
"""

from __future__ import annotations

import json
import os
import shutil
import tempfile
from pathlib import Path
from typing import Any, Callable

from ..errors import CheckpointError
from ..fsutil import atomic_write_text as _atomic_write_text

__all__ = ["RunDir", "atomic_write_text"]


def atomic_write_text(path: Path, text: str) -> None:
    """Durable atomic write (fsync before the rename) of a run directory's state file."""
    _atomic_write_text(path, text, durable=True)


class RunDir:
    """Paths and checkpoint bookkeeping of one run directory."""

    def __init__(self, root: str | Path) -> None:
        self.root = Path(root)

    @property
    def config_path(self) -> Path:
        return self.root / "config.yaml"

    @property
    def log_path(self) -> Path:
        return self.root / "train_log.jsonl"

    @property
    def events_path(self) -> Path:
        return self.root / "events.json"

    @property
    def checkpoints(self) -> Path:
        return self.root / "checkpoints"

    @property
    def model_dir(self) -> Path:
        """The final model (written when training completes)."""
        return self.root / "model"

    @property
    def features_dir(self) -> Path:
        """Cached frozen features (ReWiND)."""
        return self.root / "features"

    def create(self) -> None:
        self.checkpoints.mkdir(parents=True, exist_ok=True)

    @staticmethod
    def checkpoint_name(step: int) -> str:
        return f"step_{step:08d}"

    def latest(self) -> Path | None:
        """The newest complete checkpoint directory, or None when there is none; CheckpointError when
        ``LATEST`` names one that is not complete."""
        pointer = self.checkpoints / "LATEST"
        if not pointer.is_file():
            return None
        name = pointer.read_text().strip()
        path = self.checkpoints / name
        if not name or not (path / "state.json").is_file():
            raise CheckpointError(f"{pointer} names {name!r}, which is not a complete checkpoint in {self.checkpoints}")
        return path

    def write_checkpoint(self, step: int, write: Callable[[Path], None], keep: int) -> Path:
        """Write checkpoint ``step`` atomically with ``write(tmp_dir)``; point LATEST at it; prune old ones."""
        self.create()
        name = self.checkpoint_name(step)
        final = self.checkpoints / name
        tmp = Path(tempfile.mkdtemp(dir=self.checkpoints, prefix=f".tmp-{name}-"))
        try:
            write(tmp)
            if not (tmp / "state.json").is_file():
                raise CheckpointError(f"checkpoint writer left no state.json in {tmp}")
            if final.exists():  # the same step written again (e.g. an epoch end that is also a step mark)
                shutil.rmtree(final)
            os.replace(tmp, final)
        except BaseException:
            shutil.rmtree(tmp, ignore_errors=True)
            raise
        atomic_write_text(self.checkpoints / "LATEST", name + "\n")
        complete = sorted(p for p in self.checkpoints.glob("step_*") if p.is_dir())
        for old in complete[:-keep]:
            if old != final:
                shutil.rmtree(old, ignore_errors=True)
        return final

    def append_log(self, record: dict[str, Any]) -> None:
        with self.log_path.open("a") as fh:
            fh.write(json.dumps(record) + "\n")
