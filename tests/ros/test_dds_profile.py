"""The shipped Fast DDS profile (config/dds/fastdds_large_frames.xml) as the middleware reads it."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

pytest.importorskip("rclpy")

pytestmark = [pytest.mark.ros]

ROOT = Path(__file__).resolve().parents[2]
PROFILE = ROOT / "config" / "dds" / "fastdds_large_frames.xml"
_START_A_NODE = "import rclpy; rclpy.init(); from rclpy.node import Node; Node('profile_check'); print('up')"


def _node_log(profile: Path) -> str:
    """Everything a process that starts one node prints (Fast DDS logs its XML errors on stdout)."""
    env = {**os.environ, "FASTRTPS_DEFAULT_PROFILES_FILE": str(profile), "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}
    env.pop("RMW_IMPLEMENTATION", None)  # Jazzy's default, rmw_fastrtps_cpp, is what reads the file
    run = subprocess.run([sys.executable, "-c", _START_A_NODE], capture_output=True, text=True, env=env, timeout=60)
    assert run.returncode == 0 and "up" in run.stdout, run.stdout + run.stderr
    return run.stdout + run.stderr


def test_fast_dds_loads_the_shipped_profile_without_an_xml_error(tmp_path: Path) -> None:
    log = _node_log(PROFILE)
    assert "XMLPARSER" not in log, log
    # The check can fail: a profile naming a transport it does not define is reported (and then skipped).
    broken = tmp_path / "broken.xml"
    broken.write_text(PROFILE.read_text().replace("<transport_id>udp</transport_id>\n      </userTransports>",
                                                  "<transport_id>nope</transport_id>\n      </userTransports>"))
    assert "nope" in broken.read_text()
    assert "XMLPARSER" in _node_log(broken)


@pytest.mark.slow
def test_bench_transport_delivers_every_frame_under_both_profiles(tmp_path: Path) -> None:
    out = tmp_path / "transport.json"
    run = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "bench_transport.py"), "--seconds", "1",
                          "--rounds", "1", "--size", "160x120", "--out", str(out)],
                         capture_output=True, text=True, timeout=180, cwd=ROOT)
    assert run.returncode == 0, run.stderr[-3000:]
    doc = json.loads(out.read_text())
    stats = doc["receipt_minus_stamp"]
    assert set(stats) == {"default", "config/dds/fastdds_large_frames.xml"}
    for s in stats.values():
        assert s["sent"] >= 25 and s["received"] == s["sent"]  # reliable QoS, one machine: nothing lost
        assert 0.0 <= s["p50_ms"] <= s["p99_ms"] <= s["max_ms"] < 1000.0
