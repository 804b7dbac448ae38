"""The active skill, followed along the task's skill graph from detected events (paper, Sec. 3.4).

The event rule checks only the active skill ``a_t``: when its predicted progress reaches its
threshold, the skill has ended, and the graph (:class:`~skillformer_core.tasks.TaskSpec`) says which
skill follows. Continuous and discrete skills have one successor; a conditional skill branches on
the sign of the progress that triggered the event (+1 success, -1 failure). After the last skill the
task is finished and no skill is active (``None``).

A missed event would otherwise stall the tracker for the rest of the episode (a completed continuous
skill whose prediction plateaus just under 0.95 never fires). With the task's ``successor_evidence``
set, :meth:`SkillTracker.successor_evidence` also ends the active skill when one of its successors is
plainly under way; the estimator fires that event with trigger ``"successor"``; with ``plateau_level`` set, :meth:`SkillTracker.plateau`
ends an active continuous skill whose progress sits still high up (trigger ``"plateau"``). A wrong
branch is as bad as a missed event: with ``revision_level`` set, :meth:`SkillTracker.revision` takes the
other branch of a conditional skill whose own progress, read on while the tracker is in the skill that
followed it, plainly shows the other outcome (trigger ``"revision"``). With ``confirm_level`` set, a
discrete or conditional skill's event retains its window at once but the tracker stays in the skill until
its progress confirms the end (:meth:`SkillTracker.hold`, :meth:`SkillTracker.confirmation`). All are off
by default (the paper's rule only).

A planner may know better (it chose the next skill, or a human intervened): :meth:`SkillTracker.set_active`
takes its word. The source then reads ``"planner"`` until the next event, after which the tracker
continues along the graph from the skill that ended.
"""

from __future__ import annotations

from collections import deque
from typing import Literal, Sequence

from ..errors import TaskError
from ..tasks import ProgressType, TaskSpec

__all__ = ["ActiveSource", "EventTrigger", "SkillTracker"]

#: Who decided the current active skill.
ActiveSource = Literal["tracker", "planner", "oracle"]
#: What fired an event: the active skill's own progress reaching its threshold (the paper's rule), or
#: a successor's progress showing the active skill had ended (:meth:`SkillTracker.successor_evidence`).
#: ``"plateau"``: the active continuous skill's own progress stopped rising high up (:meth:`SkillTracker.plateau`).
#: ``"revision"``: a conditional skill's outcome, revised by its own later progress (:meth:`SkillTracker.revision`).
EventTrigger = Literal["threshold", "successor", "plateau", "revision"]


class SkillTracker:
    """Active skill index over ``task``'s graph; starts at ``task.start``."""

    def __init__(self, task: TaskSpec) -> None:
        self._task = task
        self._active: int | None = task.index(task.start)
        self._source: ActiveSource = "tracker"
        self._streak: tuple[int, int, int] | None = None  # (outcome, successor, consecutive ticks) of the evidence
        # the active skill's last progress values at or above the plateau level (plateau rule)
        self._recent: deque[float] = deque(maxlen=task.plateau_ticks)
        # entry guard: ticks the active skill has been active, and whether its |progress| has been below
        # its threshold on one of them
        self._entry: tuple[int, bool] = (0, False)
        # outcome revision: (conditional skill, outcome taken, consecutive ticks of contrary evidence, ticks
        # watched) while the tracker is in the skill that followed that conditional skill's event
        self._revisable: tuple[int, int, int, int] | None = None
        # confirmation: (active skill, outcome its event retained, ticks waited) between a discrete or
        # conditional skill's event and the tracker moving on (task.confirm_level)
        self._held: tuple[int, int, int] | None = None

    def _forget_evidence(self) -> None:
        """The active skill changed: the recoveries' evidence about the previous one no longer counts."""
        self._streak = None
        self._recent.clear()
        self._entry = (0, False)
        self._revisable = None
        self._held = None

    @property
    def task(self) -> TaskSpec:
        return self._task

    @property
    def active_index(self) -> int | None:
        """Index into ``task.skill_names`` of the active skill, ``None`` when no skill is active."""
        return self._active

    @property
    def active_name(self) -> str | None:
        return None if self._active is None else self._task.skill_names[self._active]

    @property
    def source(self) -> ActiveSource:
        """``"tracker"`` (followed the graph) or ``"planner"`` (set by :meth:`set_active`)."""
        return self._source

    @property
    def finished(self) -> bool:
        return self._active is None

    def on_event(self, skill_index: int, outcome: int) -> int | None:
        """Skill ``skill_index`` ended with ``outcome``; move to its successor and return it (or ``None``).

        ``outcome`` is the sign of the triggering progress; only conditional skills branch on it, every
        other skill has a single successor whatever the sign. TaskError for an index outside the task or
        an outcome other than +1 / -1.
        """
        if isinstance(skill_index, bool) or not 0 <= int(skill_index) < self._task.num_skills:
            raise TaskError(
                f"task {self._task.name!r}: event skill index {skill_index!r} is outside "
                f"0..{self._task.num_skills - 1}"
            )
        if outcome not in (1, -1):
            raise TaskError(f"task {self._task.name!r}: event outcome must be +1 or -1, got {outcome!r}")
        spec = self._task.skills[int(skill_index)]
        successor = spec.successor(outcome)
        self._active = None if successor is None else self._task.index(successor)
        self._source = "tracker"
        self._forget_evidence()
        if (self._task.revision_level is not None and self._active is not None
                and spec.progress_type is ProgressType.CONDITIONAL and spec.successor(-outcome) is not None):
            self._revisable = (int(skill_index), outcome, 0, 0)
        return self._active

    def holds(self, skill_index: int) -> bool:
        """Whether an event of ``skill_index`` (the active skill's, from its own threshold) waits for a
        confirmation before the tracker moves on: the task sets ``confirm_level`` and the skill is discrete
        or conditional. The caller then retains the event's window and calls :meth:`hold`."""
        return (self._task.confirm_level is not None
                and self._task.skills[int(skill_index)].progress_type is not ProgressType.CONTINUOUS)

    def hold(self, skill_index: int, outcome: int) -> None:
        """The active skill's event retained its window with ``outcome``; stay in it until
        :meth:`confirmation` says to move on. TaskError unless it is the active skill and :meth:`holds`."""
        if self._active is None or int(skill_index) != self._active or not self.holds(skill_index):
            raise TaskError(f"task {self._task.name!r}: skill index {skill_index!r} is not an active skill "
                            "whose event waits for a confirmation")
        if outcome not in (1, -1):
            raise TaskError(f"task {self._task.name!r}: event outcome must be +1 or -1, got {outcome!r}")
        self._held = (int(skill_index), outcome, 0)

    @property
    def held(self) -> tuple[int, int] | None:
        """``(skill, outcome)`` of the event waiting for its confirmation (``None``: none)."""
        return None if self._held is None else self._held[:2]

    def confirmation(self, value: float) -> int | None:
        """Call once per tick while an event is :attr:`held`, with the held skill's progress: the outcome
        to move on with -- for a conditional skill the sign of ``value`` once |value| reaches
        ``task.confirm_level``, for a discrete one +1 once ``value`` does; the held outcome once
        ``task.confirm_ticks`` ticks have passed without that -- or ``None`` to stay. The
        caller then calls :meth:`on_event` with it (and, where it differs from the held outcome, replaces
        the retained window). TaskError when nothing is held."""
        if self._held is None:
            raise TaskError(f"task {self._task.name!r}: no event is waiting for a confirmation")
        index, outcome, waited = self._held
        value = float(value)
        if self._task.skills[index].progress_type is ProgressType.CONDITIONAL:
            if abs(value) >= float(self._task.confirm_level):
                return -1 if value < 0 else 1
        elif value >= float(self._task.confirm_level):  # a discrete skill ends one way only
            return 1
        waited += 1
        self._held = (index, outcome, waited)
        return outcome if waited >= self._task.confirm_ticks else None

    @property
    def revisable(self) -> int | None:
        """The conditional skill whose outcome :meth:`revision` is watching (``None``: none)."""
        return None if self._revisable is None else self._revisable[0]

    def revision(self, progress: Sequence[float]) -> tuple[int, int] | None:
        """Call once per tick with every skill's progress: ``(conditional skill, revised outcome)`` once the
        outcome the tracker took at that skill's event is plainly contradicted, else ``None``.

        Armed by :meth:`on_event` for a conditional skill whose other outcome leads somewhere, when the task
        sets ``revision_level``, and only while the tracker is in the skill that followed it (any other
        event, :meth:`set_active` or :meth:`reset` disarms it). Contradicted: the conditional skill's own
        progress at ``revision_level`` or beyond with the sign of the other outcome on
        ``task.revision_ticks`` consecutive calls. With ``task.revision_window`` set, the watch ends after
        that many calls (ticks after the event). The caller then calls :meth:`on_revision`.
        """
        if self._revisable is None:
            return None
        index, outcome, count, age = self._revisable
        window = self._task.revision_window
        if window is not None and age >= window:
            self._revisable = None
            return None
        value = float(progress[index])
        count = count + 1 if -outcome * value >= float(self._task.revision_level) else 0
        self._revisable = (index, outcome, count, age + 1)
        return (index, -outcome) if count >= self._task.revision_ticks else None

    def on_revision(self) -> int | None:
        """Take the other branch of the watched conditional skill (after :meth:`revision` returned it) and
        return the skill moved to. TaskError when nothing is being watched."""
        if self._revisable is None:
            raise TaskError(f"task {self._task.name!r}: no conditional outcome is open to revision")
        index, outcome, _, _ = self._revisable
        successor = self._task.skills[index].successor(-outcome)
        self._active = None if successor is None else self._task.index(successor)
        self._source = "tracker"
        self._forget_evidence()  # a revised outcome is not revised again
        return self._active

    def successor_evidence(self, progress: Sequence[float]) -> tuple[int, int] | None:
        """Call once per tick: ``(outcome, successor index)`` once a successor shows that the active skill
        has ended, else ``None``.

        ``progress`` holds this tick's prediction of every skill (task order). Only when the task sets
        ``successor_evidence`` and a skill is active. A successor is *under way* when its progress
        reaches the task's ``successor_evidence`` (continuous: its progress rises while it runs) or its
        own event threshold (discrete and conditional skills stay near 0 until they end, so only their
        end is evidence; a conditional one in either sign). A conditional active skill has one candidate
        per branch, and the branch gives the outcome (+1 success, -1 failure); otherwise the outcome is
        +1. When several candidates are under way, the one furthest past its level (value / level) wins.
        The same candidate must win on ``task.successor_ticks`` consecutive calls (a one-tick spike of a
        future skill's prediction is not evidence). The caller fires the event (:meth:`on_event`); this
        method only counts the streak.
        """
        level = self._task.successor_evidence
        if level is None or self._active is None:
            self._streak = None
            return None
        if len(progress) != self._task.num_skills:
            raise TaskError(f"task {self._task.name!r}: progress has {len(progress)} values, expected "
                            f"{self._task.num_skills}")
        spec = self._task.skills[self._active]
        outcomes = (1, -1) if spec.progress_type is ProgressType.CONDITIONAL else (1,)
        best: tuple[float, int, int] | None = None
        for outcome in outcomes:
            name = spec.successor(outcome)
            if name is None:
                continue
            index = self._task.index(name)
            successor = self._task.skills[index]
            value = float(progress[index])
            if successor.progress_type is ProgressType.CONTINUOUS:
                strength = value / float(level)
            elif successor.progress_type is ProgressType.CONDITIONAL:
                strength = abs(value) / successor.event_threshold
            else:
                strength = value / successor.event_threshold
            if strength >= 1.0 and (best is None or strength > best[0]):
                best = (strength, outcome, index)
        if best is None:
            self._streak = None
            return None
        streak = self._streak
        count = streak[2] + 1 if streak is not None and streak[:2] == best[1:] else 1
        self._streak = (best[1], best[2], count)
        return (best[1], best[2]) if count >= self._task.successor_ticks else None

    def plateau(self, value: float) -> bool:
        """Call once per tick with the active skill's progress: True once a continuous active skill has
        stalled high up -- its last ``task.plateau_ticks`` values all at or above ``task.plateau_level``
        and within ``task.plateau_tolerance`` of each other.

        A continuous skill's progress rises while it runs; one that has ended but whose prediction sits just
        under its threshold (its event not yet in memory, so the model is not sure) stays flat. Only when the
        task sets ``plateau_level`` and the active skill is continuous; the history restarts with every
        change of active skill. The caller fires the event (:meth:`on_event`).
        """
        level = self._task.plateau_level
        recent = self._recent
        value = float(value)
        if level is None or self._active is None or value < level or \
                self._task.skills[self._active].progress_type is not ProgressType.CONTINUOUS:
            recent.clear()
            return False
        recent.append(value)  # the deque keeps the last plateau_ticks
        return len(recent) == recent.maxlen and max(recent) - min(recent) <= self._task.plateau_tolerance

    def threshold_allowed(self, value: float) -> bool:
        """Call once per tick with the active skill's progress: may its own threshold end it on this tick?

        Always True for a continuous skill, or when the task sets no ``entry_guard_ticks``. For a discrete
        or conditional active skill the event must be a crossing: True once |progress| has been below the
        skill's threshold on a tick since the tracker entered it, or once the skill has been active for more
        than ``task.entry_guard_ticks`` ticks (so a prediction that never falls back cannot stall the tracker).
        A value at or above the threshold on the skill's first ticks is then the spike of a skill that
        starts where another ends, not its end.
        """
        guard = self._task.entry_guard_ticks
        if guard is None or self._active is None:
            return True
        spec = self._task.skills[self._active]
        if spec.progress_type is ProgressType.CONTINUOUS:
            return True
        ticks, crossed = self._entry
        crossed = crossed or abs(float(value)) < spec.event_threshold
        ticks += 1
        self._entry = (ticks, crossed)
        return crossed or ticks > guard

    def set_active(self, skill_name: str | None) -> None:
        """Take the planner's word for the active skill (``None``: no skill is being executed); TaskError
        for a name the task does not have."""
        self._active = None if skill_name is None else self._task.index(skill_name)
        self._source = "planner"
        self._forget_evidence()

    def reset(self, start: str | None = None) -> None:
        """Start a new episode at ``start`` (default ``task.start``), following the graph; TaskError for a
        skill the task does not have."""
        self._active = self._task.index(self._task.start if start is None else start)
        self._source = "tracker"
        self._forget_evidence()
