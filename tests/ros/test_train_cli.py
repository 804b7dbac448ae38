"""``skillformer-train`` end to end on a tiny export: train, stop, resume, the final model, error lines."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch
import yaml

from skillformer_core.recordings.annotations import EpisodeAnnotation, SkillInstance, active_skill_indices, progress_targets
from skillformer_core.recordings.dataset import split_of, write_episode, write_index
from skillformer_core.model.checkpoint import load_checkpoint
from skillformer_core.tasks import builtin_task
from skillformer_ros.train_cli import main, parse_overrides

TICK_NS = 40_000_000


def _export(root: Path, episodes: int = 2, ticks: int = 30) -> Path:
    """A minimal lamp_replacement export: the five skills in order over ``ticks`` ticks, 16x12 frames."""
    task = builtin_task("lamp_replacement")
    rng = np.random.default_rng(0)
    metas, made, candidate = [], 0, 0
    while made < episodes:
        name = f"cli_{candidate:03d}"
        candidate += 1
        if split_of(name) != "train":
            continue
        made += 1
        bounds = np.linspace(0, ticks, task.num_skills + 1).astype(int)
        ann = EpisodeAnnotation(task.name, name, tuple(
            SkillInstance(s.name, s.progress_type, int(bounds[i]) * TICK_NS, int(bounds[i + 1] - 1) * TICK_NS)
            for i, s in enumerate(task.skills)))
        stamps = np.arange(ticks, dtype=np.int64) * TICK_NS
        frames = lambda: rng.integers(0, 255, size=(ticks, 12, 16, 3), dtype=np.uint8)  # noqa: E731
        meta = {"task": task.name, "episode": name, "source_bag": name, "skill_names": list(task.skill_names),
                "num_ticks": ticks, "tick_rate_hz": 25.0, "rgb_size": [16, 12], "tactile_size": [16, 12],
                "ramp_frames": 5, "annotation": ann.to_dict(), "sync": {}}
        write_episode(root, meta, {
            "rgb": frames(), "tactile_left": frames(), "tactile_right": frames(),
            "stamps_ns": np.repeat(stamps[:, None], 3, axis=1), "tick_stamps_ns": stamps,
            "targets": progress_targets(ann, task, stamps), "active": active_skill_indices(ann, task, stamps)})
        metas.append(meta)
    write_index(root, metas)
    return root


@pytest.fixture()
def tiny_config(tmp_path: Path) -> Path:
    encoder = {"kind": "conv", "image_size": [16, 12], "channels": [8, 8], "norm_groups": 4}
    config = {
        "task": "lamp_replacement", "data": str(_export(tmp_path / "export")), "out": str(tmp_path / "run"),
        "model": {"d_model": 16, "n_heads": 2, "n_layers": 1, "ff_mult": 2, "rgb_horizon": 2, "rgb_stride": 2,
                  "tactile_horizon": 2, "tactile_stride": 1, "rgb_encoder": encoder, "tactile_encoder": encoder},
        "batch_size": 4, "stage1_epochs": 1, "stage2_epochs": 1, "samples_per_epoch": 8, "num_threads": 1,
        "progress_bar": False, "checkpoint_every": 1,
    }
    path = tmp_path / "tiny.yaml"
    path.write_text(yaml.safe_dump(config))
    return path


def test_train_stop_resume_and_final_model(tiny_config: Path, tmp_path: Path, capsys) -> None:
    previous = torch.get_num_threads()
    try:
        assert main(["--config", str(tiny_config), "--max-steps", "3"]) == 0
        stopped = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
        assert stopped["steps"] == 3 and not stopped["finished"] and stopped["model"] is None
        assert main(["--config", str(tiny_config)]) == 2  # checkpoints exist: refuse to start over silently
        assert "already holds checkpoints" in capsys.readouterr().err
        assert main(["--config", str(tiny_config), "--resume", "--set", "log_every=1"]) == 0
        done = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
        assert done["finished"] and done["steps"] == 4 and done["epochs"] == 2
        loaded = load_checkpoint(done["model"])
        assert loaded.model_type == "skillformer" and loaded.metadata["global_step"] == 4
        assert list(loaded.skill_embeddings) == ["lamp_replacement"]
        assert main(["--config", str(tiny_config), "--overwrite", "--set", "stage2_epochs=0"]) == 0
        assert json.loads(capsys.readouterr().out.strip().splitlines()[-1])["steps"] == 2
        assert yaml.safe_load((tmp_path / "run" / "config.yaml").read_text())["stage2_epochs"] == 0
    finally:
        torch.set_num_threads(previous)


def test_errors_are_one_line_with_status_2(tiny_config: Path, capsys) -> None:
    assert main(["--config", str(tiny_config), "--set", "batch_size=0"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("skillformer-train: error:") and "batch_size must be an integer >= 1, got 0" in err
    assert len(err.splitlines()) == 1
    assert main(["--config", str(tiny_config), "--data", str(tiny_config.parent / "nowhere")]) == 2
    assert "index.json" in capsys.readouterr().err
    assert main(["--config", str(tiny_config), "--set", "noequals"]) == 2
    assert "expected KEY=VALUE" in capsys.readouterr().err


def test_parse_overrides() -> None:
    assert parse_overrides(["a.b=1", "a.c=[1, 2]", "d=x", "e=null"]) == {"a": {"b": 1, "c": [1, 2]}, "d": "x",
                                                                        "e": None}


def test_init_config_for_a_new_task_then_train(tmp_path: Path, capsys, monkeypatch) -> None:
    monkeypatch.chdir(tmp_path)
    export = _export(tmp_path / "export")
    task = tmp_path / "my_lamp.yaml"  # a task file of one's own (the lamp graph under another path)
    task.write_text(yaml.safe_dump(builtin_task("lamp_replacement").to_dict()))
    argv = ["--init-config", "my_train.yaml", "--task", str(task), "--data", str(export),
            "--set", "model.d_model=16", "--set", "model.n_heads=2", "--set", "model.n_layers=1",
            "--set", "model.rgb_encoder={kind: conv, image_size: [16, 12], channels: [8, 8], norm_groups: 4}",
            "--set", "model.tactile_encoder={kind: conv, image_size: [16, 12], channels: [8, 8], norm_groups: 4, "
                     "init_weights: null, init_weights_sha256: null, freeze: false}",
            "--set", "batch_size=4", "--set", "stage1_epochs=1", "--set", "stage2_epochs=0", "--set", "encoder_epochs=0",
            "--set", "samples_per_epoch=8", "--set", "progress_bar=false", "--set", "precision=fp32"]
    assert main(argv) == 0
    written = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert written == {"config": "my_train.yaml", "task": str(task), "data": str(export),
                       "out": "artifacts/runs/my_train", "episodes": {"train": 2, "test": 0}}
    text = (tmp_path / "my_train.yaml").read_text()
    assert text.startswith("# Training config for task") and "skillformer-train --config my_train.yaml" in text
    config = yaml.safe_load(text)
    assert "base" not in config and config["model"]["d_model"] == 16 and config["lr"] == 5.0e-4  # the CPU default's
    assert main(argv) == 2 and "exists already; --force replaces it" in capsys.readouterr().err
    assert main(["--init-config", "x.yaml", "--task", str(task)]) == 2
    assert "--init-config needs --data" in capsys.readouterr().err
    previous = torch.get_num_threads()
    try:
        assert main(["--config", "my_train.yaml"]) == 0
    finally:
        torch.set_num_threads(previous)
    done = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert done["finished"] and done["steps"] == 2 and done["model"] == "artifacts/runs/my_train/model"
    loaded = load_checkpoint(done["model"])
    assert loaded.metadata["task_spec"] == builtin_task("lamp_replacement").to_dict()


def test_an_empty_split_is_refused_before_training(tiny_config: Path, tmp_path: Path, capsys) -> None:
    # Every episode of the tiny export is in "train"; evaluating during training needs a test split.
    assert main(["--config", str(tiny_config), "--set", "eval.every_epochs=1"]) == 2
    err = capsys.readouterr().err
    assert "(eval.every_epochs > 0): the 'test' split of" in err and "is empty: all 2 episode(s)" in err
    assert "--test-episodes NAME_OR_PATTERN" in err
    assert main([]) == 2 and "give --config CONFIG" in capsys.readouterr().err
