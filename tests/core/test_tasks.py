"""Task definitions: the shipped skill graphs and validation of user task files."""

from __future__ import annotations

import pytest
import yaml

from skillformer_core.errors import TaskError
from skillformer_core.tasks import ProgressType, builtin_task, builtin_task_names, load_task, task_from_dict


def test_shipped_tasks_match_the_paper() -> None:
    assert builtin_task_names() == ["blind_cube_search", "bottle_capping", "lamp_replacement"]
    lamp = builtin_task("lamp_replacement")
    assert lamp.skill_names == ("reach bulb", "grasp bulb", "reach lamp socket", "align bulb", "twist bulb")
    assert [s.progress_type for s in lamp.skills][-2:] == [ProgressType.DISCRETE, ProgressType.DISCRETE]
    assert lamp.memory_slots == 1
    assert lamp.thresholds() == (0.95, 0.95, 0.95, 0.25, 0.4)  # the paper's, but twist bulb (lamp's task file)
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
        (lambda d: d.update(plateau_level=1.2), "plateau_level must be a number in"),
        (lambda d: d.update(plateau_level=True), "plateau_level must be a number in"),
        (lambda d: d.update(plateau_level=0.8, plateau_ticks=1), "plateau_ticks must be an integer >= 2"),
        (lambda d: d.update(plateau_level=0.8, plateau_tolerance=-0.1), "plateau_tolerance must be a number in"),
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


def test_plateau_rule_round_trips_and_defaults_off() -> None:
    shipped = builtin_task("blind_cube_search")
    assert (shipped.plateau_level, shipped.plateau_ticks, shipped.plateau_tolerance) == (0.75, 6, 0.04)
    plain = {k: v for k, v in shipped.to_dict().items() if not k.startswith("plateau_")}
    blind = task_from_dict(plain)
    assert blind.plateau_level is None and "plateau_level" not in blind.to_dict()
    task = task_from_dict(blind.to_dict() | {"plateau_level": 0.8, "plateau_ticks": 7, "plateau_tolerance": 0.03})
    assert (task.plateau_level, task.plateau_ticks, task.plateau_tolerance) == (0.8, 7, 0.03)
    assert task_from_dict(task.to_dict()) == task
    defaults = task_from_dict(blind.to_dict() | {"plateau_level": 0.9})
    assert (defaults.plateau_ticks, defaults.plateau_tolerance) == (10, 0.02)


def test_entry_guard_round_trips_validates_and_defaults_off() -> None:
    lamp = builtin_task("bottle_capping")
    assert lamp.entry_guard_ticks is None and "entry_guard_ticks" not in lamp.to_dict()
    task = task_from_dict(lamp.to_dict() | {"entry_guard_ticks": 8})
    assert task.entry_guard_ticks == 8 and task.to_dict()["entry_guard_ticks"] == 8
    assert task_from_dict(task.to_dict()) == task
    assert task.graph_dict() == lamp.graph_dict()  # a tracker setting: models trained on lamp still fit
    for bad in (0, -1, 2.5, True, "8"):
        with pytest.raises(TaskError, match="entry_guard_ticks must be an integer >= 1 or null"):
            task_from_dict(lamp.to_dict() | {"entry_guard_ticks": bad})


def test_a_task_is_a_builtin_name_or_a_yaml_path(tmp_path, monkeypatch) -> None:
    from skillformer_core.tasks import resolve_task

    assert resolve_task("lamp_replacement") == builtin_task("lamp_replacement")
    data = {"name": "pour", "memory_slots": 0, "skills": [{"name": "pour water", "progress_type": "continuous"}]}
    path = tmp_path / "pour.yaml"
    path.write_text(yaml.safe_dump(data))
    assert resolve_task(str(path)).skill_names == ("pour water",)
    monkeypatch.chdir(tmp_path)
    assert resolve_task("pour.yaml").name == "pour"  # relative to the working directory
    (tmp_path / "lamp_replacement").write_text("not a task")
    assert resolve_task("lamp_replacement").name == "lamp_replacement"  # a built-in name wins
    with pytest.raises(TaskError, match=r"task file missing/pour\.yaml does not exist \(a task is a built-in name: "
                                        r"blind_cube_search, bottle_capping, lamp_replacement, or the path"):
        resolve_task("missing/pour.yaml")
    with pytest.raises(TaskError, match="task 'pouring' is neither a built-in task .* nor a task YAML file"):
        resolve_task("pouring")


def test_a_stored_builtin_graph_runs_with_the_shipped_tracker_settings() -> None:
    """A model trained before a shipped task file set its tracker's recovery runs with it, in every tool
    (the stored graph, the task's name, or no task given); a stored graph that differs stays as stored."""
    from dataclasses import replace

    from skillformer_core.tasks import TRACKER_FIELDS, checkpoint_task

    lamp = builtin_task("lamp_replacement")
    assert lamp.entry_guard_ticks is not None and lamp.plateau_level is not None
    old = {k: v for k, v in lamp.to_dict().items() if k not in TRACKER_FIELDS}  # as trained before them
    vocab = {lamp.name: lamp.skill_names}
    for requested in (None, "", "lamp_replacement"):
        assert checkpoint_task({"task": lamp.name, "task_spec": old}, vocab, requested) == lamp
    retuned = replace(lamp, plateau_level=0.9)
    assert checkpoint_task({"task_spec": retuned.to_dict()}, vocab) == lamp  # the shipped settings win
    changed = replace(lamp, skills=(replace(lamp.skills[0], event_threshold=0.9),) + lamp.skills[1:],
                      entry_guard_ticks=None, plateau_level=None)
    got = checkpoint_task({"task_spec": changed.to_dict()}, vocab)  # another graph: as stored
    assert got == task_from_dict(changed.to_dict()) and got.skills[0].event_threshold == 0.9
    assert got.entry_guard_ticks is None and got.plateau_level is None
    assert lamp.graph_dict() == task_from_dict(old).graph_dict() and "plateau_level" not in lamp.graph_dict()


def test_every_shipped_checkpoint_runs_with_its_shipped_task_file() -> None:
    """A shipped checkpoint whose stored graph drifted from its task file (an event threshold changed in
    the file only) would run with the stored graph and stored tracker settings, silently: the node, eval and
    the results table would not use what the file says."""
    import json
    from pathlib import Path

    from skillformer_core.tasks import checkpoint_task

    root = Path(__file__).resolve().parents[2] / "checkpoints"
    checked = 0
    for config in sorted(root.glob("*/config.json")):
        doc = json.loads(config.read_text())
        metadata = doc.get("metadata", {})
        name = metadata.get("task")
        if name not in builtin_task_names():
            continue
        got = checkpoint_task(metadata, doc.get("skill_vocabularies", {}), source=str(config))
        assert got == builtin_task(name), f"{config.parent.name}: its stored task graph is not {name}'s task file"
        checked += 1
    assert checked >= 20  # every shipped model of the three tasks


def test_checkpoint_task_uses_the_stored_graph_and_checks_a_given_one(tmp_path) -> None:
    from skillformer_core.tasks import checkpoint_task

    pour = task_from_dict({"name": "pour", "memory_slots": 1, "skills": [
        {"name": "grasp cup", "progress_type": "continuous", "next": "pour water"},
        {"name": "pour water", "progress_type": "discrete", "event_threshold": 0.4}]})
    metadata = {"task": "pour", "task_spec": pour.to_dict()}
    vocab = {"pour": ("grasp cup", "pour water")}
    assert checkpoint_task(metadata, vocab) == pour  # no YAML needed: the checkpoint carries it
    assert checkpoint_task(metadata, vocab, "pour") == pour and checkpoint_task(metadata, vocab, "") == pour
    # A pre-task_spec checkpoint of a built-in task still works; one of an unknown task names its tasks.
    lamp = builtin_task("lamp_replacement")
    assert checkpoint_task({"task": "lamp_replacement"}, {lamp.name: lamp.skill_names}) == lamp
    with pytest.raises(TaskError, match=r"ckpt does not record the task .* skill embeddings for: pour"):
        checkpoint_task({}, vocab, source="ckpt")
    with pytest.raises(TaskError, match=r"ckpt was not trained on task 'bottle_capping' \(skills .*\); it has skill "
                                        r"embeddings for pour: \['grasp cup', 'pour water'\]"):
        checkpoint_task(metadata, vocab, "bottle_capping", source="ckpt")
    swapped = tmp_path / "pour.yaml"
    swapped.write_text(yaml.safe_dump({"name": "pour", "memory_slots": 1, "skills": [
        {"name": "pour water", "progress_type": "discrete"}, {"name": "grasp cup", "progress_type": "continuous"}]}))
    with pytest.raises(TaskError, match=r"but ckpt was trained on \['grasp cup', 'pour water'\] \(the same skills in "
                                        r"another order\)"):
        checkpoint_task(metadata, vocab, str(swapped), source="ckpt")
    broken = {"task_spec": {"name": "pour", "memory_slots": 1, "skills": []}}
    with pytest.raises(TaskError, match="ckpt: the stored task graph is invalid"):
        checkpoint_task(broken, vocab, source="ckpt")
