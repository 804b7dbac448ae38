"""Playback planning without ROS: options, topic selection/remap, the absolute timetable, bag reading."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from skillformer_core.bag import BagWriter, encode_image_cdr
from skillformer_core.errors import BagError, ConfigError
from skillformer_core.recordings.playback import (
    LatenessStats,
    PlaybackOptions,
    PlaybackReport,
    PlaybackSchedule,
    RawBagReader,
    check_topic_name,
    parse_remap,
)

MS = 1_000_000
S = 1_000_000_000


# -- options ----------------------------------------------------------------------------------------


def test_parse_remap() -> None:
    assert parse_remap("/a/b:=/c") == ("/a/b", "/c")
    for bad in ("/a:/b", "/a:=/b:=/c", "a:=/b", "/a:=", "/a b:=/c"):
        with pytest.raises(ConfigError):
            parse_remap(bad)


def test_check_topic_name() -> None:
    assert check_topic_name("/camera/camera/color/image_raw", "t") == "/camera/camera/color/image_raw"
    for bad in ("camera", "/", "/a/", "/a//b", "/1abc", "/a b", "/a__b", 3):
        with pytest.raises(ConfigError, match="topics entry"):
            check_topic_name(bad, "topics entry")


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"rate": 0.0}, "rate"),
        ({"rate": -1.0}, "rate"),
        ({"rate": float("inf")}, "rate"),
        ({"rate": True}, "rate"),
        ({"start_offset_s": -0.1}, "start_offset_s"),
        ({"loop": 1}, "loop"),
        ({"topics": ("/a", "/a")}, "twice"),
        ({"topics": ("a",)}, "topics entry"),
        ({"remap": {"/a": "b"}}, "remap target"),
        ({"remap": ("/a:=/b", "/a:=/c")}, "remap maps /a twice"),
        ({"qos_reliability": "sometimes"}, "qos_reliability"),
        ({"qos_depth": 0}, "qos_depth"),
        ({"clock_hz": -1.0}, "clock_hz"),
        ({"wait_for_subscribers": -1}, "wait_for_subscribers"),
        ({"wait_for_topics": {"/a": 0}}, "wait_for_topics count for /a"),
        ({"wait_for_topics": ("/a:many",)}, "wait_for_topics entry"),
        ({"wait_for_topics": {"a": 1}}, "wait_for_topics topic"),
        ({"loop_gap_s": -1.0}, "loop_gap_s"),
    ],
)
def test_options_validation_names_the_field(kwargs: dict, field: str) -> None:
    with pytest.raises(ConfigError, match=field):
        PlaybackOptions(**kwargs)


def test_wait_for_topics_accepts_mapping_rules_and_pairs() -> None:
    a = PlaybackOptions(wait_for_topics={"/z": 2, "/a": 1})
    b = PlaybackOptions(wait_for_topics=("/a", "/z:2"))
    assert a == b and a.wait_for_topics == (("/a", 1), ("/z", 2))


def test_remap_accepts_mapping_rules_and_pairs_and_normalises() -> None:
    a = PlaybackOptions(remap={"/b": "/y", "/a": "/x"})
    b = PlaybackOptions(remap=("/a:=/x", ("/b", "/y")))
    assert a == b and a.remap == (("/a", "/x"), ("/b", "/y"))
    assert a.output_topic("/a") == "/x" and a.output_topic("/c") == "/c"
    assert hash(a) == hash(b)


def test_select_topics() -> None:
    available = {"/cam", "/left", "/right"}
    assert PlaybackOptions().select_topics(available) == ("/cam", "/left", "/right")
    assert PlaybackOptions(topics=("/right", "/cam")).select_topics(available) == ("/cam", "/right")
    with pytest.raises(BagError, match="no topic /nope"):
        PlaybackOptions(topics=("/nope",)).select_topics(available, "b")
    with pytest.raises(BagError, match="remap source /left is not a played topic"):
        PlaybackOptions(topics=("/cam",), remap={"/left": "/x"}).select_topics(available, "b")


# -- timetable --------------------------------------------------------------------------------------


def test_schedule_is_relative_to_the_first_message_and_scaled_by_rate() -> None:
    times = [5 * S, 5 * S + 100 * MS, 5 * S + 250 * MS, 6 * S]
    assert [PlaybackSchedule(1.0).due_s(t) for t in times[:1]] == [0.0]
    sched = PlaybackSchedule(2.0)
    assert [sched.due_s(t) for t in times] == pytest.approx([0.0, 0.05, 0.125, 0.5])
    slow = PlaybackSchedule(0.5)
    assert [slow.due_s(t) for t in times] == pytest.approx([0.0, 0.2, 0.5, 2.0])


def test_schedule_is_absolute_no_drift() -> None:
    # 10_000 messages at 30 Hz (33.333... ms, not a whole number of ns per frame when accumulated):
    # the due time of the last one is exactly its log-time offset, not a sum of rounded steps.
    sched = PlaybackSchedule(1.0)
    log_times = [round(i * S / 30) for i in range(10_000)]
    due = [sched.due_s(t) for t in log_times]
    assert due[-1] == pytest.approx(9_999 / 30, abs=1e-9)
    assert np.all(np.diff(due) > 0)


def test_schedule_refuses_decreasing_log_times() -> None:
    sched = PlaybackSchedule()
    sched.due_s(10 * S)
    with pytest.raises(BagError, match="must not decrease"):
        sched.due_s(9 * S)


def test_loop_restarts_one_mean_interval_after_the_last_message() -> None:
    sched = PlaybackSchedule(2.0)
    one_pass = [S, S + 100 * MS, S + 400 * MS]  # span 400 ms, mean interval 200 ms
    first = [sched.due_s(t) for t in one_pass]
    sched.end_pass()
    second = [sched.due_s(t) for t in one_pass]
    assert first == pytest.approx([0.0, 0.05, 0.2])
    # next pass starts at (400 + 200) ms / rate 2 = 0.3 s and keeps the same spacing
    assert second == pytest.approx([0.3, 0.35, 0.5])
    assert sched.passes_completed == 1


def test_loop_gap_explicit_and_single_message() -> None:
    sched = PlaybackSchedule(1.0, loop_gap_s=0.5)
    sched.due_s(S)
    sched.due_s(2 * S)
    sched.end_pass()
    assert sched.due_s(S) == pytest.approx(1.5)
    single = PlaybackSchedule(1.0)
    single.due_s(3 * S)
    single.end_pass()
    assert single.due_s(3 * S) == pytest.approx(1.0)  # one message: passes are 1 s apart
    with pytest.raises(BagError, match="empty range"):
        PlaybackSchedule().end_pass()


def test_recording_time_for_clock() -> None:
    sched = PlaybackSchedule(2.0)
    assert sched.recording_time_ns(0.0) is None
    sched.due_s(10 * S)
    assert sched.recording_time_ns(0.0) == 10 * S
    assert sched.recording_time_ns(0.25) == 10 * S + 500 * MS  # 0.25 s of wall time at rate 2
    sched.due_s(11 * S)
    sched.end_pass()  # second pass starts at recording offset 1 s + 1 s gap, wall 1.0 s
    sched.due_s(10 * S)
    assert sched.recording_time_ns(1.0) == 10 * S
    assert sched.recording_time_ns(1.5) == 11 * S


def test_lateness_stats() -> None:
    empty = LatenessStats.from_seconds([])
    assert (empty.count, empty.p50_ms, empty.p99_ms) == (0, 0.0, 0.0)
    samples = [0.001] * 99 + [0.050]
    stats = LatenessStats.from_seconds(samples)
    assert stats.count == 100
    assert stats.p50_ms == pytest.approx(1.0)
    assert stats.max_ms == pytest.approx(50.0)
    assert 1.0 < stats.p99_ms <= 50.0
    early = LatenessStats.from_seconds([-0.002, 0.0])
    assert early.max_ms == 0.0  # waking early is on time


def test_report_dict_and_summary() -> None:
    report = PlaybackReport("b", 3, {"/x": 2, "/a": 1}, 1, 0.5, LatenessStats(3, 0.1, 0.2, 0.3), False)
    d = report.to_dict()
    assert list(d["per_topic"]) == ["/a", "/x"] and d["lateness_ms"]["p99"] == 0.2
    assert "played 3 messages on 2 topics" in report.summary()


# -- reading ----------------------------------------------------------------------------------------


def _tiny_bag(path: Path, storage: str = "mcap") -> Path:
    with BagWriter(path, storage=storage) as bag:
        bag.add_image_topic("/cam", qos="sensor_data")
        bag.add_image_topic("/tac")
        for i in range(4):
            bag.write_image("/cam", S + i * 100 * MS, np.full((2, 3, 3), i, np.uint8))
            bag.write_image("/tac", S + i * 100 * MS + 30 * MS, np.full((2, 2, 3), 10 + i, np.uint8))
    return path


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_raw_reader_streams_bytes_in_log_time_order(tmp_path: Path, storage: str) -> None:
    bag = _tiny_bag(tmp_path / "bag", storage)
    with RawBagReader(bag) as reader:
        assert set(reader.topics) == {"/cam", "/tac"}
        cam = reader.topics["/cam"]
        assert (cam.msgtype, cam.message_count, cam.reliability) == ("sensor_msgs/msg/Image", 4, "best_effort")
        assert reader.topics["/tac"].reliability is None  # written without an offered QoS
        assert (reader.start_ns, reader.end_ns, reader.message_count) == (S, S + 330 * MS, 8)
        msgs = list(reader.messages())
        assert [m.topic for m in msgs] == ["/cam", "/tac"] * 4
        assert [m.log_time_ns for m in msgs] == sorted(m.log_time_ns for m in msgs)
        # The bytes are the CDR the writer produced, header included.
        expected = encode_image_cdr(S, "", 2, 3, "rgb8", 9, bytes([0] * 18))
        assert msgs[0].data == expected and isinstance(msgs[0].data, bytes)
        later = list(reader.messages(topics=["/tac"], start_ns=S + 150 * MS))
        assert [m.log_time_ns for m in later] == [S + 230 * MS, S + 330 * MS]
        again = list(reader.messages())  # a second pass (loop) reads the same again
        assert [m.data for m in again] == [m.data for m in msgs]
        with pytest.raises(BagError, match="topic /nope not found"):
            list(reader.messages(topics=["/nope"]))


def test_raw_reader_errors_name_the_bag(tmp_path: Path) -> None:
    with pytest.raises(BagError, match="Bag .*missing does not exist"):
        RawBagReader(tmp_path / "missing").open()
    (tmp_path / "junk").mkdir()
    (tmp_path / "junk" / "metadata.yaml").write_text("not: a bag\n")
    with pytest.raises(BagError, match="Could not open bag .*junk"):
        RawBagReader(tmp_path / "junk").open()
    with pytest.raises(BagError, match="not open"):
        RawBagReader(tmp_path / "junk").messages().__next__()
