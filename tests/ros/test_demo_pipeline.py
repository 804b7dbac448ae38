"""The shipped pipeline end to end, as `make demo` runs it: a sample recording played through
skillformer-sync and skillformer-infer (real processes, the shipped lamp checkpoint) reaches the example
planner as progress for every skill at every tick, and as one success event per skill, in the skill
graph's order, close to the annotated end of each skill.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

pytest.importorskip("rclpy")

from skillformer_core.recordings.annotations import load_annotation  # noqa: E402
from skillformer_core.tasks import builtin_task  # noqa: E402

pytestmark = [pytest.mark.ros, pytest.mark.slow]

ROOT = Path(__file__).resolve().parents[2]
BAG = ROOT / "bags" / "lamp_replacement_0000"
CHECKPOINT = ROOT / "checkpoints" / "cpu_lamp_replacement"
NS = 1_000_000_000


def test_sample_recording_through_the_nodes_reaches_the_planner(tmp_path) -> None:
    from skillformer_ros.demo import demo_launch_spec
    from skillformer_ros.launch import Launcher

    summary_path = tmp_path / "planner.json"
    spec = demo_launch_spec(BAG, CHECKPOINT, "lamp_replacement", summary_path)
    assert Launcher(spec).run() == 0
    summary = json.loads(summary_path.read_text())
    task = builtin_task("lamp_replacement")
    assert summary["skills"] == list(task.skill_names)
    # The bag gives 170 synchronized sets (offline export): (almost) every one reached the planner.
    assert summary["progress_messages"] >= 150

    events = summary["events"]
    assert [e["skill"] for e in events] == list(task.skill_names)  # once each, in graph order
    assert all(e["outcome"] == "success" for e in events)
    assert [e["next_skill"] for e in events] == list(task.skill_names[1:]) + [""]
    # The shipped task's tracker: the paper's rule, and its recoveries (a successor under way, a plateau)
    assert {e["trigger"] for e in events} <= {"threshold", "successor", "plateau", "revision"}
    assert any(e["trigger"] == "threshold" for e in events)
    annotation = load_annotation(BAG, task)
    for event, inst in zip(events, annotation.skills):
        # Each event is retained within 2.5 s of the annotated end, and at most 0.2 s (5 ticks) before the
        # skill's annotated start: the shipped lamp model's discrete "align bulb" already predicts 0.26-0.48
        # while "reach lamp socket" ends, so on this bag it fires 2 ticks before its annotated start (early
        # discrete events are what the results table's active-skill agreement measures; docs/results_notes.md).
        assert inst.start_ns - int(0.2 * NS) <= event["window_end_ns"] <= inst.end_ns + int(2.5 * NS), (event, inst)
        assert event["memory_size"] == 1  # K = 1 for lamp replacement
