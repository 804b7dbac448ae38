"""An evaluated episode as SkillProgress / SkillEvent in MCAP, read back with the mcap reader alone."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from skillformer_core.errors import DatasetError
from skillformer_core.estimator.online import EpisodeRun, EventRecord
from skillformer_core.evaluation.prediction_mcap import write_prediction_mcap
from skillformer_core.tasks import builtin_task

T0 = 1_700_000_000_000_000_000
LAMP = builtin_task("lamp_replacement")


def _run(ticks: int = 6) -> tuple[EpisodeRun, np.ndarray]:
    members = T0 + np.arange(ticks, dtype=np.int64)[:, None] * 40_000_000 + np.array([0, 3_000_000, 5_000_000])
    progress = np.linspace(0.0, 1.0, ticks * LAMP.num_skills, dtype=np.float32).reshape(ticks, LAMP.num_skills)
    event = EventRecord(skill="reach bulb", skill_index=0, outcome=1, progress=0.97, threshold=0.95, tick=3,
                        stamp_ns=int(members[3].max()), source="tracker", next_skill="grasp bulb", retained_tick=3,
                        window_start_ns=int(members[1].min()), window_end_ns=int(members[3].max()), memory_slot=0,
                        memory_size=1)
    run = EpisodeRun(episode="lamp_7", progress=progress, active=np.array([0, 0, 0, 0, 1, 1]),
                     memory_size=np.array([0, 0, 0, 1, 1, 1]), latency_ms=np.full(ticks, 2.5),
                     tick_stamps_ns=members.max(axis=1), events=(event,))
    return run, members


def _read(path: Path) -> tuple[dict, list]:
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    with open(path, "rb") as fh:
        reader = make_reader(fh, decoder_factories=[DecoderFactory()])
        summary = reader.get_summary()
        header = reader.get_header()
        messages = [(channel.topic, message.log_time, msg) for _s, channel, message, msg in reader.iter_decoded_messages()]
    schemas = {s.name: (s.encoding, s.data.decode()) for s in summary.schemas.values()}
    return {"profile": header.profile, "schemas": schemas}, messages


def test_progress_and_events_on_the_sensor_clock(tmp_path: Path) -> None:
    run, members = _run()
    path = write_prediction_mcap(tmp_path / "beside" / "lamp_7.skillformer.mcap", run, LAMP, members,
                                 memory_capacity=1)
    info, messages = _read(path)
    assert info["profile"] == "ros2"
    encoding, definition = info["schemas"]["skillformer_msgs/msg/SkillProgress"]
    assert encoding == "ros2msg" and "MSG: std_msgs/Header" in definition  # self-contained schema
    progress = [(t, m) for topic, t, m in messages if topic == "/skill_progress"]
    events = [(t, m) for topic, t, m in messages if topic == "/skill_events"]
    assert len(progress) == 6 and len(events) == 1
    for tick, (log_time, msg) in enumerate(progress):
        stamp = int(members[tick].max())
        assert log_time == stamp == msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
        assert msg.tick == tick and msg.task == "lamp_replacement" and list(msg.skill_names) == list(LAMP.skill_names)
        assert np.array_equal(np.asarray(msg.progress, dtype=np.float32), run.progress[tick])
        assert list(msg.progress_types) == [0, 0, 0, 1, 1]
        assert list(msg.event_thresholds) == pytest.approx(list(LAMP.thresholds()))  # the task file's
        assert msg.active_skill_index == run.active[tick] and msg.active_skill == LAMP.skill_names[run.active[tick]]
        assert (msg.active_source, msg.memory_size, msg.memory_capacity) == (0, run.memory_size[tick], 1)
        assert msg.latency_ms == pytest.approx(2.5) and msg.sync_spread_ms == pytest.approx(5.0)
    log_time, event = events[0]
    assert log_time == int(members[3].max())  # the detecting tick
    assert (event.skill, event.skill_index, event.outcome, event.tick, event.next_skill, event.trigger) == (
        "reach bulb", 0, 1, 3, "grasp bulb", "threshold")
    assert event.progress == pytest.approx(0.97) and event.memory_slot == 0 and event.memory_size == 1
    start = event.window_start.sec * 1_000_000_000 + event.window_start.nanosec
    assert start == int(members[1].min()) and event.header.stamp == event.window_end


def test_oracle_runs_say_the_active_skill_came_from_outside(tmp_path: Path) -> None:
    run, members = _run()
    path = write_prediction_mcap(tmp_path / "o.mcap", run, LAMP, members, active_source="oracle")
    _, messages = _read(path)
    assert {m.active_source for topic, _, m in messages if topic == "/skill_progress"} == {1}
    with pytest.raises(DatasetError, match=r"lamp_7: member stamps of shape \(5, 3\), expected \(6, 3\)"):
        write_prediction_mcap(tmp_path / "x.mcap", run, LAMP, members[:5])
    assert not (tmp_path / "x.mcap").exists()
