"""README "Training on your own recordings", step by step, through the console scripts only.

A lab writes a two-skill task YAML that is no built-in task, records three annotated demonstrations
(one with two frames its GelSight driver garbled), picks them as a folder of symbolic links, and then:
``skillformer-bag info`` -> ``skillformer-bag export`` -> ``skillformer-train --init-config`` and
``--config`` (a tiny budget) -> ``skillformer-bag eval`` (with the predictions as an MCAP file beside
the recording) -> ``skillformer-infer`` on a recording (under ``skillformer-launch``, with the shipped
``config/nodes/infer.yaml``). No Python call, no task given to eval or infer: the checkpoint carries its
task graph. Every step's real output is checked. The README section is written against this test.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from own_task import TASK, write_recording, write_task  # noqa: E402

pytestmark = [pytest.mark.ros, pytest.mark.slow]

REPO = Path(__file__).resolve().parents[2]
BIN = Path(sys.executable).parent
TASK_FILE = "tasks/grasp_squeeze.yaml"
EXPORT = "data/export/grasp_squeeze"
RUN = "artifacts/runs/grasp_squeeze"
#: A tiny model at the 16x12 export size, so that training takes seconds (the README uses the defaults).
TINY = ["--set", "model.d_model=16", "--set", "model.n_heads=2", "--set", "model.n_layers=1", "--set", "model.ff_mult=2",
        "--set", "model.rgb_encoder={kind: conv, image_size: [16, 12], channels: [8, 8], norm_groups: 4}",
        "--set", "model.tactile_encoder={kind: conv, image_size: [16, 12], channels: [8, 8], norm_groups: 4, "
                 "init_weights: null, init_weights_sha256: null, freeze: false}",
        "--set", "encoder_epochs=1", "--set", "model.tactile_horizon=3", "--set", "model.tactile_stride=1", "--set", "model.rgb_stride=2",
        "--set", "batch_size=8", "--set", "stage1_epochs=1", "--set", "stage2_epochs=2",
        "--set", "samples_per_epoch=48", "--set", "lr=0.003", "--set", "encoder_lr=0.003",
        "--set", "warmup_steps=0", "--set", "event_refresh_every=1", "--set", "progress_bar=false",
        "--set", "precision=fp32", "--set", "device=cpu"]


def _run(cwd: Path, *argv: str, timeout: float = 600) -> subprocess.CompletedProcess:
    """A console script of this venv, run in ``cwd`` as a user would."""
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    return subprocess.run([str(BIN / argv[0]), *argv[1:]], cwd=cwd, capture_output=True, text=True,
                          timeout=timeout, env=env)


def _last_json(text: str) -> dict:
    return json.loads(text.strip().splitlines()[-1])


@pytest.fixture(scope="module")
def lab(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The lab's folder: the task YAML, three recordings, and the picked ones as symbolic links."""
    lab = tmp_path_factory.mktemp("lab")
    write_task(lab / TASK_FILE)
    for i in range(3):
        write_recording(lab / "recordings" / f"ep_{i}", f"ep_{i}", seed=i, bad_frames=(10, 11) if i == 1 else ())
    (lab / "picked").mkdir()
    for i in range(3):
        (lab / "picked" / f"ep_{i}").symlink_to(lab / "recordings" / f"ep_{i}")
    return lab


def test_own_task_from_yaml_to_deployed_checkpoint(lab: Path) -> None:
    # 1. info: every annotation checked against the task YAML, as export will check it.
    info = _run(lab, "skillformer-bag", "info", "picked", "--task", TASK_FILE)
    assert info.returncode == 0, info.stderr
    assert info.stdout.count("annotation: valid for task grasp_squeeze") == 3
    assert "annotation: task grasp_squeeze, episode ep_1, 2 skills" in info.stdout
    broken = lab / "broken" / "ep_9"
    shutil.copytree(lab / "recordings" / "ep_0", broken)
    annotation = json.loads((broken / "annotations.json").read_text())
    annotation["skills"][1]["skill"] = "squish ball"
    annotation["skills"][0]["end_ns"] = annotation["skills"][0]["start_ns"] - 1
    (broken / "annotations.json").write_text(json.dumps(annotation))
    bad = _run(lab, "skillformer-bag", "info", "broken/ep_9", "--task", TASK_FILE)
    assert bad.returncode == 2
    assert "annotation: invalid (2 problem(s)):" in bad.stdout
    assert "skills[0] ('grasp ball'): end_ns" in bad.stdout and "skills[1] ('squish ball'): unknown skill" in bad.stdout
    assert "invalid annotation in 1 of 1 recording(s)" in bad.stderr

    # 2. export: the garbled frames fail their recording, naming each; --on-bad-frame skip keeps it.
    export = ["skillformer-bag", "export", "picked", "--task", TASK_FILE, "--out", EXPORT, "--rgb-size", "16x12",
              "--tactile-size", "16x12", "--workers", "1", "--no-progress"]
    failed = _run(lab, *export)
    assert failed.returncode == 2
    assert "1 of 3 bags failed to export" in failed.stderr and "2 bad frame(s)" in failed.stderr
    assert "/gsmini_left/image_raw message 10: image encoding 'yuv422'" in failed.stderr
    assert "/gsmini_left/image_raw message 11:" in failed.stderr
    done = _run(lab, *export, "--on-bad-frame", "skip", "--test-episodes", "ep_2", "--json")
    assert done.returncode == 0, done.stderr
    summary = json.loads(done.stdout)
    assert (summary["exported"], summary["skipped"], summary["bad_frames"]) == (1, 2, 2)  # ep_0, ep_2 resumed
    assert (summary["split"]["train"], summary["split"]["test"]) == (2, 1)
    assert summary["split"]["rule"] == {"kind": "names", "test_fraction": 0.1, "test_episodes": ["ep_2"], "source": None}
    meta = json.loads((lab / EXPORT / "ep_1" / "episode.json").read_text())
    assert meta["task"] == "grasp_squeeze" and meta["skill_names"] == ["grasp ball", "squeeze ball"]
    assert meta["bad_frames"]["policy"] == "skip" and meta["bad_frames"]["count"] == 2
    assert [(b["topic"], b["index"], b["dropped"]) for b in meta["bad_frames"]["frames"]] == [
        ("/gsmini_left/image_raw", 10, "message"), ("/gsmini_left/image_raw", 11, "message")]
    assert meta["num_ticks"] == 48 and meta["sync"]["stats"]["received"] == [50, 48, 50]
    index = json.loads((lab / EXPORT / "index.json").read_text())
    assert {e["episode"]: e["split"] for e in index["episodes"]} == {"ep_0": "train", "ep_1": "train", "ep_2": "test"}

    # 3. train: a self-contained config for the new task, then the run.
    init = _run(lab, "skillformer-train", "--init-config", "grasp_squeeze_train.yaml", "--task", TASK_FILE,
                "--data", EXPORT, "--out", RUN, *TINY)
    assert init.returncode == 0, init.stderr
    assert _last_json(init.stdout) == {"config": "grasp_squeeze_train.yaml", "task": TASK_FILE, "data": EXPORT,
                                       "out": RUN, "episodes": {"train": 2, "test": 1}}
    written = yaml.safe_load((lab / "grasp_squeeze_train.yaml").read_text())
    assert "base" not in written and written["task"] == TASK_FILE and written["model"]["d_model"] == 16
    assert written["schedule"] == "cosine" and written["model"]["text"] == {"kind": "minilm"}  # the CPU default's
    trained = _run(lab, "skillformer-train", "--config", "grasp_squeeze_train.yaml")
    assert trained.returncode == 0, trained.stderr
    result = _last_json(trained.stdout)
    assert result["finished"] and result["steps"] == 18 and result["model"] == f"{RUN}/model"
    assert np.isfinite(result["last_loss"])
    stored = json.loads((lab / RUN / "model" / "config.json").read_text())
    assert stored["metadata"]["task_spec"] == {**TASK, "skills": [
        {"name": "grasp ball", "progress_type": "continuous", "event_threshold": 0.95, "next": "squeeze ball"},
        {"name": "squeeze ball", "progress_type": "discrete", "event_threshold": 0.25}]}
    assert stored["skill_vocabularies"] == {"grasp_squeeze": ["grasp ball", "squeeze ball"]}
    # The mean set rate of the training episodes (ep_1 lost two sets to its bad frames).
    assert stored["metadata"]["tick_rate_hz"] == pytest.approx(25.0, rel=0.05)

    # 4. eval: no --task (the checkpoint's), the held-out episode, predictions beside the recording.
    evaluated = _run(lab, "skillformer-bag", "eval", "--checkpoint", f"{RUN}/model", "--data", EXPORT,
                     "--out", "reports/grasp_squeeze", "--plots", "1", "--mcap", "--quiet", "--json")
    assert evaluated.returncode == 0, evaluated.stderr
    scored = _last_json(evaluated.stdout)
    mcap_path = lab / "recordings" / "ep_2.skillformer.mcap"  # beside the recording (the link resolved)
    assert scored["task"] == "grasp_squeeze" and scored["episodes"] == 1 and scored["mcap"] == [str(mcap_path)]
    report = json.loads((lab / "reports/grasp_squeeze/report.json").read_text())
    assert report["task"]["name"] == "grasp_squeeze" and [e["episode"] for e in report["episodes"]] == ["ep_2"]
    assert report["episodes"][0]["num_ticks"] == 50 and report["memory_capacity"] == 1
    assert report["constant_predictions"]["threshold_std"] == 1e-3
    mse = [report["episodes"][0]["metrics"][s]["mse"] for s in ("grasp ball", "squeeze ball")]
    assert all(0.0 <= m <= 4.0 for m in mse)
    assert (lab / "reports/grasp_squeeze/plots/ep_2.png").stat().st_size > 1000
    curves = np.load(lab / "reports/grasp_squeeze/predictions/ep_2.npz")
    _check_mcap(mcap_path, curves, report)
    wrong = _run(lab, "skillformer-bag", "eval", "--checkpoint", f"{RUN}/model", "--data", EXPORT, "--out", "r2",
                 "--task", "lamp_replacement", "--quiet")
    assert wrong.returncode == 2 and "was not trained on task 'lamp_replacement'" in wrong.stderr
    assert "grasp_squeeze: ['grasp ball', 'squeeze ball']" in wrong.stderr

    # 5. deploy: skillformer-infer with the shipped params file and only the checkpoint changed.
    launch = {
        "name": "own_task",
        "exit_grace_s": 2.0,
        "processes": [
            {"name": "infer", "command": "skillformer-infer", "params_file": str(REPO / "config/nodes/infer.yaml"),
             "params": {"checkpoint": f"{RUN}/model", "input_mode": "in_process"}, "required": True},
            {"name": "planner", "command": "skillformer-planner-example",
             "args": ["--every", "10", "--summary", "planner.json"]},
            {"name": "player", "bag_play": {"bag": "picked/ep_2", "rate": 0.5, "wait_for_subscribers": 1,
                                            "wait_for_topics": {"/skill_progress": 1}, "wait_timeout_s": 120.0,
                                            "delay_s": 3.0},
             "exit_when_done": True},
        ],
    }
    (lab / "deploy.yaml").write_text(yaml.safe_dump(launch, sort_keys=False))
    deployed = _run(lab, "skillformer-launch", "deploy.yaml", timeout=400)
    log = deployed.stdout + deployed.stderr
    assert deployed.returncode == 0, log[-4000:]
    assert "task grasp_squeeze (2 skills, K=1) from artifacts/runs/grasp_squeeze/model" in log
    planner = json.loads((lab / "planner.json").read_text())
    assert planner["skills"] == ["grasp ball", "squeeze ball"]
    # Every published tick is one of the recording's 50 sets; on a loaded machine the node drops (and
    # counts) the sets it cannot estimate in time, as deployed, so how many arrive depends on the load.
    assert 5 <= planner["progress_messages"] <= 50


def _check_mcap(path: Path, curves: np.lib.npyio.NpzFile, report: dict) -> None:
    """The MCAP holds one SkillProgress per tick, equal to the evaluation's curves, on the sensor clock,
    and the report's events; it decodes with the mcap reader and its embedded schemas alone."""
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    progress, events = [], []
    with open(path, "rb") as fh:
        reader = make_reader(fh, decoder_factories=[DecoderFactory()])
        schemas = {s.name: s.encoding for s in reader.get_summary().schemas.values()}
        assert schemas == {"skillformer_msgs/msg/SkillProgress": "ros2msg", "skillformer_msgs/msg/SkillEvent": "ros2msg"}
        for _schema, channel, message, msg in reader.iter_decoded_messages():
            (progress if channel.topic == "/skill_progress" else events).append((message.log_time, msg))
    assert len(progress) == 50
    stamps = [m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec for _, m in progress]
    assert stamps == [int(s) for s in curves["tick_stamps_ns"]] == [t for t, _ in progress]
    assert np.array_equal(np.array([m.progress for _, m in progress], dtype=np.float32), curves["progress"])
    first = progress[0][1]
    assert (first.task, list(first.skill_names), list(first.progress_types)) == (
        "grasp_squeeze", ["grasp ball", "squeeze ball"], [0, 1])
    assert [m.tick for _, m in progress] == list(range(50))
    assert [m.active_skill_index for _, m in progress] == [int(a) for a in curves["active"]]
    expected = report["episodes"][0]["events"]
    assert [(m.skill, m.tick, m.outcome) for _, m in events] == [(e["skill"], e["tick"], e["outcome"]) for e in expected]
