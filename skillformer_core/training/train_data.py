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


def training_targets(episode: EpisodeData, task: TaskSpec, conditional: str,
                     ramp_frames: int | None = None) -> np.ndarray:
    """``episode``'s targets with conditional skills as ``conditional`` says ("exported": as the export
    made them, "terminal" or "ramp") and ramps ``ramp_frames`` ticks long (None: the export's).

    Recomputed from the annotation stored with the episode at its tick stamps. The export's own settings
    must reproduce its stored targets exactly (else the task or the annotation changed since the export:
    :class:`DatasetError`), so only the discrete and conditional skills' ramps differ. A ``conditional``
    other than those three, or ``ramp_frames`` below 1, raises ConfigError.
    """
    if conditional not in ("exported", "terminal", "ramp"):
        raise ConfigError(f"conditional targets must be 'exported', 'terminal' or 'ramp', got {conditional!r}")
    if ramp_frames is not None and (isinstance(ramp_frames, bool) or not isinstance(ramp_frames, int)
                                    or ramp_frames < 1):
        raise ConfigError(f"ramp_frames must be an integer >= 1 or None, got {ramp_frames!r}")
    try:
        annotation = EpisodeAnnotation.from_dict(episode.meta["annotation"], source=str(episode.path))
        exported_frames = int(episode.meta["ramp_frames"])
        exported_mode = episode.meta.get("export_config", {}).get("conditional_targets", "terminal")
    except (KeyError, TypeError, ValueError) as exc:
        raise DatasetError(f"{episode.path}: episode.json lacks what recomputing targets needs ({exc})") from exc
    stamps = np.asarray(episode.tick_stamps_ns)
    as_exported = progress_targets(annotation, task, stamps, exported_frames,
                                   conditional_ramp=exported_mode == "ramp")
    if not np.array_equal(as_exported, np.asarray(episode.targets)):
        raise DatasetError(f"{episode.path}: the stored targets differ from the ones its annotation gives "
                           f"(task {task.name!r} or the annotation changed since the export): re-export it")
    mode = exported_mode if conditional == "exported" else conditional
    frames = exported_frames if ramp_frames is None else ramp_frames
    if mode == exported_mode and frames == exported_frames:
        return np.asarray(episode.targets)
    return progress_targets(annotation, task, stamps, frames, conditional_ramp=mode == "ramp")
