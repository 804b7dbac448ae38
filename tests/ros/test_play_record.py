"""skillformer-bag play / record against live topics: order, counts, remap, timing, loop, clean stop."""

from __future__ import annotations

import json
import queue
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any, Callable

import numpy as np
import pytest

rclpy = pytest.importorskip("rclpy")

from rclpy.duration import Duration  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.node import Node  # noqa: E402
from rclpy.qos import QoSProfile, ReliabilityPolicy  # noqa: E402
from rclpy.serialization import serialize_message  # noqa: E402
from sensor_msgs.msg import Image  # noqa: E402

from skillformer_core.bag import BagWriter, parse_image_cdr  # noqa: E402
from skillformer_core.errors import BagError, ConfigError  # noqa: E402
from skillformer_core.recordings.playback import PlaybackOptions  # noqa: E402
from skillformer_msgs.msg import SkillProgress  # noqa: E402
from skillformer_ros import bag_cli  # noqa: E402
from skillformer_ros.player import BagPlayer  # noqa: E402
from skillformer_ros.recorder import RecorderOptions, subscription_qos  # noqa: E402

pytestmark = pytest.mark.ros

MS = 1_000_000
S = 1_000_000_000
T0 = 1_700_000_000 * S  # recording epoch of the test bags
RELIABLE = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)


def _write_bag(path: Path, frames: int = 8, period_ms: int = 100) -> Path:
    """/cam at 10 Hz and /tac 30 ms after each /cam frame; pixel value = frame index."""
    with BagWriter(path) as bag:
        bag.add_image_topic("/cam")
        bag.add_image_topic("/tac")
        for i in range(frames):
            stamp = T0 + i * period_ms * MS
            bag.write_image("/cam", stamp, np.full((4, 6, 3), i, np.uint8))
            bag.write_image("/tac", stamp + 30 * MS, np.full((2, 3, 3), 100 + i, np.uint8))
    return path


@pytest.fixture(scope="module")
def ros_node():
    rclpy.init()
    node = Node("skillformer_play_record_test")
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    yield node, executor
    node.destroy_node()
    rclpy.try_shutdown()


class _Collector:
    """Raw subscriptions recording (topic, header stamp, first pixel, arrival time)."""

    def __init__(self, node: Node, topics: list[str]) -> None:
        self.node = node
        self.got: list[tuple[str, int, int, float]] = []
        self.subs = [node.create_subscription(Image, t, self._cb(t), RELIABLE, raw=True) for t in topics]

    def _cb(self, topic: str) -> Callable[[bytes], None]:
        def cb(data: bytes) -> None:
            msg = parse_image_cdr(data)
            self.got.append((topic, msg.stamp_ns, bytes(msg.data)[0], time.monotonic()))
        return cb

    def close(self) -> None:
        for sub in self.subs:
            self.node.destroy_subscription(sub)


def _spin_until(executor: SingleThreadedExecutor, done: Callable[[], bool], timeout_s: float) -> None:
    deadline = time.monotonic() + timeout_s
    while not done() and time.monotonic() < deadline:
        executor.spin_once(timeout_sec=0.02)


def test_play_cli_to_a_subscriber_in_another_process(tmp_path: Path, ros_node: Any) -> None:
    node, executor = ros_node
    bag = _write_bag(tmp_path / "bag")
    collector = _Collector(node, ["/remapped/cam", "/tac", "/cam"])
    try:
        proc = subprocess.Popen(
            [sys.executable, "-m", "skillformer_ros.bag_cli", "play", str(bag), "--rate", "2",
             "--remap", "/cam:=/remapped/cam", "--wait-for-subscribers", "1", "--json"],
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        _spin_until(executor, lambda: len(collector.got) >= 16 or proc.poll() is not None, 20.0)
        _spin_until(executor, lambda: len(collector.got) >= 16, 2.0)  # stragglers after the exit
        out, err = proc.communicate(timeout=10)
    finally:
        collector.close()
    assert proc.returncode == 0, err
    report = json.loads(out.strip().splitlines()[-1])
    assert report["messages"] == 16 and report["passes"] == 1 and not report["interrupted"]
    assert report["per_topic"] == {"/remapped/cam": 8, "/tac": 8}
    assert report["lateness_ms"]["count"] == 16

    got = collector.got
    assert [t for t, *_ in got].count("/cam") == 0  # remapped away
    cam = [(stamp, px) for t, stamp, px, _ in got if t == "/remapped/cam"]
    tac = [(stamp, px) for t, stamp, px, _ in got if t == "/tac"]
    assert cam == [(T0 + i * 100 * MS, i) for i in range(8)]
    assert tac == [(T0 + i * 100 * MS + 30 * MS, 100 + i) for i in range(8)]
    # Bag order is kept across topics (the log-time deltas of 30/70 ms are far above delivery jitter).
    assert [stamp for _, stamp, _, _ in got] == sorted(stamp for _, stamp, _, _ in got)
    # Timing: the recording spans 730 ms; at rate 2 the arrivals span ~365 ms.
    arrivals = [a for *_, a in got]
    assert 0.25 < arrivals[-1] - arrivals[0] < 0.9


def test_play_cli_stops_cleanly_on_sigint(tmp_path: Path) -> None:
    bag = _write_bag(tmp_path / "bag", frames=4)
    proc = subprocess.Popen([sys.executable, "-m", "skillformer_ros.bag_cli", "play", str(bag), "--loop", "--json"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    assert proc.stderr is not None
    assert "playing" in proc.stderr.readline()
    time.sleep(0.8)  # a couple of passes of the 330 ms recording
    proc.send_signal(signal.SIGINT)
    out, err = proc.communicate(timeout=10)
    assert proc.returncode == 0, err
    report = json.loads(out.strip().splitlines()[-1])
    assert report["interrupted"] and report["passes"] >= 1 and report["messages"] >= 8


def test_player_run_with_its_own_node_publishes_clock(tmp_path: Path, ros_node: Any) -> None:
    from rosgraph_msgs.msg import Clock

    node, executor = ros_node
    bag = _write_bag(tmp_path / "bag", frames=4)
    clock: list[int] = []
    sub = node.create_subscription(Clock, "/clock", lambda m: clock.append(m.clock.sec * S + m.clock.nanosec),
                                   RELIABLE)
    player = BagPlayer(None, bag, PlaybackOptions(clock_hz=100.0, topics=("/tac",), wait_for_subscribers=0))
    try:
        assert player.node.get_name() == "skillformer_bag_player"
        # Let the player's /clock publisher see our subscription before it starts.
        _spin_until(executor, lambda: player.node.count_subscribers("/clock") >= 1, 5.0)
        done: list[Any] = []
        thread = threading.Thread(target=lambda: done.append(player.run()))
        thread.start()
        _spin_until(executor, lambda: bool(done), 10.0)
        thread.join(5.0)
        _spin_until(executor, lambda: False, 0.2)
    finally:
        player.close()
        node.destroy_subscription(sub)
    (report,) = done
    assert report.per_topic == {"/tac": 4} and report.passes == 1 and not report.interrupted
    # Recording time from the first /tac message (T0 + 30 ms) to the last (T0 + 330 ms), never backwards.
    assert clock, "no /clock received"
    assert clock == sorted(clock)
    assert T0 + 30 * MS <= clock[0] and clock[-1] <= T0 + 330 * MS + 20 * MS
    assert T0 + 330 * MS in clock  # published with the last message
    assert len(clock) >= 10  # 300 ms at 100 Hz, plus one per message


def test_player_api_loop_offset_and_stop(tmp_path: Path, ros_node: Any) -> None:
    node, executor = ros_node
    bag = _write_bag(tmp_path / "bag", frames=5, period_ms=20)
    collector = _Collector(node, ["/cam"])
    options = PlaybackOptions(topics=("/cam",), loop=True, start_offset_s=0.04, rate=1.0,
                              wait_for_subscribers=1)
    player = BagPlayer(node, bag, options)
    try:
        player.start()
        _spin_until(executor, lambda: len(collector.got) >= 8, 15.0)
        player.stop()
        report = player.wait(5.0)
    finally:
        player.close()
        collector.close()
    assert report is not None and report.interrupted
    pixels = [px for _, _, px, _ in collector.got]
    # The offset skips frames 0 and 1 (log times 0 and 20 ms); each loop restarts at frame 2, so the
    # header stamps go backwards at every seam.
    assert pixels[:8] == [2, 3, 4, 2, 3, 4, 2, 3]
    stamps = [stamp for _, stamp, _, _ in collector.got]
    assert stamps[3] < stamps[2]
    assert report.passes >= 2 and report.per_topic["/cam"] >= 8


def test_player_waits_for_a_subscriber_of_another_topic(tmp_path: Path, ros_node: Any) -> None:
    from std_msgs.msg import String

    node, executor = ros_node
    bag = _write_bag(tmp_path / "bag", frames=3, period_ms=20)
    collector = _Collector(node, ["/cam"])
    options = PlaybackOptions(topics=("/cam",), wait_for_topics={"/ready_signal": 1}, wait_timeout_s=20.0)
    player = BagPlayer(node, bag, options)
    try:
        player.start()
        _spin_until(executor, lambda: False, 1.0)  # the /cam subscriber exists, /ready_signal has none
        assert collector.got == []
        ready = node.create_subscription(String, "/ready_signal", lambda _msg: None, 1)
        _spin_until(executor, lambda: len(collector.got) >= 3, 15.0)
        report = player.wait(5.0)
        node.destroy_subscription(ready)
    finally:
        player.close()
        collector.close()
    assert report is not None and report.per_topic == {"/cam": 3} and not report.interrupted


def test_player_refuses_unknown_types_and_bad_ranges(tmp_path: Path, ros_node: Any) -> None:
    node, _ = ros_node
    bag = tmp_path / "custom"
    with BagWriter(bag, msg_definitions={"nosuch_msgs/msg/Thing": "int32 value\n"}) as writer:
        writer.write_raw("/thing", "nosuch_msgs/msg/Thing", b"\x00\x01\x00\x00\x07\x00\x00\x00", T0)
    with pytest.raises(BagError, match=r"topic /thing: message type nosuch_msgs/msg/Thing is not available"):
        BagPlayer(node, bag)
    images = _write_bag(tmp_path / "images", frames=3)
    with pytest.raises(BagError, match="start offset 5.0 s is past the end"):
        BagPlayer(node, images, PlaybackOptions(start_offset_s=5.0))
    mixed = tmp_path / "mixed"
    with BagWriter(mixed) as writer:
        writer.write_image("/cam", T0, np.zeros((2, 2, 3), np.uint8))
        writer.write_compressed("/jpeg", T0 + MS, np.zeros((8, 8, 3), np.uint8))
    with pytest.raises(BagError, match="would both be published on /same"):
        BagPlayer(node, mixed, PlaybackOptions(remap={"/cam": "/same", "/jpeg": "/same"}))


# -- record -----------------------------------------------------------------------------------------


def _lines(stream: Any) -> "queue.Queue[str]":
    lines: queue.Queue[str] = queue.Queue()

    def pump() -> None:
        try:
            for line in stream:
                lines.put(line)
        except (ValueError, OSError):  # the test closed the pipe (its process ended) while this read it
            return

    threading.Thread(target=pump, daemon=True).start()
    return lines


def _wait_for_line(lines: "queue.Queue[str]", needle: str, timeout_s: float, seen: list[str]) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        try:
            line = lines.get(timeout=0.1)
        except queue.Empty:
            continue
        seen.append(line)
        if needle in line:
            return
    raise AssertionError(f"no line with {needle!r} within {timeout_s} s; got {seen}")


def _progress(i: int) -> SkillProgress:
    msg = SkillProgress()
    msg.header.stamp.sec, msg.header.stamp.nanosec = 1000 + i, 5
    msg.task = "lamp_replacement"
    msg.tick = i
    msg.skill_names = ["reach bulb", "grasp bulb"]
    msg.progress = [i / 10, 0.0]
    msg.active_skill = "reach bulb"
    msg.latency_ms = 1.5
    return msg


@pytest.mark.parametrize(("stop_signal", "all_topics", "storage"),
                         [(signal.SIGINT, False, "mcap"), (signal.SIGTERM, True, "sqlite3")])
def test_record_until_signal_keeps_every_message(tmp_path: Path, ros_node: Any, stop_signal: int,
                                                 all_topics: bool, storage: str) -> None:
    node, executor = ros_node
    out = tmp_path / "rec"
    ns = f"/rec_{int(stop_signal)}"
    image_topic, progress_topic = f"{ns}/image", f"{ns}/progress"
    what = ["--all"] if all_topics else [image_topic, progress_topic]
    proc = subprocess.Popen(
        [sys.executable, "-m", "skillformer_ros.bag_cli", "record", *what, "-o", str(out), "--storage", storage,
         "--json"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    seen: list[str] = []
    assert proc.stderr is not None
    err_lines = _lines(proc.stderr)
    image_pub = progress_pub = None
    try:
        _wait_for_line(err_lines, "Ctrl-C to stop" if all_topics else "waiting for a publisher", 15.0, seen)
        # Both topics appear only now, after the recorder started: discovery must pick them up.
        image_pub = node.create_publisher(Image, image_topic, RELIABLE)
        _wait_for_line(err_lines, f"recording {image_topic}", 15.0, seen)
        progress_pub = node.create_publisher(SkillProgress, progress_topic, RELIABLE)
        _wait_for_line(err_lines, f"recording {progress_topic}", 15.0, seen)
        _spin_until(executor, lambda: image_pub.get_subscription_count() >= 1
                    and progress_pub.get_subscription_count() >= 1, 10.0)
        for i in range(12):
            img = Image(height=2, width=3, encoding="rgb8", step=9, data=bytes([i] * 18))
            img.header.stamp.sec = 2000 + i
            image_pub.publish(img)
            if i < 7:
                progress_pub.publish(_progress(i))
        # Every message reached the recorder's middleware queue; the signal may come right now.
        assert image_pub.wait_for_all_acked(Duration(seconds=5))
        assert progress_pub.wait_for_all_acked(Duration(seconds=5))
        proc.send_signal(stop_signal)
        stdout, _ = proc.communicate(timeout=20)
    finally:
        if proc.poll() is None:
            proc.kill()
        for pub in (image_pub, progress_pub):
            if pub is not None:
                node.destroy_publisher(pub)
    assert proc.returncode == 0, "".join(seen)
    report = json.loads(stdout.strip().splitlines()[-1])
    ours = {t: n for t, n in report["per_topic"].items() if t.startswith(ns)}
    assert ours == {image_topic: 12, progress_topic: 7} and report["dropped"] == {}
    assert "/rosout" not in report["per_topic"] and "/parameter_events" not in report["per_topic"]
    assert out.is_dir() and not list(tmp_path.glob(".rec.*"))  # renamed into place, no temp left

    from rosbags.highlevel import AnyReader

    with AnyReader([out]) as reader:  # no type registration: the bag carries the definitions
        decoded = [(c.topic, reader.deserialize(raw, c.msgtype)) for c, _, raw in reader.messages()]
    assert len(decoded) == report["messages"]
    images = [m for t, m in decoded if t == image_topic]
    progress = [m for t, m in decoded if t == progress_topic]
    assert [m.header.stamp.sec for m in images] == list(range(2000, 2012))
    assert [int(m.data[0]) for m in images] == list(range(12))
    assert [m.tick for m in progress] == list(range(7))
    assert list(progress[3].skill_names) == ["reach bulb", "grasp bulb"]
    assert progress[3].progress[0] == pytest.approx(0.3)

    if storage != "mcap":
        assert len(list(out.glob("*.db3"))) == 1
        return
    from mcap_ros2.reader import read_ros2_messages

    mcap_files = list(out.glob("*.mcap"))
    assert len(mcap_files) == 1
    by_topic: dict[str, list[Any]] = {}
    for item in read_ros2_messages(str(mcap_files[0])):
        by_topic.setdefault(item.channel.topic, []).append(item.ros_msg)
    assert [m.tick for m in by_topic[progress_topic]] == list(range(7))
    assert by_topic[progress_topic][6].active_skill == "reach bulb"
    assert [m.header.stamp.sec for m in by_topic[image_topic]] == list(range(2000, 2012))


def test_record_refuses_an_existing_output(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    existing = tmp_path / "bag"
    existing.mkdir()
    (existing / "keep.txt").write_text("precious")
    assert bag_cli.main(["record", "/x", "-o", str(existing)]) == 2
    assert "exists already" in capsys.readouterr().err
    assert (existing / "keep.txt").read_text() == "precious"


def test_recorder_options_and_qos_choice() -> None:
    with pytest.raises(ConfigError, match="not both and not neither"):
        RecorderOptions()
    with pytest.raises(ConfigError, match="not both and not neither"):
        RecorderOptions(topics=("/a",), all_topics=True)
    with pytest.raises(ConfigError, match="storage"):
        RecorderOptions(topics=("/a",), storage="bag")
    opts = RecorderOptions(all_topics=True)
    assert opts.wants("/camera/image") and not opts.wants("/rosout")
    assert RecorderOptions(topics=("/a", "/a")).topics == ("/a",)
    assert subscription_qos([("reliable", "volatile")]) == ("reliable", "volatile")
    assert subscription_qos([("reliable", "transient_local"), ("best_effort", "transient_local")]) == (
        "best_effort", "transient_local")
    assert subscription_qos([("reliable", "transient_local"), ("reliable", "volatile")]) == ("reliable", "volatile")


def test_play_cli_errors_are_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bag = _write_bag(tmp_path / "bag", frames=2)
    assert bag_cli.main(["play", str(bag), "--topics", "/nope"]) == 2
    assert "no topic /nope" in capsys.readouterr().err
    assert bag_cli.main(["play", str(bag), "--rate", "0"]) == 2
    assert "rate must be > 0" in capsys.readouterr().err


def test_serialized_rclpy_messages_are_what_the_player_publishes(tmp_path: Path) -> None:
    # Player publishes bag bytes verbatim; bags written from rclpy-serialized messages round-trip.
    bag = tmp_path / "progress"
    with BagWriter(bag) as writer:
        writer.register_msg_dir(Path(__file__).resolve().parents[2] / "msg_schemas" / "msg", "skillformer_msgs")
        writer.write_raw("/p", "skillformer_msgs/msg/SkillProgress", serialize_message(_progress(3)), T0)
    from skillformer_core.recordings.playback import RawBagReader

    with RawBagReader(bag) as reader:
        (msg,) = list(reader.messages())
    assert msg.data == serialize_message(_progress(3))
