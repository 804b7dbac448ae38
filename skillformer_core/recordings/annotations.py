"""Skill annotations of a recording and the progress targets derived from them (paper, Sec. 3.1).

An annotation file (``annotations.json``) lives inside the rosbag2 directory next to
``metadata.yaml``. It lists every executed skill instance of one episode::

    {
      "format": "skillformer.annotations",
      "version": 1,
      "task": "lamp_replacement",
      "episode": "lamp_replacement_0007",
      "clock": "rgb",                      # which stream's stamps the intervals refer to (informative)
      "skills": [
        {"skill": "reach bulb", "progress_type": "continuous",
         "start_ns": 1700000000000000000, "end_ns": 1700000003200000000, "outcome": 1},
        ...
      ]
    }

Rules (checked by :func:`validate_annotation`): every skill is in the task's vocabulary and its
``progress_type`` matches the task; ``end_ns >= start_ns``; instances are in chronological order and do
not overlap; a skill appears at most once per episode; ``outcome`` is +1, or -1 for conditional skills.
Times are ROS stamps in integer nanoseconds on the same clock as the sensor messages.

Targets at tick stamps ``t``: before an instance starts (and for skills never executed) 0; during it,
continuous = ``(t - start) / (end - start)``, discrete = 0 then a linear ramp to 1 over the last
``ramp_frames`` ticks up to the end, conditional = 0 then ``outcome`` (+1 success, -1 failure) at the
terminal tick (the paper's "three-valued targets"), or with ``conditional_ramp`` the discrete ramp to its
outcome (the paper also calls conditional skills "discrete skills that can terminate in success or
failure"; an option, measured no better on the synthetic blind search); after its end the target stays at
``outcome`` (a completed skill stays completed).
"""

from __future__ import annotations

import json
import os
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from ..errors import AnnotationError
from ..formats import check_header
from ..tasks import ProgressType, TaskSpec

__all__ = [
    "ANNOTATION_FILENAME",
    "SkillInstance",
    "EpisodeAnnotation",
    "annotation_problems",
    "validate_annotation",
    "load_annotation",
    "save_annotation",
    "progress_targets",
    "active_skill_indices",
]

ANNOTATION_FILENAME = "annotations.json"
_FORMAT = "skillformer.annotations"
_VERSION = 1


@dataclass(frozen=True)
class SkillInstance:
    """One executed skill: its interval (ns) and outcome (+1 success, -1 failure)."""

    skill: str
    progress_type: ProgressType
    start_ns: int
    end_ns: int
    outcome: int = 1

    def to_dict(self) -> dict[str, Any]:
        return {
            "skill": self.skill,
            "progress_type": self.progress_type.value,
            "start_ns": int(self.start_ns),
            "end_ns": int(self.end_ns),
            "outcome": int(self.outcome),
        }


@dataclass(frozen=True)
class EpisodeAnnotation:
    """All skill instances of one recorded episode, in chronological order."""

    task: str
    episode: str
    skills: tuple[SkillInstance, ...]
    clock: str = "rgb"

    def to_dict(self) -> dict[str, Any]:
        return {
            "format": _FORMAT,
            "version": _VERSION,
            "task": self.task,
            "episode": self.episode,
            "clock": self.clock,
            "skills": [s.to_dict() for s in self.skills],
        }

    @classmethod
    def from_dict(cls, data: Any, source: str = "<dict>") -> "EpisodeAnnotation":
        """The annotation of a :meth:`to_dict` document; AnnotationError naming ``source`` and the bad field."""
        check_header(data, _FORMAT, _VERSION, source, AnnotationError)
        for key in ("task", "episode", "skills"):
            if key not in data:
                raise AnnotationError(f"{source}: missing field {key!r}")
        if not isinstance(data["skills"], list):
            raise AnnotationError(f"{source}: 'skills' must be a list")
        instances = []
        for i, raw in enumerate(data["skills"]):
            where = f"{source}: skills[{i}]"
            if not isinstance(raw, dict):
                raise AnnotationError(f"{where} must be an object")
            missing = {"skill", "progress_type", "start_ns", "end_ns"} - set(raw)
            if missing:
                raise AnnotationError(f"{where} misses {sorted(missing)}")
            try:
                ptype = ProgressType(raw["progress_type"])
            except ValueError:
                raise AnnotationError(f"{where} has unknown progress_type {raw['progress_type']!r}") from None
            for key in ("start_ns", "end_ns"):
                if not isinstance(raw[key], int) or isinstance(raw[key], bool):
                    raise AnnotationError(f"{where} {key} must be an integer (nanoseconds), got {raw[key]!r}")
            outcome = raw.get("outcome", 1)
            if outcome not in (1, -1) or isinstance(outcome, bool):
                raise AnnotationError(f"{where} outcome must be 1 or -1, got {outcome!r}")
            instances.append(SkillInstance(str(raw["skill"]), ptype, raw["start_ns"], raw["end_ns"], outcome))
        return cls(task=str(data["task"]), episode=str(data["episode"]), skills=tuple(instances),
                   clock=str(data.get("clock", "rgb")))


def annotation_problems(annotation: EpisodeAnnotation, task: TaskSpec, source: str = "<annotation>") -> list[str]:
    """Every inconsistency of ``annotation`` with ``task`` (the rules of the module docstring), each
    naming the file, the skill instance and the field; empty when the annotation is valid."""
    problems: list[str] = []
    if annotation.task != task.name:
        problems.append(f"{source}: annotation is for task {annotation.task!r}, expected {task.name!r}")
    seen: set[str] = set()
    previous: SkillInstance | None = None
    for i, inst in enumerate(annotation.skills):
        where = f"{source}: skills[{i}] ({inst.skill!r})"
        if inst.end_ns < inst.start_ns:
            problems.append(f"{where}: end_ns {inst.end_ns} < start_ns {inst.start_ns}")
        if inst.skill not in task.skill_names:
            problems.append(f"{where}: unknown skill; task {task.name!r} has {list(task.skill_names)}")
        else:
            spec = task.skill(inst.skill)
            if inst.progress_type is not spec.progress_type:
                problems.append(f"{where}: progress_type {inst.progress_type.value!r} but the task says "
                                f"{spec.progress_type.value!r}")
            if inst.outcome == -1 and spec.progress_type is not ProgressType.CONDITIONAL:
                problems.append(f"{where}: outcome -1 is only allowed for conditional skills")
        if inst.skill in seen:
            problems.append(f"{where}: skill appears more than once in the episode")
        seen.add(inst.skill)
        if previous is not None and inst.start_ns < previous.end_ns:
            problems.append(f"{where}: starts at {inst.start_ns} before the previous skill {previous.skill!r} "
                            f"ends at {previous.end_ns} (overlap or out of order)")
        previous = inst
    return problems


def validate_annotation(annotation: EpisodeAnnotation, task: TaskSpec, source: str = "<annotation>") -> None:
    """Raise :class:`AnnotationError` naming every inconsistency with ``task`` (:func:`annotation_problems`)."""
    problems = annotation_problems(annotation, task, source)
    if problems:
        more = f" (and {len(problems) - 1} more: " + "; ".join(problems[1:]) + ")" if len(problems) > 1 else ""
        raise AnnotationError(problems[0] + more)


def load_annotation(path: str | Path, task: TaskSpec | None = None) -> EpisodeAnnotation:
    """Read ``annotations.json`` (or a bag directory containing it); validate against ``task`` if given.

    An unreadable, malformed or (with ``task``) inconsistent file raises :class:`AnnotationError`.
    """
    path = Path(path)
    if path.is_dir():
        path = path / ANNOTATION_FILENAME
    try:
        data = json.loads(path.read_text())
    except OSError as exc:
        raise AnnotationError(f"Could not read annotation {path}: {exc}") from exc
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:  # a corrupt file may not even be UTF-8
        raise AnnotationError(f"Could not parse annotation {path}: {exc}") from exc
    annotation = EpisodeAnnotation.from_dict(data, source=str(path))
    if task is not None:
        validate_annotation(annotation, task, source=str(path))
    return annotation


def save_annotation(annotation: EpisodeAnnotation, path: str | Path) -> Path:
    """Write atomically (temp file + rename). ``path`` may be the bag directory."""
    path = Path(path)
    if path.is_dir():
        path = path / ANNOTATION_FILENAME
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=".annotations.", suffix=".tmp")
    try:
        with os.fdopen(fd, "w") as fh:
            json.dump(annotation.to_dict(), fh, indent=1)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


def progress_targets(
    annotation: EpisodeAnnotation,
    task: TaskSpec,
    stamps_ns: Sequence[int] | np.ndarray,
    ramp_frames: int = 5,
    conditional_ramp: bool = False,
) -> np.ndarray:
    """Progress targets ``(T, num_skills)`` float32 in [-1, 1] at the given tick stamps.

    AnnotationError if ``ramp_frames < 1`` or ``stamps_ns`` is not 1-D; TaskError if an annotated skill
    is not in ``task``.
    """
    if ramp_frames < 1:
        raise AnnotationError(f"ramp_frames must be >= 1, got {ramp_frames}")
    stamps = np.asarray(stamps_ns, dtype=np.int64)
    if stamps.ndim != 1:
        raise AnnotationError(f"stamps_ns must be 1-D, got shape {stamps.shape}")
    targets = np.zeros((stamps.shape[0], task.num_skills), dtype=np.float32)
    for inst in annotation.skills:
        col = task.index(inst.skill)
        # Ticks inside [start, end]; the terminal tick is the last one at or before end.
        inside = np.nonzero((stamps >= inst.start_ns) & (stamps <= inst.end_ns))[0]
        after = stamps > inst.end_ns
        targets[after, col] = inst.outcome
        if inside.size == 0:
            continue
        if inst.progress_type is ProgressType.CONTINUOUS:
            span = max(inst.end_ns - inst.start_ns, 1)
            targets[inside, col] = (stamps[inside] - inst.start_ns) / span
        elif inst.progress_type is ProgressType.DISCRETE or conditional_ramp:
            # 0 during execution, then a sharp ramp over the last ticks to the outcome (+1, or -1 for a
            # failed conditional skill).
            ramp = inside[-ramp_frames:]
            targets[ramp, col] = inst.outcome * np.arange(1, ramp.size + 1, dtype=np.float32) / ramp.size
        else:  # conditional: the outcome at the terminal tick
            targets[inside[-1], col] = inst.outcome
    return targets


def active_skill_indices(
    annotation: EpisodeAnnotation, task: TaskSpec, stamps_ns: Sequence[int] | np.ndarray
) -> np.ndarray:
    """Index of the skill being executed at each tick, ``-1`` between or outside instances."""
    stamps = np.asarray(stamps_ns, dtype=np.int64)
    active = np.full(stamps.shape[0], -1, dtype=np.int64)
    for inst in annotation.skills:
        active[(stamps >= inst.start_ns) & (stamps <= inst.end_ns)] = task.index(inst.skill)
    return active
