"""The nodes next to drivers in exactly the form they publish (issue 14), as real processes.

* GelSight's own ROS 2 example: ``/gsmini_rawimg_0`` and ``_1``, ``sensor_msgs/Image`` with encoding
  ``passthrough`` (BGR), header never stamped, both from one 20 Hz timer, default (reliable) QoS;
* realsense-ros: the colour stream, rgb8, stamped at capture (host clock), at the 15 Hz profile.

With the shipped defaults (stamp source auto), progress comes out, resampled from 15 Hz sets to the
model's 25 Hz, and the diagnostics say what was adapted (receipt time for the zero-stamped streams, the
rate); a stopped sensor is named alone by the inference node; zero stamps with stamp source ``header``
and an encoding no stream can be decoded in are ERRORs naming the stream; the lifecycle node publishes
only once configured and activated.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np
import pytest

rclpy = pytest.importorskip("rclpy")

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus  # noqa: E402
from lifecycle_msgs.msg import Transition  # noqa: E402
from lifecycle_msgs.srv import ChangeState  # noqa: E402
from rclpy.node import Node  # noqa: E402
from rclpy.qos import QoSProfile  # noqa: E402
from sensor_msgs.msg import Image  # noqa: E402

from skillformer_core.recordings.pattern_bags import pattern_frame  # noqa: E402
from skillformer_msgs.msg import SkillProgress  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from factories import tiny_checkpoint  # noqa: E402
from ros.nodeproc import node_process, wait_for  # noqa: E402

pytestmark = [pytest.mark.ros, pytest.mark.slow]

ROOT = Path(__file__).resolve().parents[2]
RGB, LEFT, RIGHT = "/rd/camera/camera/color/image_raw", "/rd/gsmini_rawimg_0", "/rd/gsmini_rawimg_1"
TOPICS = dict(rgb_topic=RGB, tactile_left_topic=LEFT, tactile_right_topic=RIGHT)


@pytest.fixture(scope="module")
def ros_node():
    rclpy.init()
    node = Node("skillformer_real_driver_test")
    yield node
    node.destroy_node()
    rclpy.try_shutdown()


class GsRoboticsAndRealsense:
    """A realsense-ros colour stream and the gsrobotics example's two GelSight streams, on their schedules."""

    def __init__(self, node: Node, rgb_hz: float = 15.0, tactile_hz: float = 20.0, encoding: str = "passthrough",
                 stamp_tactile: bool = False) -> None:
        self.node = node
        qos = QoSProfile(depth=10)  # both: the default profile (reliable, volatile)
        self.rgb = node.create_publisher(Image, RGB, qos)
        self.gs = [node.create_publisher(Image, LEFT, qos), node.create_publisher(Image, RIGHT, qos)]
        self.periods = (1.0 / rgb_hz, 1.0 / tactile_hz)
        self.encoding = encoding
        self.stamp_tactile = stamp_tactile
        self.right_on = True
        self.counts = [0, 0, 0]
        start = time.monotonic()
        self.due = [start, start + 0.007]
        self._rgb_frames = [pattern_frame(0, k, (128, 96)).tobytes() for k in range(8)]
        # cv_bridge.cv2_to_imgmsg(frame, "passthrough") of an OpenCV (BGR) frame
        self._gs_frames = [[np.ascontiguousarray(pattern_frame(s, k, (80, 60))[..., ::-1]).tobytes()
                            for k in range(8)] for s in (1, 2)]

    def _image(self, w: int, h: int, encoding: str, data: bytes, stamp_ns: int, frame_id: str) -> Image:
        msg = Image()
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(stamp_ns, 1_000_000_000)
        msg.header.frame_id = frame_id
        msg.height, msg.width, msg.encoding, msg.step = h, w, encoding, w * (2 if encoding == "yuv422" else 3)
        msg.data = data if encoding != "yuv422" else data[: w * h * 2]
        return msg

    def step(self) -> None:
        now = time.monotonic()
        if now >= self.due[0]:
            stamp = self.node.get_clock().now().nanoseconds  # realsense-ros: capture time on the host clock
            self.rgb.publish(self._image(128, 96, "rgb8", self._rgb_frames[self.counts[0] % 8], stamp,
                                         "camera_color_optical_frame"))
            self.counts[0] += 1
            self.due[0] += self.periods[0]
        if now >= self.due[1]:  # one timer callback publishes every sensor, never stamped
            stamp = self.node.get_clock().now().nanoseconds if self.stamp_tactile else 0
            for i, pub in enumerate(self.gs):
                if i == 1 and not self.right_on:
                    continue
                pub.publish(self._image(80, 60, self.encoding, self._gs_frames[i][self.counts[1 + i] % 8], stamp, ""))
                self.counts[1 + i] += 1
            self.due[1] += self.periods[1]


def _drive(node: Node, drivers: GsRoboticsAndRealsense, seconds: float) -> None:
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        drivers.step()
        rclpy.spin_once(node, timeout_sec=0.003)


def _statuses(diagnostics: list[DiagnosticArray], part: str) -> list[DiagnosticStatus]:
    return [s for a in diagnostics for s in a.status if part in s.name]


def _values(status: DiagnosticStatus) -> dict[str, str]:
    return {kv.key: kv.value for kv in status.values}


def _infer_params(ckpt: Path, prefix: str, **extra) -> dict:
    return dict(checkpoint=str(ckpt), task="lamp_replacement", progress_topic=f"{prefix}/skill_progress",
                events_topic=f"{prefix}/skill_events", diagnostics_period_s=0.3, queue_size=4, **extra)


def test_gsrobotics_example_and_a_15hz_realsense_through_sync_and_infer(ros_node, tmp_path) -> None:
    ckpt = tiny_checkpoint(tmp_path / "ckpt")
    progress: list[SkillProgress] = []
    diagnostics: list[DiagnosticArray] = []
    subs = [ros_node.create_subscription(SkillProgress, "/rd/a/skill_progress", progress.append, 200),
            ros_node.create_subscription(DiagnosticArray, "/diagnostics", diagnostics.append, 100)]
    drivers = GsRoboticsAndRealsense(ros_node)
    sync_params = dict(output_topic="/rd/a/synced", slop_ms=50.0, **TOPICS)  # stamp sources: the default, auto
    infer_params = _infer_params(ckpt, "/rd/a", synced_topic="/rd/a/synced", stale_after_s=0.5)
    with node_process("skillformer_ros.sync_node", tmp_path / "sync.log", sync_params,
                      params_file=ROOT / "config/nodes/sync.yaml"), \
            node_process("skillformer_ros.infer_node", tmp_path / "infer.log", infer_params,
                         params_file=ROOT / "config/nodes/infer.yaml") as infer:
        logs = lambda: (tmp_path / "sync.log").read_text() + (tmp_path / "infer.log").read_text()  # noqa: E731
        assert wait_for(lambda: len(progress) >= 40, 60.0, spin=lambda: _drive(ros_node, drivers, 0.1)), logs()
        _drive(ros_node, drivers, 3.0)  # the rate is measured and the resampler runs

        # skillformer-sync: the zero-stamped GelSight streams run on receipt time, and say so.
        sync = _values(_statuses(diagnostics, "synchronizer")[-1])
        for name in ("tactile_left", "tactile_right"):
            assert sync[f"{name}.stamps"] == "receipt" and sync[f"{name}.stamp_fault"] == "zero stamps"
            assert sync[f"{name}.level"] == "WARN"
            assert sync[f"{name}.reason"] == f"{name}: zero stamps in the header, using receipt time (stamp source auto)"
        assert sync["rgb.stamps"] == "header" and sync["rgb.level"] == "OK"
        assert int(sync["sets_published"]) > 40
        status = _statuses(diagnostics, "synchronizer")[-1]
        assert status.level == DiagnosticStatus.WARN and "tactile_left: tactile_left: zero stamps" in status.message
        sync_log = (tmp_path / "sync.log").read_text()
        assert f"{LEFT}: tactile_left: zero stamps in the header, using receipt time" in sync_log

        # skillformer-infer: 15 Hz sets resampled to the model's 25 Hz, shown against each other.
        infer_values = _values(_statuses(diagnostics, "inference")[-1])
        assert infer_values["trained_rate_hz"] == "25.00" and infer_values["trained_rate_source"] == "checkpoint"
        # 15 Hz sets; a loaded test machine publishes late and catches up, which the stamps show
        assert 12.0 <= float(infer_values["input_rate_hz"]) <= 20.0, infer_values
        assert infer_values["rate_state"] == "resampling" and int(infer_values["rate_repeated"]) > 5
        assert infer_values["rate_note"].startswith("input sets at 1") and "resampled to 25 Hz" in infer_values["rate_note"]
        assert "resampled to 25 Hz (repeating held sets)" in (tmp_path / "infer.log").read_text()
        before = len(progress)
        window_start = time.monotonic()
        _drive(ros_node, drivers, 4.0)
        rate = (len(progress) - before) / (time.monotonic() - window_start)
        assert rate == pytest.approx(25.0, rel=0.25), rate  # 25 ticks/s out of 15 sets/s
        stamps = [m.header.stamp.sec * 10**9 + m.header.stamp.nanosec for m in progress]
        assert all(b > a for a, b in zip(stamps, stamps[1:]))  # held ticks are 1 ns apart, never equal

        # Stop the right sensor for 3 s: the inference node names it alone (from skillformer-sync's word).
        diagnostics.clear()
        drivers.right_on = False
        _drive(ros_node, drivers, 3.0)
        paused = [s for s in _statuses(diagnostics, "inference") if s.level != DiagnosticStatus.OK]
        assert paused, logs()
        last = paused[-1]
        assert last.message.startswith("stale input, progress paused: tactile_right: stale"), last.message
        assert "reported by skillformer_sync" in last.message
        assert "rgb:" not in last.message and "tactile_left:" not in last.message
        values = _values(last)
        assert values["tactile_right.health"] == "stale" and values["rgb.health"] == "ok"
        assert values["tactile_left.health"] == "ok" and values["tactile_right.judged_by"] == "skillformer_sync"
        drivers.right_on = True
        resumed = len(progress)
        assert wait_for(lambda: len(progress) >= resumed + 20, 20.0, spin=lambda: _drive(ros_node, drivers, 0.1))
        assert infer.poll() is None
    for sub in subs:
        ros_node.destroy_subscription(sub)


@pytest.mark.parametrize("case", ["header_stamps", "yuv422"])
def test_streams_nothing_can_come_of_are_errors_naming_them(ros_node, tmp_path, case: str) -> None:
    diagnostics: list[DiagnosticArray] = []
    sub = ros_node.create_subscription(DiagnosticArray, "/diagnostics", diagnostics.append, 100)
    if case == "header_stamps":  # the old behaviour: zero stamps synchronized by header gave OK and no sets
        drivers = GsRoboticsAndRealsense(ros_node, encoding="bgr8")
        params = dict(output_topic=f"/rd/{case}/synced", tactile_stamp_source="header", **TOPICS)
    else:
        drivers = GsRoboticsAndRealsense(ros_node, encoding="yuv422", stamp_tactile=True)
        params = dict(output_topic=f"/rd/{case}/synced", **TOPICS)
    with node_process("skillformer_ros.sync_node", tmp_path / "sync.log", params):
        def errored() -> bool:  # every stream judged (the camera once 10 of its frames reached the node)
            found = _statuses(diagnostics, "synchronizer")
            if not found or found[-1].level != DiagnosticStatus.ERROR:
                return False
            values = _values(found[-1])
            return all(values[f"{n}.level"] == "ERROR" for n in ("tactile_left", "tactile_right")) and (
                case != "header_stamps" or values["rgb.level"] == "ERROR")
        assert wait_for(errored, 30.0, spin=lambda: _drive(ros_node, drivers, 0.1)), (tmp_path / "sync.log").read_text()
    ros_node.destroy_subscription(sub)
    status = _statuses(diagnostics, "synchronizer")[-1]
    values = _values(status)
    assert values["sets_published"] == "0"
    for name in ("tactile_left", "tactile_right"):
        assert values[f"{name}.level"] == "ERROR"
    if case == "header_stamps":
        assert values["tactile_left.reason"] == ("tactile_left: zero stamps in the header and stamp source 'header': "
                                                 "no set can form; use stamp source auto or receipt")
        assert values["rgb.level"] == "ERROR" and "waiting for tactile_left, tactile_right" in values["rgb.reason"]
    else:
        assert values["tactile_left.reason"].startswith("every message rejected (")
        assert "image encoding 'yuv422' is packed YUV" in values["tactile_left.reason"]
    assert status.message.startswith("tactile_left: ") or status.message.startswith("rgb: ")
    assert "tactile_left" in status.message and "tactile_right" in status.message


def test_lifecycle_node_publishes_only_when_configured_and_active(ros_node, tmp_path) -> None:
    ckpt = tiny_checkpoint(tmp_path / "ckpt")
    progress: list[SkillProgress] = []
    sub = ros_node.create_subscription(SkillProgress, "/rd/lc/skill_progress", progress.append, 200)
    drivers = GsRoboticsAndRealsense(ros_node)
    params = _infer_params(ckpt, "/rd/lc", input_mode="in_process", slop_ms=50.0, **TOPICS)
    client = ros_node.create_client(ChangeState, "/skillformer_infer/change_state")

    def change(transition: int) -> bool:
        future = client.call_async(ChangeState.Request(transition=Transition(id=transition)))
        assert wait_for(future.done, 30.0, spin=lambda: _drive(ros_node, drivers, 0.05))
        return future.result().success

    with node_process("skillformer_ros.infer_node", tmp_path / "infer.log", params, args=("--lifecycle",)) as infer:
        logs = lambda: (tmp_path / "infer.log").read_text()  # noqa: E731
        assert client.wait_for_service(timeout_sec=30), logs()
        _drive(ros_node, drivers, 1.5)
        assert progress == []  # unconfigured: no model, nothing published
        assert change(Transition.TRANSITION_CONFIGURE), logs()
        _drive(ros_node, drivers, 1.5)
        assert progress == []  # configured (model loaded), inactive
        assert change(Transition.TRANSITION_ACTIVATE), logs()
        assert wait_for(lambda: len(progress) >= 20, 30.0, spin=lambda: _drive(ros_node, drivers, 0.1)), logs()
        assert change(Transition.TRANSITION_DEACTIVATE)
        _drive(ros_node, drivers, 0.5)
        stopped_at = len(progress)
        _drive(ros_node, drivers, 1.5)
        assert len(progress) == stopped_at
        assert change(Transition.TRANSITION_CLEANUP)
        assert infer.poll() is None
        assert "activated: estimating and publishing" in logs()
    ros_node.destroy_subscription(sub)
