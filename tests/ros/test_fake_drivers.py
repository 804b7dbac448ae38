"""The fake drivers in driver form (issue #16): the camera stamped at capture on its 30 Hz grid, each
GelSight stamped when it is published, some milliseconds after its own capture, and some tactile frames
lost -- what skillformer-sync must synchronize without stalling (tests/core/sync/test_sync.py replays the same
form deterministically; benchmarks/bench_sync_wait.py measures it)."""

from __future__ import annotations

import pytest

rclpy = pytest.importorskip("rclpy")

from rclpy.node import Node  # noqa: E402
from rclpy.qos import qos_profile_sensor_data  # noqa: E402
from sensor_msgs.msg import Image  # noqa: E402

from skillformer_ros.fake_drivers import DriverTiming, FakeUmiTacDrivers  # noqa: E402

pytestmark = [pytest.mark.ros]

TOPICS = ("/fd/camera/color/image_raw", "/fd/gsmini_left/image_raw", "/fd/gsmini_right/image_raw")


def test_driver_timing_is_validated() -> None:
    from skillformer_core.errors import ConfigError

    with pytest.raises(ConfigError, match="tactile_publish_delay_ms"):
        DriverTiming(tactile_publish_delay_ms=(30.0, 5.0))
    with pytest.raises(ConfigError, match="tactile_drop_probability"):
        DriverTiming(tactile_drop_probability=1.0)


def test_driver_form_stamps_and_losses() -> None:
    rclpy.init()
    try:
        node = Node("fake_drivers_form_test")
        received: dict[int, list[tuple[int, int]]] = {0: [], 1: [], 2: []}  # stream -> (stamp, receipt) ns

        def on_image(stream: int, msg: Image) -> None:
            stamp = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
            received[stream].append((stamp, node.get_clock().now().nanoseconds))

        for stream, topic in enumerate(TOPICS):
            node.create_subscription(Image, topic, lambda m, s=stream: on_image(s, m), qos_profile_sensor_data)
        drivers = FakeUmiTacDrivers(node, TOPICS, rgb_size=(32, 24), tactile_size=(16, 12))
        for _ in range(40):  # discovery
            rclpy.spin_once(node, timeout_sec=0.05)
        timing = DriverTiming(tactile_publish_delay_ms=(5.0, 28.0), tactile_drop_probability=0.25, seed=3)
        published = drivers.run(3.0, spin=lambda t: rclpy.spin_once(node, timeout_sec=t), timing=timing)
        for _ in range(20):
            rclpy.spin_once(node, timeout_sec=0.02)
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    assert published[0] >= 80 and 0.55 * 75 <= published[1] <= 0.95 * 75  # a quarter of the tactile frames lost
    # what was captured is published or counted lost (a benchmark's accounting relies on it)
    assert drivers.lost[0] == 0 and all(10 <= drivers.lost[s] <= 35 for s in (1, 2))
    assert abs((published[1] + drivers.lost[1]) - (published[2] + drivers.lost[2])) <= 3
    camera = [stamp for stamp, _ in received[0]]
    period = 1e9 / 30.0
    assert all(abs((b - a) / period - round((b - a) / period)) < 0.01 for a, b in zip(camera, camera[1:]))
    for stream in (1, 2):
        stamps = [stamp for stamp, _ in received[stream]]
        gaps = sorted(b - a for a, b in zip(stamps, stamps[1:]))
        # Published 5-28 ms after a capture on a 40 ms grid: the gaps jitter around 40 ms (a publisher
        # descheduled on a loaded machine publishes late, so single gaps may be anything).
        assert 30_000_000 <= gaps[len(gaps) // 2] <= 50_000_000 and len(set(g // 1_000_000 for g in gaps)) > 5
        assert all(receipt >= stamp for stamp, receipt in received[stream])  # stamped at publish, not later
