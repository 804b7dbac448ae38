"""skillformer-sync and skillformer-infer as real processes, fed by fake UMI-Tac drivers in this process.

Covers: synchronized sets from raw + compressed drivers, progress for every skill at the tick rate,
staleness reported on /diagnostics and recovery when the stream returns, malformed images survived,
the planner services, and the single-process layout (the synchronizer inside skillformer-infer).
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import cv2
import numpy as np
import pytest

rclpy = pytest.importorskip("rclpy")

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus  # noqa: E402
from rclpy.node import Node  # noqa: E402
from rclpy.qos import QoSProfile, ReliabilityPolicy  # noqa: E402
from sensor_msgs.msg import CompressedImage, Image  # noqa: E402

from skillformer_msgs.msg import SkillProgress, SyncedObservation  # noqa: E402
from skillformer_msgs.srv import ResetEpisode, SetActiveSkill  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from factories import tiny_checkpoint  # noqa: E402
from ros.nodeproc import node_process, wait_for  # noqa: E402

pytestmark = [pytest.mark.ros, pytest.mark.slow]

RGB, LEFT, RIGHT = "/t/camera/color/image_raw", "/t/gsmini_left/image_raw", "/t/gsmini_right/image_raw"


@pytest.fixture(scope="module")
def ros_node():
    rclpy.init()
    node = Node("skillformer_node_test")
    yield node
    node.destroy_node()
    rclpy.try_shutdown()


class FakeDrivers:
    """Publishes a D455-like raw rgb8 stream and two GelSight-like bgr8 streams (small frames)."""

    def __init__(self, node: Node, compressed_rgb: bool = False) -> None:
        qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
        self.node = node
        self.compressed_rgb = compressed_rgb
        self.rgb = node.create_publisher(CompressedImage if compressed_rgb else Image,
                                         RGB + ("/compressed" if compressed_rgb else ""), qos)
        self.left = node.create_publisher(Image, LEFT, qos)
        self.right = node.create_publisher(Image, RIGHT, qos)
        self.rng = np.random.default_rng(0)
        self.t_ns = 1_000_000_000_000

    def _image(self, w: int, h: int, encoding: str, stamp_ns: int) -> Image:
        msg = Image()
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(stamp_ns, 1_000_000_000)
        msg.height, msg.width, msg.encoding, msg.step = h, w, encoding, w * 3
        msg.data = self.rng.integers(0, 255, h * w * 3, dtype=np.uint8).tobytes()
        return msg

    def publish_tick(self, left: bool = True, bad: bool = False) -> None:
        """One ~25 Hz tick: an RGB frame and (unless stalled) both tactile frames, 4 ms apart."""
        self.t_ns += 40_000_000
        if self.compressed_rgb:
            msg = CompressedImage(format="jpeg")
            msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(self.t_ns, 1_000_000_000)
            ok, buf = cv2.imencode(".jpg", self.rng.integers(0, 255, (96, 128, 3), dtype=np.uint8))
            msg.data = buf.tobytes()
            self.rgb.publish(msg)
        else:
            self.rgb.publish(self._image(128, 96, "rgb8", self.t_ns))
        bad_msg = self._image(80, 60, "bgr8", self.t_ns + 4_000_000)
        if bad:
            bad_msg.data = bad_msg.data[:-7]  # wrong data length
        if left:
            self.left.publish(bad_msg if bad else self._image(80, 60, "bgr8", self.t_ns + 4_000_000))
        self.right.publish(self._image(80, 60, "bgr8", self.t_ns + 8_000_000))


def _spin_for(node: Node, seconds: float, drivers: FakeDrivers | None = None, **tick_kwargs) -> None:
    end = time.monotonic() + seconds
    next_tick = time.monotonic()
    while time.monotonic() < end:
        if drivers is not None and time.monotonic() >= next_tick:
            drivers.publish_tick(**tick_kwargs)
            next_tick += 0.04
        rclpy.spin_once(node, timeout_sec=0.005)


def _latest_values(diagnostics: list[DiagnosticArray]) -> dict[str, str]:
    for array in reversed(diagnostics):
        for status in array.status:
            if "inference" in status.name:
                return {kv.key: kv.value for kv in status.values}
    raise AssertionError("no inference diagnostics received")


def _listen(node: Node, progress_topic: str) -> tuple[list[SkillProgress], list[DiagnosticArray], list]:
    """Collect SkillProgress on ``progress_topic`` and /diagnostics; returns both lists and the subscriptions."""
    progress: list[SkillProgress] = []
    diagnostics: list[DiagnosticArray] = []
    subs = [node.create_subscription(SkillProgress, progress_topic, progress.append, 100),
            node.create_subscription(DiagnosticArray, "/diagnostics", diagnostics.append, 50)]
    return progress, diagnostics, subs


def _stamp_ns(msg: SkillProgress) -> int:
    return msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec


def _unaccounted(values: dict[str, str]) -> int:
    """Observations received but neither published, dropped, skipped as stale, refused nor queued."""
    accounted = (int(values["published"]) - int(values["rate_repeated"]) + int(values["rate_skipped"])
                 + int(values["rate_refused"]) + int(values["queue_drops"]) + int(values["stale_skipped"])
                 + int(values["bad_inputs"]) + int(values["queue_len"]))
    return int(values["observations_received"]) - accounted


def _sync_params(**extra):
    return dict(rgb_topic=RGB, tactile_left_topic=LEFT, tactile_right_topic=RIGHT, slop_ms=20.0, **extra)


def test_sync_node_publishes_triples(ros_node, tmp_path) -> None:
    received: list[SyncedObservation] = []
    sub = ros_node.create_subscription(SyncedObservation, "/t/synced", received.append, 50)
    drivers = FakeDrivers(ros_node, compressed_rgb=True)
    params = _sync_params(output_topic="/t/synced", rgb_transport="compressed")
    params["rgb_topic"] = RGB + "/compressed"
    with node_process("skillformer_ros.sync_node", tmp_path / "sync.log", params) as proc:
        assert wait_for(lambda: len(received) >= 20, 25.0,
                        spin=lambda: _spin_for(ros_node, 0.05, drivers)), (tmp_path / "sync.log").read_text()
        assert proc.poll() is None
    ros_node.destroy_subscription(sub)
    first = received[-1]
    assert list(first.transports) == [1, 0, 0]  # compressed RGB passed through, raw tactile
    assert first.rgb_compressed.format == "jpeg" and first.tactile_left.encoding == "bgr8"
    assert first.spread_ns == 8_000_000 and first.stamps_ns[2] - first.stamps_ns[0] == 8_000_000
    seqs = [m.sequence for m in received]
    assert seqs == sorted(seqs)


def test_sync_node_with_delay_bounds_suspends_the_clock_release_for_stamps_on_another_clock(ros_node, tmp_path) -> None:
    """The fake drivers stamp from 1970 (a bag played without use_sim_time): the node's clock would prove
    every set at once, so the release is suspended, said on /diagnostics, and the sets still come."""
    received: list[SyncedObservation] = []
    diagnostics: list[DiagnosticArray] = []
    subs = [ros_node.create_subscription(SyncedObservation, "/t/synced_clock", received.append, 50),
            ros_node.create_subscription(DiagnosticArray, "/diagnostics", diagnostics.append, 50)]
    drivers = FakeDrivers(ros_node)
    params = _sync_params(output_topic="/t/synced_clock", rgb_max_delay_ms=15.0, tactile_max_delay_ms=5.0,
                          diagnostics_period_s=0.2)
    with node_process("skillformer_ros.sync_node", tmp_path / "sync.log", params) as proc:
        assert wait_for(lambda: len(received) >= 10 and len(diagnostics) >= 2, 25.0,
                        spin=lambda: _spin_for(ros_node, 0.05, drivers)), (tmp_path / "sync.log").read_text()
        assert proc.poll() is None
    for sub in subs:
        ros_node.destroy_subscription(sub)
    values = {kv.key: kv.value for array in diagnostics for st in array.status if "synchronizer" in st.name
              for kv in st.values}
    assert values["clock_release"].startswith("suspended: ") and "after its stamp" in values["clock_release"]
    assert int(values["tactile_left.max_delay_violations"]) > 0 and float(values["rgb.delay_max_ms"]) > 1e9
    assert all(m.spread_ns == 8_000_000 for m in received)


def test_infer_pipeline_progress_staleness_and_bad_input(ros_node, tmp_path) -> None:
    ckpt = tiny_checkpoint(tmp_path / "ckpt")
    progress, diagnostics, subs = _listen(ros_node, "/t/skill_progress")
    drivers = FakeDrivers(ros_node)
    infer_params = dict(checkpoint=str(ckpt), task="lamp_replacement", synced_topic="/t/synced2",
                        progress_topic="/t/skill_progress", events_topic="/t/skill_events",
                        stale_after_s=0.3, diagnostics_period_s=0.2, queue_size=4)
    with node_process("skillformer_ros.sync_node", tmp_path / "sync.log",
                      _sync_params(output_topic="/t/synced2")), \
            node_process("skillformer_ros.infer_node", tmp_path / "infer.log", infer_params) as infer:
        logs = lambda: (tmp_path / "infer.log").read_text()  # noqa: E731
        assert wait_for(lambda: len(progress) >= 10, 40.0, spin=lambda: _spin_for(ros_node, 0.05, drivers)), logs()
        msg = progress[-1]
        assert list(msg.skill_names) == ["reach bulb", "grasp bulb", "reach lamp socket", "align bulb", "twist bulb"]
        assert len(msg.progress) == 5 and all(-1.0 <= p <= 1.0 for p in msg.progress)
        assert list(msg.progress_types) == [0, 0, 0, 1, 1] and msg.memory_capacity == 1
        assert msg.active_skill == "reach bulb" and msg.latency_ms > 0
        ticks = [m.tick for m in progress]
        assert ticks == sorted(ticks)

        # Every synchronized observation is accounted for: published, or counted as a queue drop or a
        # stale skip on /diagnostics (no silent loss, whatever the machine's load). Drive until at least
        # 40 observations reached the node (a fixed 2 s gave only 30 on a loaded CI machine).
        def received_enough() -> bool:
            return any("inference" in st.name for a in diagnostics for st in a.status) and \
                int(_latest_values(diagnostics)["observations_received"]) >= 40

        assert wait_for(received_enough, 30.0, spin=lambda: _spin_for(ros_node, 0.2, drivers)), logs()
        _spin_for(ros_node, 0.5, drivers)  # a fresh diagnostics message after the last publish
        values = _latest_values(diagnostics)
        assert int(values["observations_received"]) >= 40 and _unaccounted(values) <= 1, values  # <= 1 in flight
        # Garbage collections are counted and timed (nothing frozen: gc_freeze is off by default).
        assert int(values["gc.frozen_objects"]) == 0 and int(values["gc.full_collections"]) >= 0
        assert float(values["gc.full_max_pause_ms"]) >= 0.0 and float(values["gc.young_max_pause_ms"]) >= 0.0

        # Stall the left tactile sensor: sets stop, diagnostics say stale, progress stops.
        diagnostics.clear()
        stall_start_ns = drivers.t_ns + 10_000_000  # after the last complete triple
        _spin_for(ros_node, 2.0, drivers, left=False)
        # Nothing is estimated from the time the sensor stopped: no progress stamped after it
        # (messages queued before the stall may still arrive on a loaded machine).
        stamps = [_stamp_ns(m) for m in progress]
        assert max(stamps) <= stall_start_ns
        stale = [s for a in diagnostics for s in a.status if "inference" in s.name and s.level != DiagnosticStatus.OK]
        assert stale and "stale" in stale[-1].message

        # Malformed images (wrong data length) are counted and dropped; the node keeps running.
        _spin_for(ros_node, 0.5, drivers, bad=True)
        assert infer.poll() is None

        # The stream returns: progress resumes.
        resumed_from = len(progress)
        assert wait_for(lambda: len(progress) >= resumed_from + 10, 20.0,
                        spin=lambda: _spin_for(ros_node, 0.05, drivers)), logs()

        # Planner services.
        client = ros_node.create_client(SetActiveSkill, "/skillformer_infer/set_active_skill")
        assert client.wait_for_service(timeout_sec=10)
        future = client.call_async(SetActiveSkill.Request(skill="align bulb"))
        assert wait_for(future.done, 10.0, spin=lambda: _spin_for(ros_node, 0.05, drivers))
        assert future.result().success and future.result().previous_skill == "reach bulb"
        n = len(progress)
        assert wait_for(lambda: len(progress) > n + 3, 10.0, spin=lambda: _spin_for(ros_node, 0.05, drivers))
        assert progress[-1].active_skill == "align bulb" and progress[-1].active_source == 1
        reset = ros_node.create_client(ResetEpisode, "/skillformer_infer/reset_episode")
        assert reset.wait_for_service(timeout_sec=10)
        future = reset.call_async(ResetEpisode.Request())
        assert wait_for(future.done, 10.0, spin=lambda: _spin_for(ros_node, 0.05, drivers))
        assert future.result().success
        assert infer.poll() is None
    for sub in subs:
        ros_node.destroy_subscription(sub)


def test_infer_in_process_synchronizes_the_driver_topics_itself(ros_node, tmp_path) -> None:
    """input_mode: in_process: no skillformer-sync; the inference node subscribes to the three driver
    topics, synchronizes them with the core synchronizer, publishes progress stamped with each set's
    newest frame, accounts for every frame, pauses on a stalled sensor and resumes."""
    ckpt = tiny_checkpoint(tmp_path / "ckpt")
    progress, diagnostics, subs = _listen(ros_node, "/t/ip/skill_progress")
    drivers = FakeDrivers(ros_node)
    params = dict(checkpoint=str(ckpt), task="lamp_replacement", input_mode="in_process",
                  progress_topic="/t/ip/skill_progress", events_topic="/t/ip/skill_events",
                  stale_after_s=0.3, diagnostics_period_s=0.2, queue_size=4, **_sync_params())
    with node_process("skillformer_ros.infer_node", tmp_path / "infer.log", params) as infer:
        logs = lambda: (tmp_path / "infer.log").read_text()  # noqa: E731
        assert wait_for(lambda: len(progress) >= 15, 40.0, spin=lambda: _spin_for(ros_node, 0.05, drivers)), logs()
        msg = progress[-1]
        assert len(msg.progress) == 5 and msg.active_skill == "reach bulb"
        stamp = _stamp_ns(msg)
        # A set is (rgb, left, right) at t, t + 4 ms, t + 8 ms: the progress carries the newest, right's.
        assert (stamp - 1_000_000_000_000 - 8_000_000) % 40_000_000 == 0
        ticks = [m.tick for m in progress]
        assert ticks == sorted(ticks)

        def diag_keys() -> dict[str, str]:
            return _latest_values(diagnostics) if any(
                "inference" in st.name for a in diagnostics for st in a.status) else {}

        assert wait_for(lambda: int(diag_keys().get("observations_received", 0)) >= 30, 30.0,
                        spin=lambda: _spin_for(ros_node, 0.2, drivers)), logs()
        values = diag_keys()
        for name in ("rgb", "tactile_left", "tactile_right"):
            assert f"{name}.sync_dropped" in values and f"{name}.missing_estimated" in values
            # every frame counted as skillformer-sync counts it; each set took one frame of each sensor
            assert int(values[f"{name}.received"]) >= int(values["observations_received"])
            assert float(values[f"{name}.delay_max_ms"]) >= 0.0
        assert _unaccounted(values) <= 1, values
        # Frames waiting in the synchronizer were encoded as they arrived, and the ticks used them.
        assert 0 < int(values["encoded_ahead_used"]) <= int(values["encoded_ahead"]), values

        # Stall the left sensor: no progress stamped after it, diagnostics stale; then it recovers.
        diagnostics.clear()
        stall_start_ns = drivers.t_ns + 10_000_000
        _spin_for(ros_node, 1.5, drivers, left=False)
        stamps = [_stamp_ns(m) for m in progress]
        assert max(stamps) <= stall_start_ns
        stale = [s for a in diagnostics for s in a.status if "inference" in s.name and s.level != DiagnosticStatus.OK]
        assert stale and "tactile_left" in stale[-1].message
        resumed_from = len(progress)
        assert wait_for(lambda: len(progress) >= resumed_from + 10, 20.0,
                        spin=lambda: _spin_for(ros_node, 0.05, drivers)), logs()
        assert infer.poll() is None
    for sub in subs:
        ros_node.destroy_subscription(sub)


def test_infer_in_process_clock_release_timer_sends_the_last_held_set(ros_node, tmp_path) -> None:
    """in_process with receipt delay bounds and drivers stamping on this machine's clock: once the
    drivers stop, ApproximateTime holds the last set (no later message can prove it best); the node's
    release timer proves it from the clock within the bounds, and it is estimated and published.
    (Without the timer this test fails: checked by disabling it.)"""
    ckpt = tiny_checkpoint(tmp_path / "ckpt")
    progress, diagnostics, subs = _listen(ros_node, "/t/ipc/skill_progress")

    class ClockDrivers(FakeDrivers):
        def publish_tick(self, **kwargs) -> None:
            self.t_ns = ros_node.get_clock().now().nanoseconds - 40_000_000  # stamped now, as live drivers
            super().publish_tick(**kwargs)

    drivers = ClockDrivers(ros_node)
    params = dict(checkpoint=str(ckpt), task="lamp_replacement", input_mode="in_process",
                  progress_topic="/t/ipc/skill_progress", events_topic="/t/ipc/skill_events",
                  diagnostics_period_s=0.2, queue_size=4, rate_adaptation="off",
                  # interval bounds that prove nothing here (the 4 ms-apart members would otherwise be
                  # proven best as soon as the last one arrives), so only the clock can release a set
                  **_sync_params(rgb_max_delay_ms=100.0, tactile_max_delay_ms=100.0, rgb_min_interval_ms=1.0,
                                 tactile_min_interval_ms=1.0, tactile_max_lag_ms=0.0))
    with node_process("skillformer_ros.infer_node", tmp_path / "infer.log", params) as infer:
        logs = lambda: (tmp_path / "infer.log").read_text()  # noqa: E731
        assert wait_for(lambda: len(progress) >= 10, 40.0, spin=lambda: _spin_for(ros_node, 0.05, drivers)), logs()
        last_newest = drivers.t_ns + 8_000_000  # the right frame of the last triple published
        assert wait_for(lambda: any(_stamp_ns(m) == last_newest for m in progress), 5.0,
                        spin=lambda: _spin_for(ros_node, 0.05)), (last_newest, [_stamp_ns(m) for m in progress[-3:]])
        assert _latest_values(diagnostics)["clock_release"] == "on"
        assert infer.poll() is None
    for sub in subs:
        ros_node.destroy_subscription(sub)
