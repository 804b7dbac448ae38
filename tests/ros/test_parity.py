"""Online = offline: a recording played through skillformer-sync and skillformer-infer gives, tick for
tick, the progress that offline evaluation (export + run_episode) computes from the same bag.

Both paths use the same synchronizer, the same decoder and the same OnlineEstimator, so the only
differences allowed are float noise. The inference queue is made large so that no observation is
dropped under load (drops would be counted, not silent, but would break the tick-for-tick match).
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("rclpy")

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from factories import tiny_checkpoint  # noqa: E402

from skillformer_core.recordings.dataset import EpisodeData  # noqa: E402
from skillformer_core.recordings.export import export_bag  # noqa: E402
from skillformer_core.model import load_checkpoint  # noqa: E402
from skillformer_core.estimator.online import OnlineEstimator, run_episode  # noqa: E402
from skillformer_core.tasks import builtin_task  # noqa: E402

pytestmark = [pytest.mark.ros, pytest.mark.slow]

ROOT = Path(__file__).resolve().parents[2]
BAG = ROOT / "bags" / "lamp_replacement_0000"


def test_played_recording_matches_offline_evaluation(tmp_path) -> None:
    # No stored training rate: every set is one tick, online as offline (resampling is tested elsewhere).
    ckpt = tiny_checkpoint(tmp_path / "ckpt", seed=3, tick_rate_hz=None)
    # Offline: export the bag (same synchronizer defaults as the live node) and run the estimator.
    episode_dir = export_bag(BAG, tmp_path / "export")
    episode = EpisodeData.open(episode_dir)
    loaded = load_checkpoint(ckpt)
    task = builtin_task("lamp_replacement")
    offline = run_episode(OnlineEstimator(loaded.model, task, loaded.embeddings_for(task)), episode)

    # Online: the real nodes in separate processes under skillformer-launch, the bag played at 1x.
    summary = tmp_path / "planner.json"
    launch = tmp_path / "parity.yaml"
    from skillformer_ros.demo import READY_TOPICS, demo_launch_spec  # the demo session, test settings

    spec = demo_launch_spec(BAG, ckpt, "lamp_replacement", summary)
    doc = {
        "name": "parity", "env": {"ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}, "exit_grace_s": 20.0,
        "processes": [],
    }
    for proc in spec.processes:
        entry: dict = {"name": proc.name}
        if proc.bag_play is not None:
            entry.update(bag_play={"bag": str(BAG), "wait_for_subscribers": 1, "wait_timeout_s": 60.0,
                                   "wait_for_topics": dict(READY_TOPICS), "delay_s": 3.0},
                         exit_when_done=True)
        else:
            entry.update(module=proc.module, args=list(proc.args), required=proc.required)
            if proc.params_file:
                entry["params_file"] = proc.params_file
            params = dict(proc.params)
            if proc.name == "infer":
                params["queue_size"] = 10_000
            if proc.name == "sync":
                # Parity needs every frame: nothing may be dropped on the way on a slow or loaded machine
                # (the deployed defaults trade that for bounded latency, and count every drop).
                params.update(tactile_reliability="reliable", input_depth=500, output_queue_size=10_000)
            entry["params"] = params
        if proc.name == "planner":
            entry["args"] = ["--json", "--summary", str(summary)]
        doc["processes"].append(entry)
    import yaml

    launch.write_text(yaml.safe_dump(doc))
    out = subprocess.run([sys.executable, "-m", "skillformer_ros.launch", str(launch)], capture_output=True,
                         text=True, timeout=180)
    assert out.returncode == 0, out.stdout[-4000:] + out.stderr[-4000:]
    online = [json.loads(line.split("] ", 1)[1]) for line in out.stdout.splitlines()
              if line.startswith("[planner] {")]
    online = [m for m in online if m["type"] == "progress"]
    assert len(online) >= 0.9 * offline.num_ticks, (len(online), offline.num_ticks)

    by_stamp = {int(s): t for t, s in enumerate(offline.tick_stamps_ns)}
    matched = 0
    for msg in online:
        t = by_stamp.get(msg["stamp_ns"])
        assert t is not None, f"online tick stamped {msg['stamp_ns']} is not an offline tick"
        assert msg["tick"] == t  # same tick index: no set was formed differently
        np.testing.assert_allclose(msg["progress"], offline.progress[t], atol=2e-5)
        matched += 1
    assert matched == len(online)
