"""The training episodes' checks and targets: every episode must carry the task's skills, and its
targets can be recomputed for the configured treatment of conditional skills (``conditional_targets``)."""

from __future__ import annotations

from pathlib import Path
from typing import Sequence

import numpy as np

from ..errors import ConfigError, DatasetError
from ..recordings.annotations import EpisodeAnnotation, progress_targets
from ..recordings.dataset import EpisodeData
from ..tasks import TaskSpec

__all__ = ["check_episodes", "training_targets"]


def check_episodes(episodes: Sequence[EpisodeData], task: TaskSpec, root: Path, split: str) -> None:
    """DatasetError unless there are ``episodes`` and each carries exactly ``task``'s skill names."""
    if not episodes:
        raise DatasetError(f"{root}: no {split!r} episodes in the export")
    for ep in episodes:
        if tuple(ep.skill_names) != task.skill_names:
            raise DatasetError(
                f"{ep.path}: skill names {list(ep.skill_names)} differ from task {task.name!r}'s "
                f"{list(task.skill_names)}"
            )


def training_targets(episode: EpisodeData, task: TaskSpec, conditional: str) -> np.ndarray:
    """``episode``'s targets with conditional skills as ``conditional`` says ("terminal" or "ramp").

    Recomputed from the annotation stored with the episode at its tick stamps, with the export's
    ``ramp_frames``. The export's own setting must reproduce its stored targets exactly (else the task or
    the annotation changed since the export: :class:`DatasetError`), so only the conditional skills differ.
    A ``conditional`` other than "terminal" or "ramp" raises ConfigError.
    """
    if conditional not in ("terminal", "ramp"):
        raise ConfigError(f"conditional targets must be 'terminal' or 'ramp', got {conditional!r}")
    try:
        annotation = EpisodeAnnotation.from_dict(episode.meta["annotation"], source=str(episode.path))
        ramp_frames = int(episode.meta["ramp_frames"])
        exported_mode = episode.meta.get("export_config", {}).get("conditional_targets", "terminal")
    except (KeyError, TypeError, ValueError) as exc:
        raise DatasetError(f"{episode.path}: episode.json lacks what recomputing targets needs ({exc})") from exc
    stamps = np.asarray(episode.tick_stamps_ns)
    as_exported = progress_targets(annotation, task, stamps, ramp_frames, conditional_ramp=exported_mode == "ramp")
    if not np.array_equal(as_exported, np.asarray(episode.targets)):
        raise DatasetError(f"{episode.path}: the stored targets differ from the ones its annotation gives "
                           f"(task {task.name!r} or the annotation changed since the export): re-export it")
    if conditional == exported_mode:
        return np.asarray(episode.targets)
    return progress_targets(annotation, task, stamps, ramp_frames, conditional_ramp=conditional == "ramp")
