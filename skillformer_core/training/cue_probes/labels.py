"""Labelled ticks from an episode's annotation: the ticks inside a skill instance, the end of an
instance against its earlier ticks, outcomes, box indices, and the generator facts that place earlier
strokes of the same motion.

A tick is *inside* an instance when its stamp lies in ``[start_ns, end_ns]``, the rule of
:func:`~skillformer_core.recordings.annotations.progress_targets`.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from ...errors import ConfigError, DatasetError
from ...recordings.annotations import EpisodeAnnotation, SkillInstance

__all__ = [
    "CueLabels",
    "instance_ticks",
    "skill_instances",
    "skill_end_labels",
    "outcome_labels",
    "which_box_labels",
    "same_phase_windows",
    "window_labels",
    "generator_facts",
]


@dataclass(frozen=True)
class CueLabels:
    """Labelled ticks of one episode: ``ticks (n,)``, ``labels (n,)`` and, per tick, the start (ns) of
    the skill instance it was drawn from."""

    ticks: np.ndarray
    labels: np.ndarray
    instance_start_ns: np.ndarray

    @staticmethod
    def empty() -> "CueLabels":
        return CueLabels(np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros(0, np.int64))

    @staticmethod
    def concat(parts: Sequence["CueLabels"]) -> "CueLabels":
        if not parts:
            return CueLabels.empty()
        return CueLabels(*(np.concatenate([getattr(p, f) for p in parts]).astype(np.int64)
                           for f in ("ticks", "labels", "instance_start_ns")))

    def __len__(self) -> int:
        return int(self.ticks.size)


def instance_ticks(stamps_ns: np.ndarray, instance: SkillInstance) -> np.ndarray:
    """Indices of the ticks inside ``instance``: stamp in ``[start_ns, end_ns]`` (as progress_targets)."""
    stamps = np.asarray(stamps_ns, dtype=np.int64)
    return np.nonzero((stamps >= instance.start_ns) & (stamps <= instance.end_ns))[0]


def skill_instances(annotation: EpisodeAnnotation, skill: str) -> list[SkillInstance]:
    return [s for s in annotation.skills if s.skill == skill]


def _evenly(pool: np.ndarray, count: int) -> np.ndarray:
    """``count`` entries of ``pool`` spread evenly over it (all of it when it is not longer)."""
    if pool.size <= count:
        return pool
    return pool[((np.arange(count) + 0.5) * pool.size / count).astype(np.int64)]


def _in_windows(stamps: np.ndarray, windows_ns: Sequence[tuple[int, int]]) -> np.ndarray:
    """Mask of the stamps inside any of the ``(lo, hi]`` intervals."""
    mask = np.zeros(stamps.size, bool)
    for lo, hi in windows_ns:
        mask |= (stamps > lo) & (stamps <= hi)
    return mask


def skill_end_labels(annotation: EpisodeAnnotation, stamps_ns: np.ndarray, skill: str, *,
                     end_s: float | None = None, end_ticks: int | None = None, within_s: float | None = None,
                     negative_windows_ns: Sequence[tuple[int, int]] | None = None) -> CueLabels:
    """Ticks at the end of each instance of ``skill`` (label 1) against as many other ticks of it (0).

    Positives: the instance's ticks with a stamp in ``(end_ns - end_s, end_ns]``, or its last
    ``end_ticks`` ticks (exactly one of the two). Negatives come from the instance's other ticks: those
    in the ``within_s`` seconds before the first positive (all earlier ones when ``None``), and, with
    ``negative_windows_ns``, only those with a stamp in one of these ``(lo, hi]`` intervals; as many as
    there are positives, spread evenly over that pool.
    """
    if (end_s is None) == (end_ticks is None):
        raise ConfigError("skill_end_labels: give exactly one of end_s and end_ticks")
    stamps = np.asarray(stamps_ns, dtype=np.int64)
    parts = []
    for instance in skill_instances(annotation, skill):
        inside = instance_ticks(stamps, instance)
        if inside.size < 2:
            continue
        if end_ticks is not None:
            is_end = np.zeros(inside.size, bool)
            is_end[-end_ticks:] = True
        else:
            is_end = stamps[inside] > instance.end_ns - int(round(end_s * 1e9))
        positives, earlier = inside[is_end], inside[~is_end]
        if positives.size == 0:
            continue
        if within_s is not None:
            earlier = earlier[stamps[earlier] >= stamps[positives[0]] - int(round(within_s * 1e9))]
        if negative_windows_ns is not None:
            earlier = earlier[_in_windows(stamps[earlier], negative_windows_ns)]
        negatives = _evenly(earlier, positives.size)
        ticks = np.concatenate([positives, negatives])
        labels = np.concatenate([np.ones(positives.size, np.int64), np.zeros(negatives.size, np.int64)])
        parts.append(CueLabels(ticks, labels, np.full(ticks.size, instance.start_ns, np.int64)))
    return CueLabels.concat(parts)


def outcome_labels(annotation: EpisodeAnnotation, stamps_ns: np.ndarray, skills: Sequence[str],
                   terminal_ticks: int = 3) -> CueLabels:
    """The last ``terminal_ticks`` ticks of each instance of ``skills``, label 1 if its outcome is +1 else 0."""
    parts = []
    for instance in annotation.skills:
        if instance.skill not in skills:
            continue
        ticks = instance_ticks(stamps_ns, instance)[-terminal_ticks:]
        parts.append(CueLabels(ticks, np.full(ticks.size, int(instance.outcome > 0), np.int64),
                               np.full(ticks.size, instance.start_ns, np.int64)))
    return CueLabels.concat(parts)


def which_box_labels(annotation: EpisodeAnnotation, stamps_ns: np.ndarray, skill: str = "inspect box {k}",
                     boxes: Sequence[int] = (1, 2, 3), end_s: float | None = None, every: int = 4) -> CueLabels:
    """Ticks of ``skill`` (``{k}`` is the box) labelled ``k``: every ``every``-th one, counted back from
    the instance's terminal tick, of the whole instance or of its last ``end_s`` seconds."""
    stamps = np.asarray(stamps_ns, dtype=np.int64)
    parts = []
    for k in boxes:
        for instance in skill_instances(annotation, skill.format(k=k)):
            inside = instance_ticks(stamps, instance)
            if end_s is not None:
                inside = inside[stamps[inside] > instance.end_ns - int(round(end_s * 1e9))]
            ticks = inside[::-1][::every][::-1]  # always keeps the terminal tick
            parts.append(CueLabels(ticks, np.full(ticks.size, k, np.int64), np.full(ticks.size, instance.start_ns)))
    return CueLabels.concat(parts)


def same_phase_windows(strokes_s: Sequence[Sequence[float]], t0_ns: int, end_ns: int,
                       width_s: float) -> list[tuple[int, int]]:
    """``(lo, hi]`` stamp intervals (ns), one per stroke but the last: the ``width_s`` seconds up to the
    moment of that stroke as far from its start as ``end_ns`` is from the last stroke's start. The
    strokes of an episode share one duration, so this is the same phase of the same motion.

    ``strokes_s``: ``[start_s, end_s]`` per stroke on the script's clock; ``t0_ns`` its origin (as
    :meth:`~skillformer_core.synth.scripts.EpisodeScript.to_annotation` stamps skills)."""
    starts = [int(t0_ns + round(float(start) * 1e9)) for start, _ in strokes_s]
    offset, width = int(end_ns) - starts[-1], int(round(width_s * 1e9))
    return [(start + offset - width, start + offset) for start in starts[:-1]]


def window_labels(stamps_ns: np.ndarray, positive_windows_ns: Sequence[tuple[int, int]],
                  negative_windows_ns: Sequence[tuple[int, int]], instance_start_ns: int) -> CueLabels:
    """The ticks with a stamp in one of ``positive_windows_ns`` (label 1) against as many of those in
    ``negative_windows_ns`` (0, spread evenly); every ``(lo, hi]``. All ticks count as drawn from the
    instance starting at ``instance_start_ns`` (the timing views' origin)."""
    stamps = np.asarray(stamps_ns, dtype=np.int64)
    positives = np.nonzero(_in_windows(stamps, positive_windows_ns))[0]
    negatives = _evenly(np.nonzero(_in_windows(stamps, negative_windows_ns))[0], positives.size)
    ticks = np.concatenate([positives, negatives])
    labels = np.concatenate([np.ones(positives.size, np.int64), np.zeros(negatives.size, np.int64)])
    return CueLabels(ticks, labels, np.full(ticks.size, int(instance_start_ns), np.int64))


def generator_facts(episode: Any) -> tuple[dict[str, Any], int]:
    """The generator script's ``facts`` and ``t0_ns`` of an exported synthetic episode.

    Rebuilt from the source bag's ``synth.json`` (task, index, seed, options), as
    :func:`~skillformer_core.training.tactile_pretraining.task_frames.load_task_frames` does; the rebuilt
    annotation must equal the stored one, else the generator changed since the export (DatasetError)."""
    from ...synth.generate import RenderedEpisode, SynthOptions

    manifest_path = Path(episode.meta.get("source_bag", "")) / "synth.json"
    try:
        manifest = json.loads(manifest_path.read_text())
        rendered = RenderedEpisode(manifest["task"], int(manifest["index"]), int(manifest["seed"]),
                                   SynthOptions.from_dict(manifest["options"]))
    except (OSError, ValueError, KeyError) as exc:
        raise DatasetError(f"{episode.path}: could not rebuild its generator script from {manifest_path}: "
                           f"{exc}") from exc
    if rendered.annotation.to_dict()["skills"] != episode.meta["annotation"]["skills"]:
        raise DatasetError(f"{episode.path}: the generator's script (from {manifest_path}) no longer gives the "
                           "stored annotation: the generator changed since the export")
    return rendered.script.facts, int(rendered.t0_ns)
