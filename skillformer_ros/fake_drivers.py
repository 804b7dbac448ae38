"""Fake UMI-Tac drivers: a D455 colour stream and two GelSight Mini streams, with fault injection.

For the soak benchmark (``benchmarks/bench_soak.py`` runs this module as its own process, like real
drivers), the fault tests and trying the nodes without hardware. Each stream publishes
``sensor_msgs/Image`` on the drivers' default topics (``skillformer_core.live.node_config``) with their
habits: realsense-ros publishes ``rgb8`` with reliable QoS, the community GelSight drivers ``bgr8`` with
sensor-data QoS, and both stamp from the host clock. Frames are :func:`~skillformer_core.recordings.pattern_bags.pattern_frame`
crops, so building one costs a slice and a copy, not a random fill.

:class:`FakeUmiTacDrivers` is the in-process API: :meth:`~FakeUmiTacDrivers.publish` one message of a
stream with any stamp (bursts, reordering and clock jumps are just stamps and call orders), and
:meth:`~FakeUmiTacDrivers.restart` a stream (a new DDS writer, as a restarted driver process has).
:meth:`~FakeUmiTacDrivers.run` publishes all three at their rates against absolute deadlines; with a
:class:`DriverTiming` it publishes them in *driver form*: the camera stamped at capture, each GelSight
stamped at publish time some milliseconds after its capture, some tactile frames lost (issue #16's form:
``--tactile-publish-delay-ms 5 28 --tactile-drop 0.02``).

Process use::

    python -m skillformer_ros.fake_drivers --seconds 600 --stats /tmp/drivers.json
    python -m skillformer_ros.fake_drivers --seconds 60 --tactile-publish-delay-ms 5 28 --tactile-drop 0.02
"""

from __future__ import annotations

import argparse
import json
import os
import random
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Sequence

from rclpy.node import Node
from rclpy.qos import QoSProfile, qos_profile_sensor_data
from sensor_msgs.msg import Image

from skillformer_core.errors import ConfigError
from skillformer_core.images import image_to_raw
from skillformer_core.streams import DEFAULT_RGB_TOPIC, DEFAULT_TACTILE_LEFT_TOPIC, DEFAULT_TACTILE_RIGHT_TOPIC
from skillformer_core.recordings.pattern_bags import pattern_frame

from .conversions import ns_to_stamp
from skillformer_core.streams import STREAMS

__all__ = ["STREAMS", "DriverTiming", "FakeUmiTacDrivers", "main"]

_FRAME_IDS = ("camera_color_optical_frame", "gsmini_left", "gsmini_right")
_PATTERN_FRAMES = 64  # distinct frames per stream, cycled


@dataclass(frozen=True)
class DriverTiming:
    """How :meth:`FakeUmiTacDrivers.run` stamps and loses frames, as real drivers do.

    The camera is stamped with its capture time and published at once (realsense-ros); each GelSight
    captures on its own free-running 25 Hz clock (phase drawn from ``seed``) and publishes
    ``tactile_publish_delay_ms`` (uniform) after capture, stamped with the publish time (the community
    drivers); a tactile frame is lost with ``tactile_drop_probability``. ConfigError for a delay range
    outside 0..1000 ms or a probability outside [0, 1).
    """

    tactile_publish_delay_ms: tuple[float, float] = (5.0, 28.0)
    tactile_drop_probability: float = 0.02
    seed: int = 0

    def __post_init__(self) -> None:
        low, high = self.tactile_publish_delay_ms
        if not 0.0 <= low <= high <= 1000.0:
            raise ConfigError(f"tactile_publish_delay_ms must be 0 <= low <= high <= 1000, got {self.tactile_publish_delay_ms}")
        if not 0.0 <= self.tactile_drop_probability < 1.0:
            raise ConfigError(f"tactile_drop_probability must be in [0, 1), got {self.tactile_drop_probability}")


class FakeUmiTacDrivers:
    """Publishers of the three UMI-Tac image streams on ``node``; counts what it published per stream."""

    def __init__(
        self,
        node: Node,
        topics: Sequence[str] = (DEFAULT_RGB_TOPIC, DEFAULT_TACTILE_LEFT_TOPIC, DEFAULT_TACTILE_RIGHT_TOPIC),
        rgb_size: tuple[int, int] = (640, 480),
        tactile_size: tuple[int, int] = (320, 240),
        rgb_encoding: str = "rgb8",
        tactile_encoding: str = "bgr8",
        rates_hz: Sequence[float] = (30.0, 25.0, 25.0),
    ) -> None:
        if len(topics) != 3 or len(rates_hz) != 3:
            raise ConfigError(f"need three topics and three rates (rgb, left, right), got {topics!r}, {rates_hz!r}")
        self.node = node
        self.topics = tuple(topics)
        self.rates_hz = tuple(float(r) for r in rates_hz)
        self.sizes = (tuple(rgb_size), tuple(tactile_size), tuple(tactile_size))
        self.encodings = (rgb_encoding, tactile_encoding, tactile_encoding)
        # (data, step) per pattern frame, built once: publishing then costs one message fill.
        self._frames = [
            [image_to_raw(pattern_frame(s, k, self.sizes[s], seed=s), self.encodings[s]) for k in range(_PATTERN_FRAMES)]
            for s in range(3)
        ]
        self.published = [0, 0, 0]
        #: frames captured but never published (driver form's tactile losses), per stream
        self.lost = [0, 0, 0]
        self._publishers = [self._make_publisher(s) for s in range(3)]

    def _make_publisher(self, stream: int):
        qos = QoSProfile(depth=10) if stream == 0 else qos_profile_sensor_data  # realsense / GelSight defaults
        return self.node.create_publisher(Image, self.topics[stream], qos)

    def now_ns(self) -> int:
        """Host clock, as the drivers stamp (ROS time without a sim clock is the system clock)."""
        return self.node.get_clock().now().nanoseconds

    def message(self, stream: int, stamp_ns: int, index: int | None = None) -> Image:
        data, step = self._frames[stream][(self.published[stream] if index is None else index) % _PATTERN_FRAMES]
        width, height = self.sizes[stream]
        msg = Image()
        msg.header.stamp = ns_to_stamp(stamp_ns)
        msg.header.frame_id = _FRAME_IDS[stream]
        msg.height, msg.width, msg.encoding, msg.step = height, width, self.encodings[stream], step
        msg.data = data
        return msg

    def publish(self, stream: int, stamp_ns: int | None = None, corrupt: bool = False) -> int:
        """Publish one frame of ``stream`` stamped ``stamp_ns`` (default: now); returns the stamp.

        ``corrupt`` cuts a few bytes off the data (a malformed message the nodes must count and drop).
        """
        stamp = self.now_ns() if stamp_ns is None else int(stamp_ns)
        msg = self.message(stream, stamp)
        if corrupt:
            msg.data = msg.data[:-7]
        self._publishers[stream].publish(msg)
        self.published[stream] += 1
        return stamp

    def subscription_counts(self) -> list[int]:
        """Matched subscriptions per stream (rgb, left, right)."""
        return [p.get_subscription_count() for p in self._publishers]

    def restart(self, stream: int) -> None:
        """Destroy and recreate the stream's publisher (what a restarted driver process looks like)."""
        self.node.destroy_publisher(self._publishers[stream])
        self._publishers[stream] = self._make_publisher(stream)

    def run(self, seconds: float, spin: Callable[[float], None] | None = None,
            should_stop: Callable[[], bool] | None = None, every_second: Callable[[], None] | None = None,
            timing: DriverTiming | None = None) -> list[int]:
        """Publish every stream at its rate for ``seconds`` against absolute deadlines (a late frame is
        published late, never skipped, as a driver whose frame is ready does). ``spin(timeout_s)`` is
        called while waiting (instead of sleeping), ``every_second()`` once a second. Without ``timing``
        every frame is stamped when it is published; with it, in driver form (:class:`DriverTiming`).
        Returns the per-stream counts published by this call."""
        start = time.monotonic()
        start_ns = self.now_ns()
        rng = random.Random(timing.seed if timing is not None else 0)
        periods = [1.0 / r for r in self.rates_hz]
        if timing is None:
            capture = [start + s * 0.004 for s in range(3)]  # the streams are not phase-locked
        else:
            capture = [start] + [start + rng.uniform(0.0, periods[s]) for s in (1, 2)]
        pending: list[tuple[float, int, int | None]] = []  # (publish at, stream, stamp or None = publish time)
        next_second = start + 1.0
        before = list(self.published)
        while time.monotonic() - start < seconds and not (should_stop and should_stop()):
            now = time.monotonic()
            if every_second is not None and now >= next_second:
                every_second()
                next_second += 1.0
            for s in range(3):
                while capture[s] <= now:  # frames captured by now: schedule their publish
                    delay, stamp = 0.0, None
                    if timing is not None and s == 0:
                        stamp = start_ns + round((capture[s] - start) * 1e9)  # stamped at capture
                    elif timing is not None:
                        delay = rng.uniform(*timing.tactile_publish_delay_ms) / 1e3
                        if rng.random() < timing.tactile_drop_probability:
                            delay = -1.0  # lost: never published
                    if delay >= 0.0:
                        pending.append((capture[s] + delay, s, stamp))
                    else:
                        self.lost[s] += 1
                    capture[s] += periods[s]
            pending.sort()
            if pending and pending[0][0] <= now:
                _, stream, stamp = pending.pop(0)
                self.publish(stream, stamp)
                continue
            wait = min([capture[s] for s in range(3)] + [p[0] for p in pending[:1]]) - now
            if wait > 0:
                if spin is not None:
                    spin(min(wait, 0.005))
                else:
                    time.sleep(min(wait, 0.05))
        return [a - b for a, b in zip(self.published, before)]


def _size(text: str) -> tuple[int, int]:
    w, _, h = text.partition("x")
    return int(w), int(h)


def main(argv: Sequence[str] | None = None) -> int:
    import rclpy

    parser = argparse.ArgumentParser(prog="python -m skillformer_ros.fake_drivers", description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=60.0)
    parser.add_argument("--rgb-size", type=_size, default=(640, 480), help="WxH (default 640x480)")
    parser.add_argument("--tactile-size", type=_size, default=(320, 240), help="WxH (default 320x240)")
    parser.add_argument("--rates", type=float, nargs=3, default=(30.0, 25.0, 25.0), metavar=("RGB", "LEFT", "RIGHT"))
    parser.add_argument("--topics", nargs=3, default=(DEFAULT_RGB_TOPIC, DEFAULT_TACTILE_LEFT_TOPIC,
                                                      DEFAULT_TACTILE_RIGHT_TOPIC), metavar=("RGB", "LEFT", "RIGHT"))
    parser.add_argument("--stats", type=Path,
                        help="write {published, lost, seconds} JSON here, every second and at the end (lost: "
                             "frames captured and never published, driver form)")
    parser.add_argument("--tactile-publish-delay-ms", type=float, nargs=2, default=None, metavar=("LOW", "HIGH"),
                        help="driver form: GelSight frames published LOW-HIGH ms (uniform) after capture, stamped "
                             "at publish; the camera stamped at capture (default: every frame stamped at publish)")
    parser.add_argument("--tactile-drop", type=float, default=0.0, metavar="P",
                        help="driver form: probability that a tactile frame is lost (needs --tactile-publish-delay-ms)")
    parser.add_argument("--seed", type=int, default=0, help="driver form: seed of the phases, delays and losses")
    parser.add_argument("--wait-for-subscribers", type=float, default=0.0, metavar="SECONDS",
                        help="before publishing, wait up to this long until every stream has a matched subscriber "
                             "(so a benchmark's count starts when the pipeline is connected; default: do not wait)")
    args = parser.parse_args(argv)
    timing = None
    if args.tactile_publish_delay_ms is not None:
        timing = DriverTiming(tuple(args.tactile_publish_delay_ms), args.tactile_drop, args.seed)
    elif args.tactile_drop:
        parser.error("--tactile-drop needs --tactile-publish-delay-ms (driver form)")
    rclpy.init()
    node = Node("fake_umi_tac_drivers")
    drivers = FakeUmiTacDrivers(node, args.topics, args.rgb_size, args.tactile_size, rates_hz=args.rates)
    if args.wait_for_subscribers > 0:
        deadline = time.monotonic() + args.wait_for_subscribers
        while min(drivers.subscription_counts()) == 0 and time.monotonic() < deadline:
            rclpy.spin_once(node, timeout_sec=0.05)
        time.sleep(0.5)  # the subscribers' side of the match settles too
    start = time.monotonic()

    def write_stats(final: bool) -> None:
        if args.stats is None:
            return
        tmp = args.stats.with_suffix(".tmp")
        tmp.write_text(json.dumps({"published": dict(zip(STREAMS, drivers.published)),
                                   "lost": dict(zip(STREAMS, drivers.lost)), "final": final,
                                   "seconds": time.monotonic() - start, "rates_hz": list(drivers.rates_hz)}))
        os.replace(tmp, args.stats)

    print("READY", flush=True)
    try:
        drivers.run(args.seconds, every_second=lambda: write_stats(final=False), timing=timing)
    except KeyboardInterrupt:
        pass
    finally:
        write_stats(final=True)
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
