"""Tasks as skill graphs: the skill vocabulary, progress types, event thresholds and transitions.

A task is data (``config/tasks/*.yaml``), validated on load (an invalid one raises :class:`TaskError`).
The three tasks of the paper ship as YAML files; users describe their own tasks the same way.

YAML schema::

    name: lamp_replacement          # task identifier
    description: replace a bulb     # free text (the task-level instruction used by ReWiND)
    memory_slots: 1                 # K of the event memory (LastK)
    start: reach bulb               # first skill of every episode
    successor_evidence: 0.7         # optional (default: off, the paper's rule only): see below
    successor_ticks: 10             # optional (default 5): consecutive ticks of that evidence
    plateau_level: 0.8              # optional (default: off): a continuous skill that stalls this high ends
    plateau_ticks: 10               # optional (default 10): ... after this many ticks ...
    plateau_tolerance: 0.02         # optional (default 0.02): ... within this band of its progress
    entry_guard_ticks: 10           # optional (default: off): a discrete/conditional event must cross
    revision_level: 0.9             # optional (default: off): a conditional outcome the skill's own
    revision_ticks: 5               # optional (default 5): progress later reverses is revised
    revision_window: 50             # optional (default: off): ... within this many ticks of its event
    confirm_level: 0.8              # optional (default: off): a discrete/conditional skill's event moves
    confirm_ticks: 5                # optional (default 5): the tracker once |progress| confirms it
    skills:
      - name: reach bulb            # language description, also the query text
        progress_type: continuous   # continuous | discrete | conditional
        event_threshold: 0.95       # optional; default 0.95 continuous, 0.25 discrete/conditional
        next: grasp bulb            # continuous/discrete: the skill that follows (omit for the last)
      - name: inspect box 1
        progress_type: conditional
        on_success: reach puzzle box   # conditional skills branch on their outcome
        on_failure: withdraw box 1

``successor_evidence`` lets the skill tracker recover from a missed event (beyond the paper, whose
tracker only moves when the active skill's own progress reaches its threshold): when a successor of the
active skill shows that it is under way -- a continuous successor's progress reaches
``successor_evidence``, a discrete or conditional successor's |progress| its own event threshold, on
``successor_ticks`` consecutive ticks -- the active skill is taken to have ended (on the branch that
successor belongs to) and its event fires with trigger ``successor``. See
:meth:`skillformer_core.estimator.tracker.SkillTracker.successor_evidence`.

``plateau_level`` (also beyond the paper) ends an active *continuous* skill whose progress has stopped
rising high up: on ``plateau_ticks`` consecutive ticks at or above ``plateau_level`` and within
``plateau_tolerance`` of each other (a skill under way keeps rising; one that has ended but is not yet
believed ended sits still just under its threshold). Its event fires with trigger ``plateau``. See
:meth:`skillformer_core.estimator.tracker.SkillTracker.plateau`.

``entry_guard_ticks`` (also beyond the paper) makes a discrete or conditional skill's event a crossing:
when the tracker enters such a skill while its |progress| already stands at or above its threshold (the
prediction of a skill that starts where another ends can spike at the boundary), the event waits until
|progress| has been below the threshold on a tick of this run, or until the skill has been active for
more than ``entry_guard_ticks`` ticks, whichever comes first. See
:meth:`skillformer_core.estimator.tracker.SkillTracker.threshold_allowed`.

``revision_level`` (also beyond the paper) lets the tracker revise a conditional skill's outcome: while
the tracker is in the skill that followed a conditional skill's event, the conditional skill's own progress
is still read on every tick, and when it stands at ``revision_level`` or beyond *with the other sign* on
``revision_ticks`` consecutive ticks (the model now reads the opposite outcome plainly), the tracker
moves to the other branch's skill. The event fires again for the conditional skill with the revised
outcome and trigger ``revision``, and its window replaces the first one in the memory. With
``revision_window`` set, only within that many ticks of the event: long after it, the skill's progress
reads later scenes, not the inspection it scored. See
:meth:`skillformer_core.estimator.tracker.SkillTracker.revision`.

``confirm_level`` (also beyond the paper) separates what a discrete or conditional skill's event does to
the memory from what it does to the tracker. At the paper's event (|progress| reaching the skill's
threshold, 0.25 by default) its window enters the memory as always -- the window the model was trained
to read, taken while the cue is still in view -- but the tracker stays in the skill and announces the
event only once |progress| reaches ``confirm_level``, or ``confirm_ticks`` ticks later, whichever comes
first (a discrete or conditional target ramps up over the skill's last ticks, so the threshold is
crossed a few ticks before the skill ends). The outcome is the sign at confirmation; where it differs
from the retained window's, that window is replaced by the confirming tick's, as a revision does. The
memory then holds the same window at the same tick as without the setting; only the active skill, and
the published event, follow later. See :meth:`skillformer_core.estimator.tracker.SkillTracker.confirmation`.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping, Sequence

import yaml

from .errors import TaskError

__all__ = [
    "ProgressType",
    "SkillSpec",
    "TaskSpec",
    "DEFAULT_EVENT_THRESHOLDS",
    "TRACKER_FIELDS",
    "TASKS_DIR",
    "load_task",
    "task_from_dict",
    "builtin_task",
    "builtin_task_names",
    "resolve_task",
    "checkpoint_task",
]

#: Task fields that only set how the deployed tracker recovers a missed event (not what a model is trained
#: on, nor how training selects its events): a shipped task file may change them after its models were trained.
TRACKER_FIELDS = ("successor_evidence", "successor_ticks", "plateau_level", "plateau_ticks", "plateau_tolerance",
                  "entry_guard_ticks", "revision_level", "revision_ticks", "revision_window", "confirm_level",
                  "confirm_ticks")

#: Directory holding the shipped task definitions.
TASKS_DIR = Path(__file__).resolve().parent.parent / "config" / "tasks"


class ProgressType(str, enum.Enum):
    """How a skill's progress target is defined (paper, Sec. 3.1)."""

    CONTINUOUS = "continuous"  # linear in time over the annotated interval
    DISCRETE = "discrete"  # 0, then a ramp to 1 over the last few frames
    CONDITIONAL = "conditional"  # 0, then +1 (success) or -1 (failure) at termination


#: tau of the paper's event rule |p| >= tau (Sec. 3.4).
DEFAULT_EVENT_THRESHOLDS: Mapping[ProgressType, float] = {
    ProgressType.CONTINUOUS: 0.95,
    ProgressType.DISCRETE: 0.25,
    ProgressType.CONDITIONAL: 0.25,
}


@dataclass(frozen=True)
class SkillSpec:
    """One primitive skill of a task's vocabulary."""

    name: str
    progress_type: ProgressType
    event_threshold: float
    next: str | None = None
    on_success: str | None = None
    on_failure: str | None = None

    def __post_init__(self) -> None:
        if not self.name or not isinstance(self.name, str):
            raise TaskError(f"skill name must be a non-empty string, got {self.name!r}")
        if not 0.0 < self.event_threshold <= 1.0:
            raise TaskError(
                f"skill {self.name!r}: event_threshold must be in (0, 1], got {self.event_threshold}"
            )
        if self.progress_type is ProgressType.CONDITIONAL:
            if self.next is not None:
                raise TaskError(f"conditional skill {self.name!r} uses on_success/on_failure, not next")
        elif self.on_success is not None or self.on_failure is not None:
            raise TaskError(f"{self.progress_type.value} skill {self.name!r} cannot have on_success/on_failure")

    def successor(self, outcome: int) -> str | None:
        """The skill that follows this one when it ends with ``outcome`` (+1 / -1)."""
        if self.progress_type is ProgressType.CONDITIONAL:
            return self.on_success if outcome > 0 else self.on_failure
        return self.next


def _is_number(value: Any) -> bool:
    """An int or float, not a bool."""
    return isinstance(value, (int, float)) and not isinstance(value, bool)


@dataclass(frozen=True)
class TaskSpec:
    """A task: ordered skill vocabulary, its graph and the event-memory size."""

    name: str
    skills: tuple[SkillSpec, ...]
    memory_slots: int
    start: str
    description: str = ""
    #: Progress a continuous successor of the active skill must reach for the tracker to move on without
    #: the active skill's own event (``None``: the paper's rule only). See the module docstring.
    successor_evidence: float | None = None
    #: Consecutive ticks the same successor must show that evidence (filters one-tick spikes).
    successor_ticks: int = 5
    #: Progress at or above which a continuous active skill that has stopped rising is taken to have
    #: ended (``None``: off). See the module docstring.
    plateau_level: float | None = None
    #: Consecutive ticks the progress must stay at or above ``plateau_level``...
    plateau_ticks: int = 10
    #: ... and within this band (max - min over those ticks).
    plateau_tolerance: float = 0.02
    #: Ticks after entering a discrete or conditional skill during which its event needs a crossing from
    #: below its threshold (``None``: off, the paper's rule). See the module docstring.
    entry_guard_ticks: int | None = None
    #: |progress| of the opposite sign at or beyond which a conditional skill's outcome is revised while
    #: the tracker is in the skill that followed it (``None``: off). See the module docstring.
    revision_level: float | None = None
    #: Consecutive ticks that contrary evidence must last.
    revision_ticks: int = 5
    #: Ticks after the conditional skill's event during which a revision may happen (``None``: for as
    #: long as the tracker is in the skill that followed it).
    revision_window: int | None = None
    #: |progress| at or beyond which the tracker moves on from a discrete or conditional skill whose event
    #: has retained its window (``None``: at the event itself, the paper's rule). See the module docstring.
    confirm_level: float | None = None
    #: Ticks after that event after which the tracker moves on without the confirmation.
    confirm_ticks: int = 5
    _index: dict[str, int] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        if not self.name:
            raise TaskError("task name must be non-empty")
        if not self.skills:
            raise TaskError(f"task {self.name!r}: needs at least one skill")
        if self.memory_slots < 0:
            raise TaskError(f"task {self.name!r}: memory_slots must be >= 0, got {self.memory_slots}")
        for name in ("successor_evidence", "plateau_level", "revision_level", "confirm_level"):
            level = getattr(self, name)
            if level is not None and not (_is_number(level) and 0.0 < float(level) <= 1.0):
                raise TaskError(f"task {self.name!r}: {name} must be a number in (0, 1] or null, got {level!r}")
        for name, least in (("successor_ticks", 1), ("plateau_ticks", 2), ("revision_ticks", 1),
                            ("confirm_ticks", 1)):
            ticks = getattr(self, name)
            if isinstance(ticks, bool) or not isinstance(ticks, int) or ticks < least:
                raise TaskError(f"task {self.name!r}: {name} must be an integer >= {least}, got {ticks!r}")
        for name in ("entry_guard_ticks", "revision_window"):
            ticks = getattr(self, name)
            if ticks is not None and (isinstance(ticks, bool) or not isinstance(ticks, int) or ticks < 1):
                raise TaskError(f"task {self.name!r}: {name} must be an integer >= 1 or null, got {ticks!r}")
        band = self.plateau_tolerance
        if not (_is_number(band) and 0.0 <= float(band) < 1.0):
            raise TaskError(f"task {self.name!r}: plateau_tolerance must be a number in [0, 1), got {band!r}")
        index: dict[str, int] = {}
        for i, skill in enumerate(self.skills):
            if skill.name in index:
                raise TaskError(f"task {self.name!r}: skill {skill.name!r} listed twice")
            index[skill.name] = i
        object.__setattr__(self, "_index", index)
        if self.start not in index:
            raise TaskError(f"task {self.name!r}: start skill {self.start!r} is not in its skills")
        for skill in self.skills:
            for label, target in (("next", skill.next), ("on_success", skill.on_success),
                                  ("on_failure", skill.on_failure)):
                if target is not None and target not in index:
                    raise TaskError(
                        f"task {self.name!r}: skill {skill.name!r} {label} -> unknown skill {target!r}"
                    )

    @property
    def skill_names(self) -> tuple[str, ...]:
        return tuple(s.name for s in self.skills)

    @property
    def num_skills(self) -> int:
        return len(self.skills)

    def index(self, skill_name: str) -> int:
        """Position of ``skill_name`` in the vocabulary; TaskError naming the task if unknown."""
        try:
            return self._index[skill_name]
        except KeyError:
            raise TaskError(
                f"task {self.name!r} has no skill {skill_name!r}; known: {', '.join(self.skill_names)}"
            ) from None

    def skill(self, skill_name: str) -> SkillSpec:
        return self.skills[self.index(skill_name)]

    def thresholds(self) -> tuple[float, ...]:
        return tuple(s.event_threshold for s in self.skills)

    def graph_dict(self) -> dict[str, Any]:
        """:meth:`to_dict` without the tracker's recovery settings (:data:`TRACKER_FIELDS`): what a model
        trained on this task depends on. Two tasks with equal graphs differ at most in how the deployed
        tracker recovers a missed event."""
        return {k: v for k, v in self.to_dict().items() if k not in TRACKER_FIELDS}

    def to_dict(self) -> dict[str, Any]:
        skills = []
        for s in self.skills:
            entry: dict[str, Any] = {
                "name": s.name,
                "progress_type": s.progress_type.value,
                "event_threshold": s.event_threshold,
            }
            for key in ("next", "on_success", "on_failure"):
                if getattr(s, key) is not None:
                    entry[key] = getattr(s, key)
            skills.append(entry)
        return {
            "name": self.name,
            "description": self.description,
            "memory_slots": self.memory_slots,
            "start": self.start,
            "skills": skills,
            **({} if self.successor_evidence is None else {"successor_evidence": self.successor_evidence,
                                                           "successor_ticks": self.successor_ticks}),
            **({} if self.plateau_level is None else {"plateau_level": self.plateau_level,
                                                      "plateau_ticks": self.plateau_ticks,
                                                      "plateau_tolerance": self.plateau_tolerance}),
            **({} if self.entry_guard_ticks is None else {"entry_guard_ticks": self.entry_guard_ticks}),
            **({} if self.revision_level is None else {"revision_level": self.revision_level,
                                                       "revision_ticks": self.revision_ticks}),
            **({} if self.revision_window is None else {"revision_window": self.revision_window}),
            **({} if self.confirm_level is None else {"confirm_level": self.confirm_level,
                                                      "confirm_ticks": self.confirm_ticks}),
        }


def task_from_dict(data: Mapping[str, Any], source: str = "<dict>") -> TaskSpec:
    """Build and validate a :class:`TaskSpec` from parsed YAML/JSON; a TaskError names ``source``."""
    if not isinstance(data, Mapping):
        raise TaskError(f"{source}: a task must be a mapping, got {type(data).__name__}")
    allowed = {"name", "description", "memory_slots", "start", "skills", *TRACKER_FIELDS}
    unknown = set(data) - allowed
    if unknown:
        raise TaskError(f"{source}: unknown task field(s) {sorted(unknown)}; allowed {sorted(allowed)}")
    for key in ("name", "memory_slots", "skills"):
        if key not in data:
            raise TaskError(f"{source}: missing task field {key!r}")
    raw_skills = data["skills"]
    if not isinstance(raw_skills, list) or not raw_skills:
        raise TaskError(f"{source}: 'skills' must be a non-empty list")
    skills = []
    skill_fields = {"name", "progress_type", "event_threshold", "next", "on_success", "on_failure"}
    for i, raw in enumerate(raw_skills):
        if not isinstance(raw, Mapping):
            raise TaskError(f"{source}: skills[{i}] must be a mapping")
        bad = set(raw) - skill_fields
        if bad:
            raise TaskError(f"{source}: skills[{i}] has unknown field(s) {sorted(bad)}")
        try:
            ptype = ProgressType(raw.get("progress_type"))
        except ValueError:
            raise TaskError(
                f"{source}: skills[{i}] ({raw.get('name')!r}) progress_type {raw.get('progress_type')!r} "
                f"is not one of {[p.value for p in ProgressType]}"
            ) from None
        threshold = raw.get("event_threshold", DEFAULT_EVENT_THRESHOLDS[ptype])
        if not isinstance(threshold, (int, float)) or isinstance(threshold, bool):
            raise TaskError(f"{source}: skills[{i}] event_threshold must be a number, got {threshold!r}")
        skills.append(
            SkillSpec(
                name=str(raw.get("name", "")),
                progress_type=ptype,
                event_threshold=float(threshold),
                next=raw.get("next"),
                on_success=raw.get("on_success"),
                on_failure=raw.get("on_failure"),
            )
        )
    memory_slots = data["memory_slots"]
    if not isinstance(memory_slots, int) or isinstance(memory_slots, bool):
        raise TaskError(f"{source}: memory_slots must be an integer, got {memory_slots!r}")
    return TaskSpec(
        name=str(data["name"]),
        skills=tuple(skills),
        memory_slots=memory_slots,
        start=str(data.get("start", skills[0].name)),
        description=str(data.get("description", "")),
        **{name: data[name] for name in TRACKER_FIELDS if name in data},  # the rest keep TaskSpec's defaults
    )


def load_task(path: str | Path) -> TaskSpec:
    """Load a task definition from a YAML file; TaskError if it cannot be read, parsed or validated."""
    path = Path(path)
    try:
        data = yaml.safe_load(path.read_text())
    except OSError as exc:
        raise TaskError(f"Could not read task file {path}: {exc}") from exc
    except yaml.YAMLError as exc:
        raise TaskError(f"Could not parse task file {path}: {exc}") from exc
    return task_from_dict(data, source=str(path))


def builtin_task_names() -> list[str]:
    return sorted(p.stem for p in TASKS_DIR.glob("*.yaml"))


def builtin_task(name: str) -> TaskSpec:
    """One of the shipped tasks (``lamp_replacement``, ``bottle_capping``, ``blind_cube_search``); TaskError
    for any other name."""
    path = TASKS_DIR / f"{name}.yaml"
    if not path.is_file():
        raise TaskError(f"no built-in task {name!r}; available: {', '.join(builtin_task_names())}")
    return load_task(path)


def _looks_like_path(name: str) -> bool:
    return name.endswith((".yaml", ".yml")) or "/" in name or "\\" in name


def resolve_task(name_or_path: str | Path | TaskSpec) -> TaskSpec:
    """A task given as a built-in name (``lamp_replacement``) or as the path of a task YAML file.

    This is what every tool's ``task`` option means (export, train, eval, infer, launch). A built-in
    name wins over a file of the same name in the working directory; anything that looks like a path
    (a ``.yaml`` / ``.yml`` suffix or a directory separator) or names an existing file is loaded as a
    file, so a missing file is reported as such rather than as an unknown name. Either failure is a
    :class:`TaskError`.
    """
    if isinstance(name_or_path, TaskSpec):
        return name_or_path
    name = str(name_or_path)
    if not name:
        raise TaskError("task must be a built-in task name or a task YAML file, got ''")
    if name in builtin_task_names():
        return builtin_task(name)
    path = Path(name)
    if _looks_like_path(name) or path.is_file():
        if not path.is_file():
            raise TaskError(f"task file {path} does not exist (a task is a built-in name: "
                            f"{', '.join(builtin_task_names())}, or the path of a task YAML file)")
        return load_task(path)
    raise TaskError(f"task {name!r} is neither a built-in task ({', '.join(builtin_task_names())}) nor a task "
                    "YAML file")


def checkpoint_task(metadata: Mapping[str, Any], vocabularies: Mapping[str, Sequence[str]],
                    requested: str | Path | TaskSpec | None = None, source: str = "checkpoint") -> TaskSpec:
    """The task a model runs on: ``requested``, or the task graph the checkpoint was trained on.

    ``metadata`` is the checkpoint's metadata (the trainer stores the whole graph as
    ``metadata.task_spec`` and its name as ``metadata.task``); ``vocabularies`` maps each task the
    checkpoint has skill embeddings for to its skill names. Without ``requested`` the stored graph is
    used (a checkpoint from before ``task_spec`` falls back to the built-in task it names). A requested
    task is resolved like any task option -- the name of the stored task also resolves to the stored
    graph -- and must have exactly the skills the checkpoint embedded for a task of that name; otherwise
    a :class:`TaskError` names both vocabularies.

    Where the stored graph is used and a built-in task of that name has the same graph
    (:meth:`TaskSpec.graph_dict`), the built-in task is returned: its tracker settings
    (:data:`TRACKER_FIELDS`) are the shipped ones even for a model trained before they were chosen, so
    the live node, ``skillformer-bag eval`` and the results tool run the same tracker.
    """
    stored: TaskSpec | None = None
    raw = metadata.get("task_spec") if isinstance(metadata, Mapping) else None
    if raw is not None:
        try:
            stored = task_from_dict(raw, source=f"{source}: metadata.task_spec")
        except TaskError as exc:
            raise TaskError(f"{source}: the stored task graph is invalid: {exc}") from None
    stored_name = stored.name if stored is not None else metadata.get("task")
    if stored is not None and stored.name in builtin_task_names():
        shipped = builtin_task(stored.name)
        if shipped.graph_dict() == stored.graph_dict():
            stored = shipped  # the same graph: the shipped file's tracker settings apply
    if requested is None or requested == "":
        if stored is not None:
            task = stored
        elif isinstance(stored_name, str) and stored_name in builtin_task_names():
            task = builtin_task(stored_name)
        else:
            known = ", ".join(sorted(vocabularies)) or "none"
            raise TaskError(f"{source} does not record the task it was trained on (no metadata.task_spec); "
                            f"give the task (a built-in name or a task YAML file) explicitly; it has skill "
                            f"embeddings for: {known}")
    elif stored is not None and not isinstance(requested, TaskSpec) and str(requested) == stored.name:
        task = stored
    else:
        task = resolve_task(requested)
    if task.name not in vocabularies:
        stored_list = "; ".join(f"{name}: {list(names)}" for name, names in sorted(vocabularies.items()))
        raise TaskError(f"{source} was not trained on task {task.name!r} (skills {list(task.skill_names)}); "
                        f"it has skill embeddings for {stored_list or 'no task'}")
    names = tuple(vocabularies[task.name])
    if names != task.skill_names:
        missing = [n for n in task.skill_names if n not in names]
        extra = [n for n in names if n not in task.skill_names]
        detail = f"missing {missing}, extra {extra}" if missing or extra else "the same skills in another order"
        raise TaskError(f"task {task.name!r} has skills {list(task.skill_names)}, but {source} was trained on "
                        f"{list(names)} ({detail})")
    return task
