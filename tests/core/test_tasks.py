"""Task definitions: the shipped skill graphs and validation of user task files."""

from __future__ import annotations

import pytest

from skillformer_core.errors import TaskError
from skillformer_core.tasks import ProgressType, builtin_task, builtin_task_names, load_task, task_from_dict


def test_shipped_tasks_match_the_paper() -> None:
    assert builtin_task_names() == ["blind_cube_search", "bottle_capping", "lamp_replacement"]
    lamp = builtin_task("lamp_replacement")
    assert lamp.skill_names == ("reach bulb", "grasp bulb", "reach lamp socket", "align bulb", "twist bulb")
    assert [s.progress_type for s in lamp.skills][-2:] == [ProgressType.DISCRETE, ProgressType.DISCRETE]
    assert lamp.memory_slots == 1
    assert lamp.thresholds() == (0.95, 0.95, 0.95, 0.25, 0.25)
    bottle = builtin_task("bottle_capping")
    assert bottle.skill_names[-1] == "slide cap" and bottle.memory_slots == 1
    blind = builtin_task("blind_cube_search")
    assert blind.memory_slots == 3 and blind.num_skills == 10
    inspect = blind.skill("inspect box 2")
    assert inspect.progress_type is ProgressType.CONDITIONAL
    assert inspect.successor(+1) == "reach puzzle box" and inspect.successor(-1) == "withdraw box 2"
    assert blind.skill("reach box 1").successor(1) == "inspect box 1"
    assert blind.skill("insert cube").successor(1) is None


def test_unknown_skill_names_the_task_and_vocabulary() -> None:
    with pytest.raises(TaskError, match=r"lamp_replacement.*no skill 'twist cap'.*reach bulb"):
        builtin_task("lamp_replacement").index("twist cap")


@pytest.mark.parametrize(
    "mutate, message",
    [
        (lambda d: d["skills"].append(dict(d["skills"][0])), "listed twice"),
        (lambda d: d["skills"][0].update(next="fly"), "unknown skill 'fly'"),
        (lambda d: d["skills"][0].update(progress_type="smooth"), "progress_type 'smooth'"),
        (lambda d: d["skills"][0].update(event_threshold=1.5), "event_threshold"),
        (lambda d: d.update(memory_slots=-1), "memory_slots"),
        (lambda d: d.update(start="nowhere"), "start skill 'nowhere'"),
        (lambda d: d.update(colour="red"), "unknown task field"),
        (lambda d: d["skills"][1].update(on_success="a"), "cannot have on_success"),
        (lambda d: d.update(successor_evidence=0.0), "successor_evidence must be a number in"),
        (lambda d: d.update(successor_evidence="high"), "successor_evidence must be a number in"),
        (lambda d: d.update(successor_evidence=0.7, successor_ticks=0), "successor_ticks must be an integer >= 1"),
        (lambda d: d.update(successor_ticks=2.5), "successor_ticks must be an integer >= 1"),
    ],
)
def test_invalid_task_definitions(mutate, message) -> None:
    data = {
        "name": "t",
        "memory_slots": 1,
        "skills": [
            {"name": "a", "progress_type": "continuous", "next": "b"},
            {"name": "b", "progress_type": "discrete"},
        ],
    }
    mutate(data)
    with pytest.raises(TaskError, match=message):
        task_from_dict(data, source="mytask.yaml")


def test_load_task_reports_the_file(tmp_path) -> None:
    path = tmp_path / "bad.yaml"
    path.write_text("name: [unclosed\n")
    with pytest.raises(TaskError, match="bad.yaml"):
        load_task(path)
    with pytest.raises(TaskError, match="missing.yaml"):
        load_task(tmp_path / "missing.yaml")


def test_round_trip_through_dict() -> None:
    blind = builtin_task("blind_cube_search")
    assert task_from_dict(blind.to_dict()) == blind


def test_successor_evidence_round_trips_and_defaults_off() -> None:
    blind = builtin_task("blind_cube_search")
    assert blind.successor_evidence is None and "successor_evidence" not in blind.to_dict()
    data = blind.to_dict() | {"successor_evidence": 0.7, "successor_ticks": 4}
    task = task_from_dict(data)
    assert (task.successor_evidence, task.successor_ticks) == (0.7, 4)
    assert task_from_dict(task.to_dict()) == task
    assert task_from_dict(blind.to_dict() | {"successor_evidence": 0.6}).successor_ticks == 5
