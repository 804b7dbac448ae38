"""skillformer-planner-example: receives SkillProgress / SkillEvent from another process, prints JSON lines."""

from __future__ import annotations

import json
import subprocess
import sys
import time

import pytest

rclpy = pytest.importorskip("rclpy")

from rclpy.node import Node  # noqa: E402

from skillformer_msgs.msg import SkillEvent, SkillProgress  # noqa: E402
from skillformer_ros.planner_example import (  # noqa: E402
    event_to_dict,
    format_event,
    format_progress,
    progress_bar,
    progress_to_dict,
)
from skillformer_ros.qos import event_qos, output_qos  # noqa: E402

pytestmark = pytest.mark.ros


def _progress(tick: int) -> SkillProgress:
    msg = SkillProgress(task="lamp_replacement", tick=tick, skill_names=["reach bulb", "grasp bulb"],
                        progress=[0.5, -0.25], event_thresholds=[0.95, 0.25], active_skill="reach bulb",
                        active_skill_index=0, memory_size=1, memory_capacity=2, latency_ms=4.5)
    msg.header.stamp.sec, msg.header.stamp.nanosec = 10 + tick, 7
    return msg


def _event() -> SkillEvent:
    msg = SkillEvent(task="lamp_replacement", skill="reach bulb", skill_index=0, outcome=1, progress=0.97,
                     threshold=0.95, tick=5, memory_slot=0, memory_size=1, next_skill="grasp bulb")
    msg.window_start.sec, msg.window_end.sec = 3, 4
    return msg


def test_message_dicts_and_lines() -> None:
    d = progress_to_dict(_progress(3))
    assert d == {
        "type": "progress", "stamp_ns": 13_000_000_007, "task": "lamp_replacement", "tick": 3,
        "active_skill": "reach bulb", "active_skill_index": 0, "active_source": "tracker",
        "skills": ["reach bulb", "grasp bulb"], "progress": [0.5, -0.25], "event_thresholds": [0.95, 0.25],
        "memory_size": 1, "memory_capacity": 2, "latency_ms": 4.5, "sync_spread_ms": 0.0,
    }
    line = format_progress(d)
    assert line.startswith("tick     3  reach bulb") and ">reach bulb" in line and "-0.25" in line
    e = event_to_dict(_event())
    assert (e["outcome"], e["window_start_ns"], e["next_skill"]) == ("success", 3_000_000_000, "grasp bulb")
    assert "reach bulb success" in format_event(e) and "-> grasp bulb" in format_event(e)
    assert e["trigger"] == "threshold" and "(|p| >= 0.95)" in format_event(e)  # unset field: the paper's rule
    recovered = _event()
    recovered.progress, recovered.trigger = 0.88, SkillEvent.TRIGGER_SUCCESSOR
    r = event_to_dict(recovered)
    assert r["trigger"] == "successor" and "(recovered: grasp bulb under way)" in format_event(r)
    recovered.trigger = SkillEvent.TRIGGER_PLATEAU
    assert "(recovered: progress stalled)" in format_event(event_to_dict(recovered))
    recovered.trigger, recovered.outcome = SkillEvent.TRIGGER_REVISION, -1
    revised = event_to_dict(recovered)
    assert revised["outcome"] == "failure" and "(revised: the outcome read the other way)" in format_event(revised)
    assert progress_bar(0.0, 4) == "    " and progress_bar(1.0, 4) == "████"
    assert progress_bar(-0.5, 4) == "██  "  # the bar shows |progress|
    assert progress_bar(0.5 + 1 / 16, 2) == "█▏"  # eighth-cell resolution


def test_planner_receives_from_a_publisher_in_another_process() -> None:
    rclpy.init()
    node = Node("planner_example_test_publisher")
    progress_pub = node.create_publisher(SkillProgress, "/test_planner/progress", output_qos())
    events_pub = node.create_publisher(SkillEvent, "/test_planner/events", event_qos())
    proc = subprocess.Popen(
        [sys.executable, "-m", "skillformer_ros.planner_example", "--json", "--count", "3", "--timeout", "20",
         "--progress-topic", "/test_planner/progress", "--events-topic", "/test_planner/events"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 15
        while (progress_pub.get_subscription_count() < 1 or events_pub.get_subscription_count() < 1) \
                and time.monotonic() < deadline:
            time.sleep(0.02)
        # The publisher side matches first; give the subscriber side time to match as well, or the
        # event is recovered only ~150 ms later, after the planner already exited on --count.
        time.sleep(0.3)
        events_pub.publish(_event())
        tick = 0
        while proc.poll() is None and time.monotonic() < deadline:
            progress_pub.publish(_progress(tick))
            tick += 1
            time.sleep(0.05)
        out, err = proc.communicate(timeout=10)
    finally:
        if proc.poll() is None:
            proc.kill()
        node.destroy_node()
        rclpy.try_shutdown()
    assert proc.returncode == 0, err
    records = [json.loads(line) for line in out.splitlines()]
    progress = [r for r in records if r["type"] == "progress"]
    events = [r for r in records if r["type"] == "event"]
    assert len(progress) == 3  # --count 3
    ticks = [r["tick"] for r in progress]
    assert ticks == list(range(ticks[0], ticks[0] + 3))
    assert progress[0]["progress"] == [0.5, -0.25] and progress[0]["skills"] == ["reach bulb", "grasp bulb"]
    assert len(events) == 1 and events[0]["skill"] == "reach bulb" and events[0]["outcome"] == "success"


def test_planner_exit_status_is_1_when_nothing_arrives() -> None:
    result = subprocess.run(
        [sys.executable, "-m", "skillformer_ros.planner_example", "--json", "--timeout", "0.5",
         "--progress-topic", "/test_planner/silent"], capture_output=True, text=True, timeout=20)
    assert result.returncode == 1 and result.stdout == ""
