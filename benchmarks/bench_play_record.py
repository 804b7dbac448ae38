"""Playback timing and recording completeness with sensor-sized traffic, one JSON object on stdout.

Writes a bag shaped like a UMI-Tac session (640x480 rgb8 camera at 30 Hz, two 320x240 GelSight Mini
streams at 25 Hz), then for each playback rate plays it with ``skillformer-bag play`` into a
``skillformer-bag record`` process (separate processes, as on the robot) and reports::

    {"bag": {...}, "runs": [{"rate": 1.0, "play": {"lateness_ms": {"p50", "p99", "max"}, ...},
                             "recorded": N, "published": M, "lost": M - N, "record_mib_s": ...}, ...]}

Lateness is how late each publish started against its absolute due time; ``lost`` counts messages
the recorder did not write (expected 0; both sides use reliable QoS). Run from the repository root::

    .venv/bin/python benchmarks/bench_play_record.py --seconds 5 --rates 1 2 4
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from skillformer_core.bag import BagWriter  # noqa: E402

TOPICS = {  # topic: (width, height, hz)
    "/camera/camera/color/image_raw": (640, 480, 30.0),
    "/gsmini_left/image_raw": (320, 240, 25.0),
    "/gsmini_right/image_raw": (320, 240, 25.0),
}


def write_bag(path: Path, seconds: float) -> dict[str, int]:
    rng = np.random.default_rng(0)
    events: list[tuple[int, str]] = []
    for topic, (_, _, hz) in TOPICS.items():
        events += [(round(i * 1e9 / hz) + 1_700_000_000 * 10**9, topic) for i in range(int(seconds * hz))]
    events.sort()
    frames = {t: rng.integers(0, 256, (h, w, 3), dtype=np.uint8) for t, (w, h, _) in TOPICS.items()}
    with BagWriter(path) as bag:
        for topic in TOPICS:
            bag.add_image_topic(topic)
        for stamp, topic in events:
            bag.write_image(topic, stamp, frames[topic])
    return {t: sum(1 for _, e in events if e == t) for t in TOPICS}


def one_run(bag: Path, out: Path, rate: float, env: dict[str, str]) -> dict[str, object]:
    py = sys.executable
    recorder = subprocess.Popen([py, "-m", "skillformer_ros.bag_cli", "record", *TOPICS, "-o", str(out), "--json"],
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    assert recorder.stderr is not None
    for line in recorder.stderr:  # started and looking for publishers
        if "waiting for a publisher" in line:
            break
    t0 = time.monotonic()
    play = subprocess.run([py, "-m", "skillformer_ros.bag_cli", "play", str(bag), "--rate", str(rate), "--json",
                           "--wait-for-subscribers", "1", "--wait-timeout", "20"],
                          capture_output=True, text=True, env=env, check=True)
    wall_s = time.monotonic() - t0
    time.sleep(0.5)  # the last messages in flight
    recorder.send_signal(signal.SIGINT)
    rec_out, _ = recorder.communicate(timeout=60)
    played = json.loads(play.stdout.strip().splitlines()[-1])
    recorded = json.loads(rec_out.strip().splitlines()[-1])
    return {
        "rate": rate,
        "play": played,
        "play_wall_s": round(wall_s, 3),
        "published": played["messages"],
        "recorded": recorded["messages"],
        "lost": played["messages"] - recorded["messages"],
        "record_mib_s": round(recorded["bytes"] / 2**20 / max(played["duration_s"], 1e-9), 1),
    }


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=5.0, help="length of the generated recording")
    parser.add_argument("--rates", type=float, nargs="+", default=[1.0, 2.0])
    args = parser.parse_args()
    env = dict(os.environ)
    env.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    env.setdefault("ROS_DOMAIN_ID", str(1 + os.getpid() % 200))
    with tempfile.TemporaryDirectory() as tmp:
        bag = Path(tmp) / "bag"
        counts = write_bag(bag, args.seconds)
        runs = [one_run(bag, Path(tmp) / f"rec_{i}", rate, env) for i, rate in enumerate(args.rates)]
    print(json.dumps({"bag": {"seconds": args.seconds, "messages": counts}, "runs": runs}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
