"""Tests of the active-skill tracker over the task graphs."""

from __future__ import annotations

from dataclasses import replace

import pytest

from skillformer_core.errors import TaskError
from skillformer_core.tasks import builtin_task, task_from_dict
from skillformer_core.estimator.tracker import SkillTracker


def test_linear_graph_to_the_end() -> None:
    task = builtin_task("lamp_replacement")
    tracker = SkillTracker(task)
    assert tracker.active_name == "reach bulb" and tracker.source == "tracker"
    visited = [tracker.active_name]
    while not tracker.finished:
        tracker.on_event(tracker.active_index, +1)
        visited.append(tracker.active_name)
    assert visited == ["reach bulb", "grasp bulb", "reach lamp socket", "align bulb", "twist bulb", None]
    assert tracker.active_index is None


def test_outcome_sign_does_not_branch_non_conditional_skills() -> None:
    task = builtin_task("bottle_capping")
    tracker = SkillTracker(task)
    assert tracker.on_event(task.index("reach bottle cap"), -1) == task.index("grasp cap")


def test_conditional_branches_on_outcome() -> None:
    task = builtin_task("blind_cube_search")
    tracker = SkillTracker(task)
    tracker.on_event(task.index("reach box 1"), 1)
    assert tracker.active_name == "inspect box 1"
    tracker.on_event(tracker.active_index, -1)
    assert tracker.active_name == "withdraw box 1"
    tracker.on_event(tracker.active_index, 1)
    tracker.on_event(tracker.active_index, 1)
    assert tracker.active_name == "inspect box 2"
    tracker.on_event(tracker.active_index, 1)
    assert tracker.active_name == "reach puzzle box"
    # inspect box 3 has no failure branch: a failure ends the task.
    tracker.set_active("inspect box 3")
    assert tracker.on_event(task.index("inspect box 3"), -1) is None
    assert tracker.finished


def test_planner_override_then_tracking_resumes() -> None:
    task = builtin_task("lamp_replacement")
    tracker = SkillTracker(task)
    tracker.set_active("align bulb")
    assert tracker.active_name == "align bulb" and tracker.source == "planner"
    tracker.on_event(tracker.active_index, 1)
    assert tracker.active_name == "twist bulb" and tracker.source == "tracker"
    tracker.set_active(None)
    assert tracker.active_index is None and tracker.source == "planner"


def test_reset_returns_to_start_or_given_skill() -> None:
    task = builtin_task("lamp_replacement")
    tracker = SkillTracker(task)
    tracker.on_event(0, 1)
    tracker.set_active("twist bulb")
    tracker.reset()
    assert tracker.active_name == "reach bulb" and tracker.source == "tracker"
    tracker.reset("grasp bulb")
    assert tracker.active_index == task.index("grasp bulb")


def test_invalid_inputs_raise_task_error() -> None:
    tracker = SkillTracker(builtin_task("lamp_replacement"))
    with pytest.raises(TaskError, match="no skill 'fly'"):
        tracker.set_active("fly")
    with pytest.raises(TaskError, match="outside"):
        tracker.on_event(5, 1)
    with pytest.raises(TaskError, match="outcome"):
        tracker.on_event(0, 0)
    with pytest.raises(TaskError):
        tracker.reset("fly")


# ----------------------------------------------------------------------- successor evidence (recovery)


def _with_evidence(name: str, level: float = 0.6, ticks: int = 3):
    return replace(builtin_task(name), successor_evidence=level, successor_ticks=ticks)


def _progress(task, **values: float) -> list[float]:
    out = [0.0] * task.num_skills
    for name, value in values.items():
        out[task.index(name.replace("_", " "))] = value
    return out


def test_successor_evidence_is_off_by_default() -> None:
    task = replace(builtin_task("lamp_replacement"), successor_evidence=None)
    tracker = SkillTracker(task)
    for _ in range(10):
        assert tracker.successor_evidence(_progress(task, reach_bulb=0.9, grasp_bulb=1.0)) is None
    assert tracker.active_name == "reach bulb"
    assert task_from_dict({k: v for k, v in builtin_task("lamp_replacement").to_dict().items()
                           if k not in ("successor_evidence", "successor_ticks")}).successor_evidence is None


def test_shipped_tasks_successor_evidence() -> None:
    """No shipped task uses the successor recovery with the current models; it still works as set."""
    for name in ("lamp_replacement", "bottle_capping", "blind_cube_search"):
        assert builtin_task(name).successor_evidence is None
    task = _with_evidence("lamp_replacement", level=0.3, ticks=5)
    tracker = SkillTracker(task)
    assert tracker.successor_evidence(_progress(task, reach_bulb=0.9, grasp_bulb=0.29)) is None
    assert [tracker.successor_evidence(_progress(task, reach_bulb=0.9, grasp_bulb=0.3)) for _ in range(5)] == [
        None, None, None, None, (1, task.index("grasp bulb"))]


def test_continuous_successor_must_hold_the_level_for_the_streak() -> None:
    task = _with_evidence("lamp_replacement", level=0.6, ticks=3)
    tracker = SkillTracker(task)
    under_way = _progress(task, reach_bulb=0.88, grasp_bulb=0.65)
    assert tracker.successor_evidence(under_way) is None
    assert tracker.successor_evidence(under_way) is None
    # a tick below the level breaks the streak: three more are needed
    assert tracker.successor_evidence(_progress(task, reach_bulb=0.88, grasp_bulb=0.59)) is None
    assert [tracker.successor_evidence(under_way) for _ in range(3)] == [None, None, (1, task.index("grasp bulb"))]
    # only a successor counts: a later skill's progress is not evidence for the active one
    tracker.on_event(tracker.active_index, 1)
    assert tracker.active_name == "grasp bulb"
    for _ in range(5):
        assert tracker.successor_evidence(_progress(task, twist_bulb=1.0, align_bulb=1.0)) is None


def test_discrete_successor_needs_its_own_threshold() -> None:
    task = _with_evidence("lamp_replacement", level=0.5, ticks=1)
    tracker = SkillTracker(task)
    tracker.set_active("reach lamp socket")  # its successor, align bulb, is discrete (tau 0.25)
    assert tracker.successor_evidence(_progress(task, align_bulb=0.2)) is None
    assert tracker.successor_evidence(_progress(task, align_bulb=0.3)) == (1, task.index("align bulb"))


def test_conditional_active_skill_takes_the_branch_that_shows_evidence() -> None:
    task = _with_evidence("blind_cube_search", level=0.6, ticks=2)
    tracker = SkillTracker(task)
    tracker.set_active("inspect box 1")
    failed = _progress(task, withdraw_box_1=0.7, reach_puzzle_box=0.1)
    assert tracker.successor_evidence(failed) is None
    assert tracker.successor_evidence(failed) == (-1, task.index("withdraw box 1"))
    tracker.set_active("inspect box 2")  # the planner's word restarts the count
    found = _progress(task, withdraw_box_2=0.65, reach_puzzle_box=0.9)  # both under way: the stronger wins
    assert tracker.successor_evidence(found) is None
    assert tracker.successor_evidence(found) == (1, task.index("reach puzzle box"))
    # the winning branch switching mid-streak restarts it
    tracker.set_active("inspect box 1")
    assert tracker.successor_evidence(found) is None
    assert tracker.successor_evidence(failed) is None
    assert tracker.successor_evidence(failed) == (-1, task.index("withdraw box 1"))


def test_conditional_successor_counts_in_either_sign() -> None:
    task = _with_evidence("blind_cube_search", level=0.6, ticks=1)
    tracker = SkillTracker(task)  # reach box 1 -> inspect box 1 (conditional, tau 0.25)
    assert tracker.successor_evidence(_progress(task, inspect_box_1=-0.2)) is None
    assert tracker.successor_evidence(_progress(task, inspect_box_1=-0.3)) == (1, task.index("inspect box 1"))


def test_no_evidence_without_an_active_skill_or_a_successor() -> None:
    task = _with_evidence("lamp_replacement", level=0.5, ticks=1)
    tracker = SkillTracker(task)
    tracker.set_active("twist bulb")  # the last skill: nothing follows it
    assert tracker.successor_evidence(_progress(task, reach_bulb=1.0)) is None
    tracker.set_active(None)
    assert tracker.successor_evidence(_progress(task, reach_bulb=1.0)) is None
    with pytest.raises(TaskError, match="4 values, expected 5"):
        SkillTracker(task).successor_evidence([0.0] * 4)


# ----------------------------------------------------------------------- plateau (a stalled continuous skill)


def _with_plateau(name: str = "lamp_replacement", level: float = 0.8, ticks: int = 4, band: float = 0.02):
    return replace(builtin_task(name), plateau_level=level, plateau_ticks=ticks, plateau_tolerance=band)


def test_plateau_is_off_by_default() -> None:
    tracker = SkillTracker(replace(builtin_task("blind_cube_search"), plateau_level=None))
    assert [tracker.plateau(0.9) for _ in range(50)] == [False] * 50


def test_a_flat_run_high_up_ends_a_continuous_skill() -> None:
    tracker = SkillTracker(_with_plateau(ticks=4, band=0.02))
    # rising: never a plateau, however high
    assert not any(tracker.plateau(v) for v in (0.5, 0.6, 0.7, 0.8, 0.84, 0.88))
    # flat within the band for 4 ticks: the 4th fires
    assert [tracker.plateau(v) for v in (0.92, 0.93, 0.92, 0.93)] == [False, False, False, True]


def test_a_plateau_needs_the_level_and_the_band() -> None:
    tracker = SkillTracker(_with_plateau(level=0.8, ticks=3, band=0.02))
    assert not any(tracker.plateau(v) for v in [0.75] * 10)  # flat, but below the level
    assert not any(tracker.plateau(v) for v in (0.85, 0.85, 0.79, 0.85, 0.85))  # a dip restarts the count
    assert tracker.plateau(0.85)  # three at 0.85 since the dip
    tracker.on_event(tracker.active_index, 1)  # grasp bulb: the history restarts with the skill
    assert [tracker.plateau(v) for v in (0.85, 0.90, 0.95, 0.95)] == [False, False, False, False]
    assert tracker.plateau(0.95)


def test_only_continuous_skills_plateau() -> None:
    tracker = SkillTracker(_with_plateau(ticks=2))
    tracker.set_active("twist bulb")  # discrete
    assert not any(tracker.plateau(0.9) for _ in range(10))
    tracker.set_active(None)
    assert not tracker.plateau(0.9)


def test_shipped_tasks_plateau_rule() -> None:
    """Blind search has the plateau rule at (0.75, 6 ticks, 0.04), lamp at (0.75, 10 ticks, 0.04); bottle none."""
    assert builtin_task("bottle_capping").plateau_level is None
    assert SkillTracker(builtin_task("bottle_capping")).plateau(0.9) is False
    for name, ticks in (("lamp_replacement", 10), ("blind_cube_search", 6)):
        task = builtin_task(name)
        assert (task.plateau_level, task.plateau_ticks, task.plateau_tolerance) == (0.75, ticks, 0.04)
        tracker = SkillTracker(task)  # the first skill is continuous
        values = [0.80 + 0.01 * min(i, 3) for i in range(ticks)]
        assert [tracker.plateau(v) for v in values] == [False] * (ticks - 1) + [True]


# ----------------------------------------------------------------------- entry guard (a spike on entering a skill)


def _with_guard(name: str = "lamp_replacement", ticks: int | None = 3):
    return replace(builtin_task(name), entry_guard_ticks=ticks)


def test_entry_guard_is_off_by_default() -> None:
    task = _with_guard(ticks=None)
    tracker = SkillTracker(task)
    tracker.set_active("align bulb")  # discrete, tau 0.25
    assert all(tracker.threshold_allowed(0.9) for _ in range(5))
    assert builtin_task("lamp_replacement").entry_guard_ticks == 10  # lamp ships the guard
    assert builtin_task("bottle_capping").entry_guard_ticks is None
    assert builtin_task("blind_cube_search").entry_guard_ticks == 10  # and blind search (its inspections)


def test_a_discrete_event_entered_above_its_threshold_waits_for_a_crossing() -> None:
    tracker = SkillTracker(_with_guard(ticks=10))
    tracker.set_active("align bulb")
    # above 0.25 from the first tick: the spike of a skill entered at a boundary, not its end
    assert [tracker.threshold_allowed(v) for v in (0.6, 0.4, 0.3)] == [False, False, False]
    assert tracker.threshold_allowed(0.1)  # below: from now on the paper's rule applies
    assert all(tracker.threshold_allowed(v) for v in (0.3, 0.9))
    # a new skill starts a new guard
    tracker.on_event(tracker.active_index, 1)  # -> twist bulb (discrete)
    assert not tracker.threshold_allowed(0.5)
    assert tracker.threshold_allowed(-0.1)  # |progress| counts


def test_a_prediction_that_never_falls_back_cannot_stall_the_tracker() -> None:
    tracker = SkillTracker(_with_guard(ticks=3))
    tracker.set_active("twist bulb")
    assert [tracker.threshold_allowed(0.5) for _ in range(5)] == [False, False, False, True, True]
    tracker.set_active("twist bulb")  # the planner's word restarts the count
    assert not tracker.threshold_allowed(0.5)


def test_the_entry_guard_leaves_continuous_skills_and_no_skill_alone() -> None:
    tracker = SkillTracker(_with_guard(ticks=5))  # starts at reach bulb (continuous)
    assert tracker.threshold_allowed(0.99)
    blind = SkillTracker(_with_guard("blind_cube_search", ticks=5))
    blind.on_event(0, 1)  # -> inspect box 1 (conditional): guarded in either sign
    assert [blind.threshold_allowed(v) for v in (-0.8, -0.8)] == [False, False]
    assert blind.threshold_allowed(-0.1)
    tracker.set_active(None)
    assert tracker.threshold_allowed(0.9)


# ----------------------------------------------------------------------- outcome revision (a wrong branch)


def _blind(level: float | None = 0.9, ticks: int = 3):
    return replace(builtin_task("blind_cube_search"), revision_level=level, revision_ticks=ticks)


def test_revision_is_off_by_default() -> None:
    task = _blind(level=None)
    tracker = SkillTracker(task)
    tracker.set_active("inspect box 2")
    tracker.on_event(task.index("inspect box 2"), -1)
    assert tracker.revisable is None
    assert all(tracker.revision(_progress(task, inspect_box_2=1.0)) is None for _ in range(20))


def test_a_contradicted_failure_takes_the_success_branch() -> None:
    task = _blind(level=0.9, ticks=3)
    tracker = SkillTracker(task)
    tracker.set_active("inspect box 2")
    assert tracker.on_event(task.index("inspect box 2"), -1) == task.index("withdraw box 2")
    assert tracker.revisable == task.index("inspect box 2")
    # The failure it took, or a weak contrary reading, never revises; a dip restarts the count.
    for value in (-1.0, -0.3, 0.5, 0.89, 0.95, 0.95, 0.2, 0.95, 0.95):
        assert tracker.revision(_progress(task, inspect_box_2=value)) is None
    assert tracker.revision(_progress(task, inspect_box_2=0.97)) == (task.index("inspect box 2"), 1)
    assert tracker.on_revision() == task.index("reach puzzle box")
    assert tracker.active_name == "reach puzzle box" and tracker.revisable is None  # not revised twice
    assert tracker.revision(_progress(task, inspect_box_2=-1.0)) is None


def test_a_contradicted_success_takes_the_failure_branch() -> None:
    task = _blind(level=0.8, ticks=2)
    tracker = SkillTracker(task)
    tracker.set_active("inspect box 1")
    tracker.on_event(task.index("inspect box 1"), 1)  # -> reach puzzle box
    assert [tracker.revision(_progress(task, inspect_box_1=-0.85)) for _ in range(2)] == \
        [None, (task.index("inspect box 1"), -1)]
    assert tracker.on_revision() == task.index("withdraw box 1")


def test_revision_watches_only_the_skill_after_the_event() -> None:
    task = _blind(level=0.9, ticks=2)
    tracker = SkillTracker(task)
    tracker.set_active("inspect box 1")
    tracker.on_event(task.index("inspect box 1"), -1)  # -> withdraw box 1
    tracker.on_event(task.index("withdraw box 1"), 1)  # the next event closes the window
    assert tracker.revisable is None
    assert all(tracker.revision(_progress(task, inspect_box_1=1.0)) is None for _ in range(5))
    # A planner's word, a reset, or a non-conditional event never arm it; neither does a conditional
    # skill whose other outcome leads nowhere (inspect box 3 has no failure branch).
    tracker.set_active("inspect box 3")
    tracker.on_event(task.index("inspect box 3"), 1)
    assert tracker.active_name == "reach puzzle box" and tracker.revisable is None
    tracker.set_active("inspect box 2")
    tracker.on_event(task.index("inspect box 2"), 1)
    assert tracker.revisable is not None
    tracker.set_active("reach box 3")
    assert tracker.revisable is None
    with pytest.raises(TaskError, match="no conditional outcome is open to revision"):
        tracker.on_revision()


def test_revision_window_ends_the_watch_that_many_ticks_after_the_event() -> None:
    task = replace(_blind(level=0.9, ticks=2), revision_window=4)
    tracker = SkillTracker(task)
    tracker.set_active("inspect box 2")
    tracker.on_event(task.index("inspect box 2"), -1)  # -> withdraw box 2
    # Contrary evidence on ticks 3 and 4 after the event: revised on the 4th, inside the window.
    assert [tracker.revision(_progress(task, inspect_box_2=v)) for v in (0.0, 0.0, 0.95, 0.95)] == \
        [None, None, None, (task.index("inspect box 2"), 1)]
    tracker.set_active("inspect box 2")
    tracker.on_event(task.index("inspect box 2"), -1)
    # The same evidence from the 4th tick on: the watch has closed on the 5th call, never revised.
    assert [tracker.revision(_progress(task, inspect_box_2=v)) for v in (0.0, 0.0, 0.0, 0.95, 0.95, 0.95)] == \
        [None] * 6
    assert tracker.revisable is None and tracker.active_name == "withdraw box 2"
    # Without a window the same sequence revises (the rule as it was).
    tracker = SkillTracker(_blind(level=0.9, ticks=2))
    tracker.set_active("inspect box 2")
    tracker.on_event(task.index("inspect box 2"), -1)
    assert [tracker.revision(_progress(task, inspect_box_2=v)) for v in (0.0, 0.0, 0.0, 0.95, 0.95)][-1] == \
        (task.index("inspect box 2"), 1)


def test_revision_settings_are_validated_and_round_trip() -> None:
    data = builtin_task("blind_cube_search").to_dict()
    for bad in ({"revision_level": 0.0}, {"revision_level": 1.5}, {"revision_level": "high"},
                {"revision_level": 0.9, "revision_ticks": 0}, {"revision_level": 0.9, "revision_ticks": True},
                {"revision_window": 0}, {"revision_window": 2.5}, {"revision_window": False}):
        with pytest.raises(TaskError, match="revision_"):
            task_from_dict({**data, **bad})
    task = task_from_dict({**data, "revision_level": 0.8, "revision_ticks": 4, "revision_window": 30})
    assert task_from_dict(task.to_dict()) == task
    assert (task.revision_level, task.revision_ticks, task.revision_window) == (0.8, 4, 30)
    assert task.graph_dict() == builtin_task("blind_cube_search").graph_dict()  # a tracker setting only


def test_shipped_tasks_revision_rule() -> None:
    """Blind search revises an inspection's outcome at (0.9, 5 ticks); lamp and bottle have no conditional skill."""
    blind = builtin_task("blind_cube_search")
    assert (blind.revision_level, blind.revision_ticks) == (0.9, 5)
    for name in ("lamp_replacement", "bottle_capping"):
        assert builtin_task(name).revision_level is None


def _confirming(level: float | None = 0.8, ticks: int = 5):
    return replace(builtin_task("blind_cube_search"), confirm_level=level, confirm_ticks=ticks)


def test_confirmation_is_off_by_default() -> None:
    task = _confirming(level=None)
    tracker = SkillTracker(task)
    assert not any(tracker.holds(i) for i in range(task.num_skills))
    with pytest.raises(TaskError, match="not an active skill whose event waits"):
        tracker.hold(task.index("reach box 1"), 1)
    with pytest.raises(TaskError, match="no event is waiting for a confirmation"):
        tracker.confirmation(0.9)


def test_a_held_event_moves_on_once_its_progress_confirms_it() -> None:
    task = _confirming(level=0.8, ticks=5)
    tracker = SkillTracker(task)
    inspect = task.index("inspect box 1")
    assert not tracker.holds(task.index("reach box 1")) and tracker.holds(inspect)  # continuous skills never wait
    tracker.set_active("inspect box 1")
    tracker.hold(inspect, -1)
    assert tracker.held == (inspect, -1) and tracker.active_name == "inspect box 1"
    # Below the level (either sign) it stays; at the level the sign of the progress is the outcome.
    assert [tracker.confirmation(v) for v in (-0.3, -0.79, 0.5)] == [None, None, None]
    assert tracker.confirmation(-0.85) == -1
    assert tracker.on_event(inspect, -1) == task.index("withdraw box 1") and tracker.held is None
    # Read the other way at the level: the other outcome (the caller replaces the retained window).
    tracker.set_active("inspect box 1")
    tracker.hold(inspect, -1)
    assert tracker.confirmation(0.9) == 1
    # A discrete skill ends one way only: confirmed by a positive reading, never by a negative one.
    lamp = replace(builtin_task("lamp_replacement"), confirm_level=0.8, confirm_ticks=3)
    tracker = SkillTracker(lamp)
    tracker.set_active("twist bulb")
    tracker.hold(lamp.index("twist bulb"), 1)
    assert [tracker.confirmation(v) for v in (-0.9, 0.5, 0.85)] == [None, None, 1]


def test_a_held_event_that_is_never_confirmed_moves_on_after_confirm_ticks() -> None:
    task = _confirming(level=0.8, ticks=3)
    tracker = SkillTracker(task)
    tracker.set_active("inspect box 2")
    tracker.hold(task.index("inspect box 2"), 1)
    assert [tracker.confirmation(0.4) for _ in range(3)] == [None, None, 1]  # the held outcome, 3 ticks on
    # A planner's word or a reset drops what is held.
    tracker.hold(task.index("inspect box 2"), 1)
    tracker.set_active("reach box 3")
    assert tracker.held is None
    tracker.set_active("inspect box 3")
    tracker.hold(task.index("inspect box 3"), 1)
    tracker.reset()
    assert tracker.held is None and tracker.active_name == "reach box 1"
    with pytest.raises(TaskError, match="outcome must be \\+1 or -1"):
        tracker.set_active("inspect box 3")
        tracker.hold(task.index("inspect box 3"), 0)
    with pytest.raises(TaskError, match="not an active skill"):
        tracker.hold(task.index("inspect box 1"), 1)  # not the active skill


def test_confirmation_settings_are_validated_and_round_trip() -> None:
    data = builtin_task("blind_cube_search").to_dict()
    for bad in ({"confirm_level": 0.0}, {"confirm_level": 1.2}, {"confirm_level": "high"},
                {"confirm_level": 0.8, "confirm_ticks": 0}, {"confirm_level": 0.8, "confirm_ticks": 2.5}):
        with pytest.raises(TaskError, match="confirm_"):
            task_from_dict({**data, **bad})
    task = task_from_dict({**data, "confirm_level": 0.7, "confirm_ticks": 8})
    assert task_from_dict(task.to_dict()) == task
    assert (task.confirm_level, task.confirm_ticks) == (0.7, 8)
    assert task.graph_dict() == builtin_task("blind_cube_search").graph_dict()  # a tracker setting only


def test_shipped_tasks_confirmation() -> None:
    """Blind search and bottle announce a discrete or conditional event at |progress| 0.8 (or 5 ticks after
    its window was retained); lamp announces every event at its threshold, the paper's rule."""
    for name in ("blind_cube_search", "bottle_capping"):
        task = builtin_task(name)
        assert (task.confirm_level, task.confirm_ticks) == (0.8, 5), name
    assert builtin_task("lamp_replacement").confirm_level is None
