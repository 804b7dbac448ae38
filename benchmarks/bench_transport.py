"""Camera-sized messages between two processes: receipt time minus stamp, per DDS profile, side by side.

A child process publishes ``sensor_msgs/Image`` at a fixed rate (default a D455 colour frame, 640x480
rgb8, 921,600 bytes, at 30 Hz, reliable QoS as realsense-ros publishes), stamped from the host clock just
before ``publish``; this process subscribes and records ``receipt - stamp`` for every message. That is the
middleware's share of the end-to-end latency for one hop (driver -> skillformer-sync; the synchronized
set to skillformer-infer is a second hop of the same kind). Each profile (``default``: the middleware's
built-in transports; or a Fast DDS XML file, given to both processes as ``FASTRTPS_DEFAULT_PROFILES_FILE``)
runs for ``--seconds`` per round, the profiles alternating round by round so a change of machine load
hits all of them alike::

    .venv/bin/python benchmarks/bench_transport.py --profiles default config/dds/fastdds_large_frames.xml
    .venv/bin/python benchmarks/bench_transport.py --size 320x240 --rate 25 --reliability best_effort  # a GelSight

Prints a JSON document (and writes it to ``--out``): per profile, p50 / p90 / p99 / max ms and the number
of messages received out of those sent.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from skillformer_core.fsutil import atomic_write_text  # noqa: E402

TOPIC = "/bench_transport/image"
NS = 1_000_000_000


def _qos(reliability: str) -> Any:
    from rclpy.qos import QoSProfile, ReliabilityPolicy

    return QoSProfile(depth=5, reliability=ReliabilityPolicy.RELIABLE if reliability == "reliable"
                      else ReliabilityPolicy.BEST_EFFORT)


def publish(seconds: float, width: int, height: int, rate: float, reliability: str, wait_s: float) -> int:
    """The child: publish ``seconds`` of frames against absolute deadlines, after ``wait_s`` for discovery."""
    import rclpy
    from rclpy.node import Node
    from sensor_msgs.msg import Image

    rclpy.init()
    node = Node("bench_transport_publisher")
    pub = node.create_publisher(Image, TOPIC, _qos(reliability))
    msg = Image(height=height, width=width, encoding="rgb8", step=3 * width)
    msg.data = np.random.default_rng(0).integers(0, 256, height * width * 3, dtype=np.uint8).tobytes()
    deadline = time.monotonic() + wait_s
    while pub.get_subscription_count() == 0 and time.monotonic() < deadline:
        time.sleep(0.05)
    time.sleep(0.5)  # the subscription's reader matched on both sides
    start, sent = time.monotonic(), 0
    while time.monotonic() - start < seconds:
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(time.time_ns(), NS)
        pub.publish(msg)
        sent += 1
        time.sleep(max(0.0, start + sent / rate - time.monotonic()))
    time.sleep(0.5)  # the last messages in flight
    print(json.dumps({"sent": sent}), flush=True)
    node.destroy_node()
    rclpy.shutdown()
    return 0


def measure(profile: str, args: argparse.Namespace) -> dict[str, Any]:
    """One round: this process subscribes under ``profile`` (set before rclpy starts: see main), a child publishes."""
    import rclpy
    from rclpy.node import Node
    from sensor_msgs.msg import Image

    delays: list[float] = []
    rclpy.init()
    node = Node("bench_transport_subscriber")
    node.create_subscription(Image, TOPIC, lambda m: delays.append(
        (time.time_ns() - (m.header.stamp.sec * NS + m.header.stamp.nanosec)) / 1e6), _qos(args.reliability))
    child = subprocess.Popen(
        [sys.executable, __file__, "--publish", "--seconds", str(args.seconds), "--size", args.size,
         "--rate", str(args.rate), "--reliability", args.reliability],
        stdout=subprocess.PIPE, text=True)
    while child.poll() is None:
        rclpy.spin_once(node, timeout_sec=0.05)
    for _ in range(10):
        rclpy.spin_once(node, timeout_sec=0.05)
    out = child.stdout.read() if child.stdout else ""
    node.destroy_node()
    rclpy.shutdown()
    if child.returncode != 0:
        raise SystemExit(f"profile {profile}: the publisher failed with exit code {child.returncode}")
    sent = json.loads(out.strip().splitlines()[-1])["sent"]
    return {"sent": sent, "delays_ms": delays}


def _stats(values: list[float], sent: int) -> dict[str, Any]:
    if not values:
        return {"received": 0, "sent": sent}
    a = np.asarray(values)
    return {"received": int(a.size), "sent": sent, **{f"p{q}_ms": round(float(np.percentile(a, q)), 2)
                                                       for q in (50, 90, 99)}, "max_ms": round(float(a.max()), 2)}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--profiles", nargs="+", default=["default", "config/dds/fastdds_large_frames.xml"],
                        help="'default' or a Fast DDS XML profile file, each measured in turn")
    parser.add_argument("--seconds", type=float, default=10.0, help="publishing time per profile and round")
    parser.add_argument("--rounds", type=int, default=2)
    parser.add_argument("--size", default="640x480", help="WxH of the rgb8 frames (default a D455 colour frame)")
    parser.add_argument("--rate", type=float, default=30.0)
    parser.add_argument("--reliability", choices=("reliable", "best_effort"), default="reliable")
    parser.add_argument("--out", type=Path, default=None)
    parser.add_argument("--publish", action="store_true", help=argparse.SUPPRESS)  # the child's role
    parser.add_argument("--profile-round", default=None, help=argparse.SUPPRESS)  # one subscriber round
    args = parser.parse_args(argv)
    try:
        width, height = (int(v) for v in args.size.lower().split("x"))
    except ValueError:
        raise SystemExit(f"--size {args.size!r}: expected WxH, e.g. 640x480") from None
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    if args.publish:
        return publish(args.seconds, width, height, args.rate, args.reliability, wait_s=20.0)
    if args.profile_round is not None:  # a fresh process per round: the profile is read when rclpy starts
        print(json.dumps(measure(args.profile_round, args)), flush=True)
        return 0
    files: dict[str, Path | None] = {}  # each profile's file, resolved once (None: the built-in transports)
    for profile in args.profiles:
        found = [p for p in (ROOT / profile, Path(profile).resolve()) if p.is_file()]
        if profile != "default" and not found:
            raise SystemExit(f"--profiles: {profile} does not exist")
        files[profile] = found[0] if profile != "default" else None
    samples: dict[str, list[float]] = {p: [] for p in args.profiles}
    sent = {p: 0 for p in args.profiles}
    load_before = os.getloadavg()
    for _ in range(args.rounds):
        for profile in args.profiles:
            env = {k: v for k, v in os.environ.items() if k != "FASTRTPS_DEFAULT_PROFILES_FILE"}
            env["ROS_DOMAIN_ID"] = str(100 + os.getpid() % 100)
            if files[profile] is not None:
                env["FASTRTPS_DEFAULT_PROFILES_FILE"] = str(files[profile])
            run = subprocess.run(
                [sys.executable, __file__, "--profile-round", profile, "--seconds", str(args.seconds),
                 "--size", args.size, "--rate", str(args.rate), "--reliability", args.reliability],
                capture_output=True, text=True, env=env, cwd=ROOT)
            if run.returncode != 0:
                raise SystemExit(f"profile {profile}: the round failed:\n{run.stderr[-2000:]}")
            # Fast DDS skips a profile it cannot read and runs on its defaults; its log is on stdout.
            if "XMLPARSER" in run.stdout + run.stderr:
                raise SystemExit(f"profile {profile}: Fast DDS did not load it:\n{(run.stdout + run.stderr)[-2000:]}")
            result = json.loads(run.stdout.strip().splitlines()[-1])
            samples[profile] += result["delays_ms"]
            sent[profile] += result["sent"]
    doc = {
        "benchmark": "bench_transport",
        "machine": {"cpus": os.cpu_count(), "platform": platform.platform(),
                    "rmw": os.environ.get("RMW_IMPLEMENTATION", "default (rmw_fastrtps_cpp on Jazzy)")},
        "load_before": [round(x, 2) for x in load_before], "load_after": [round(x, 2) for x in os.getloadavg()],
        "message": {"type": "sensor_msgs/Image", "size": args.size, "bytes": width * height * 3,
                    "rate_hz": args.rate, "reliability": args.reliability},
        "rounds": args.rounds, "seconds_per_round": args.seconds,
        "receipt_minus_stamp": {p: _stats(v, sent[p]) for p, v in samples.items()},
    }
    text = json.dumps(doc, indent=2)
    print(text)
    if args.out is not None:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        atomic_write_text(args.out, text + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
