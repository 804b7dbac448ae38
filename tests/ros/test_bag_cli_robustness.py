"""``skillformer-bag robustness`` through ``main([...])``: several checkpoints, subsets, resume, errors."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest
import torch

from skillformer_core.engine import DEFAULT_ENGINE
from skillformer_core.recordings.dataset import open_dataset
from skillformer_core.evaluation.run import evaluate
from skillformer_core.model import EncoderConfig, SkillEmbeddings, save_checkpoint
from skillformer_core.model.rewind import ReWiNDModel, RewindConfig
from skillformer_core.tasks import builtin_task
from skillformer_ros.bag_cli import main

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from factories import tiny_checkpoint, tiny_export  # noqa: E402

LAMP = builtin_task("lamp_replacement")


@pytest.fixture(scope="module")
def export_root(tmp_path_factory):
    root = tmp_path_factory.mktemp("export")
    return tiny_export(root, episodes=3, ticks=20)


@pytest.fixture(scope="module")
def checkpoints_dir(tmp_path_factory):
    root = tmp_path_factory.mktemp("checkpoints")
    tiny_checkpoint(root / "cpu_lamp_replacement", seed=0)
    tiny_checkpoint(root / "cpu_lamp_replacement_vision_only", seed=1, use_tactile=False)
    tiny_checkpoint(root / "cpu_bottle_capping", seed=2)  # another task: not picked up
    # The ReWiND clip baseline: discovered and perturbed through the hooks a clip model has.
    torch.manual_seed(0)
    config = RewindConfig(image_encoder=EncoderConfig(channels=(8, 16), norm_groups=4, freeze=True), d_model=32,
                          n_heads=2, n_layers=1, dropout=0.0, max_frames=4)
    emb = torch.nn.functional.normalize(torch.randn(LAMP.num_skills, 384), dim=1)
    save_checkpoint(root / "rewind_lamp_replacement", ReWiNDModel(config, load_pretrained=False),
                    skill_embeddings=[SkillEmbeddings(LAMP.name, LAMP.skill_names, emb)],
                    metadata={"rewind": {"clip_frames": 3, "frame_stride": 2}})
    return root


def test_suite_subset_of_discovered_checkpoints(checkpoints_dir, export_root, tmp_path, capsys) -> None:
    out = tmp_path / "robust"
    code = main(["robustness", "--checkpoints-dir", str(checkpoints_dir), "--data", str(export_root),
                 "--out", str(out), "--max-episodes", "2", "--perturb", "blur:7", "tactile_blackout", "--quiet",
                 "--threads", "1"])
    assert code == 0
    captured = capsys.readouterr()
    printed = captured.out
    assert "| perturbation | SkillFormer | Vision Only | ReWiND |" in printed and "radar_lamp_replacement.png" in printed
    data = json.loads((out / "robustness.json").read_text())
    assert data["perturbations"] == ["clean", "blur:7", "tactile_blackout"]
    assert [m["label"] for m in data["models"]] == ["SkillFormer", "Vision Only", "ReWiND"]
    # ReWiND sees no touch: tactile blackout leaves it as it is; blurring its only input changes it.
    rewind = data["cells"]["ReWiND"]
    assert rewind["tactile_blackout"]["mse"] == rewind["clean"]["mse"]
    assert rewind["blur:7"]["mse"] != rewind["clean"]["mse"]
    assert data["episodes"] == ["lamp_0", "lamp_1"]
    episodes = open_dataset(export_root, "test")[:2]
    # The suite runs the default engine, as skillformer-bag eval does: its cells are that engine's evaluations.
    plain = evaluate(str(checkpoints_dir / "cpu_lamp_replacement"), episodes,
                     engine=DEFAULT_ENGINE).aggregate.overall["mse"]
    assert data["cells"]["SkillFormer"]["clean"]["overall"]["mse"] == plain.to_dict()
    # Vision only never sees touch: blacking it out changes nothing.
    vision = data["cells"]["Vision Only"]
    assert vision["tactile_blackout"]["mse"] == vision["clean"]["mse"]
    assert (out / "radar_lamp_replacement.png").read_bytes()[:4] == b"\x89PNG"
    assert sorted(p.name for p in (out / "cells" / "SkillFormer").iterdir()) == [
        "blur_7.json", "clean.json", "tactile_blackout.json"]
    assert not [p for p in out.rglob("*.tmp")]


def test_explicit_checkpoints_labels_resume_and_json(checkpoints_dir, export_root, tmp_path, capsys) -> None:
    out = tmp_path / "robust"
    args = ["robustness", "--checkpoint", str(checkpoints_dir / "cpu_lamp_replacement"), "--label", "full",
            "--checkpoint", str(checkpoints_dir / "cpu_lamp_replacement_vision_only"), "--label", "vision",
            "--data", str(export_root), "--out", str(out), "--max-episodes", "1", "--perturb", "hflip",
            "--quiet", "--json", "--no-radar"]
    assert main(args) == 0
    first = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert first["models"] == ["full", "vision"] and first["episodes"] == 1 and "radar" not in first["files"]
    assert set(first["overall_mse"]["full"]) == {"clean", "hflip"}
    stamp = (out / "cells" / "full" / "hflip.json").stat().st_mtime_ns
    assert main(args + ["--resume"]) == 0
    second = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert second["overall_mse"] == first["overall_mse"]
    assert (out / "cells" / "full" / "hflip.json").stat().st_mtime_ns == stamp  # reused, not recomputed


def test_errors_are_one_line_with_status_2(checkpoints_dir, export_root, tmp_path, capsys) -> None:
    ckpt = str(checkpoints_dir / "cpu_lamp_replacement")
    base = ["--data", str(export_root), "--out", str(tmp_path / "o"), "--quiet"]
    assert main(["robustness", "--checkpoint", ckpt, "--perturb", "warp:3", *base]) == 2
    assert "unknown perturbation 'warp'" in capsys.readouterr().err
    assert main(["robustness", "--checkpoint", ckpt, "--label", "a", "--label", "b", *base]) == 2
    assert "--label given 2 times" in capsys.readouterr().err
    assert main(["robustness", *base]) == 2
    assert "at least one --checkpoint" in capsys.readouterr().err
    assert main(["robustness", "--checkpoints-dir", str(tmp_path), *base]) == 2
    assert "no cpu_lamp_replacement" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()  # nothing written before the inputs are checked
