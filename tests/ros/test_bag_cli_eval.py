"""``skillformer-bag eval`` through ``main([...])``: export roots, bags, perturbations, errors."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from skillformer_core.recordings.annotations import EpisodeAnnotation, SkillInstance, active_skill_indices, progress_targets
from skillformer_core.recordings.dataset import write_episode, write_index
from skillformer_core.model import EncoderConfig, ModelConfig, build_model
from skillformer_core.model.checkpoint import save_checkpoint
from skillformer_core.model.text import SkillEmbeddings
from skillformer_core.recordings.pattern_bags import PatternBagSpec, write_pattern_bag
from skillformer_core.tasks import builtin_task
from skillformer_ros.bag_cli import main

LAMP = builtin_task("lamp_replacement")
T0 = 1_700_000_000_000_000_000


@pytest.fixture(scope="module")
def checkpoint(tmp_path_factory):
    torch.manual_seed(0)
    enc = EncoderConfig(channels=(8, 8, 8, 8))
    config = ModelConfig(d_model=16, n_heads=2, n_layers=1, ff_mult=2, dropout=0.0, memory_slots=1,
                         rgb_encoder=enc, tactile_encoder=enc)
    path = tmp_path_factory.mktemp("ckpt") / "tiny_lamp"
    embeddings = SkillEmbeddings(LAMP.name, LAMP.skill_names, torch.randn(LAMP.num_skills, 384))
    return save_checkpoint(path, build_model(config), {LAMP.name: embeddings}, metadata={"task": LAMP.name})


@pytest.fixture(scope="module")
def export_root(tmp_path_factory):
    root = tmp_path_factory.mktemp("export")
    rng = np.random.default_rng(0)
    metas = []
    for e in range(3):
        ticks = 30
        stamps = (T0 + np.arange(ticks, dtype=np.int64)[:, None] * 40_000_000 + np.array([0, 1, 2]) * 1_000_000)
        tick_stamps = stamps.max(axis=1)
        edges = np.linspace(0, ticks - 1, 6).astype(int)
        skills = tuple(SkillInstance(s.name, s.progress_type, int(tick_stamps[edges[i] + (1 if i else 0)]),
                                     int(tick_stamps[edges[i + 1]])) for i, s in enumerate(LAMP.skills))
        annotation = EpisodeAnnotation(LAMP.name, f"lamp_{e}", skills)
        meta = {"task": LAMP.name, "episode": f"lamp_{e}", "source_bag": "x", "skill_names": list(LAMP.skill_names),
                "num_ticks": ticks, "tick_rate_hz": 25.0, "rgb_size": [64, 48], "tactile_size": [64, 48],
                "ramp_frames": 5, "annotation": annotation.to_dict(), "sync": {}}
        arrays = {name: rng.integers(0, 256, (ticks, 48, 64, 3), dtype=np.uint8)
                  for name in ("rgb", "tactile_left", "tactile_right")}
        arrays.update(stamps_ns=stamps.astype(np.int64), tick_stamps_ns=tick_stamps.astype(np.int64),
                      targets=progress_targets(annotation, LAMP, tick_stamps),
                      active=active_skill_indices(annotation, LAMP, tick_stamps))
        write_episode(root, meta, arrays)
        metas.append({"format": "skillformer.episode", "version": 1, **meta})
    write_index(root, metas, test_fraction=1.0)  # every episode in the test split
    return root


def test_eval_export_root_writes_reports(checkpoint, export_root, tmp_path, capsys) -> None:
    out = tmp_path / "eval"
    code = main(["eval", "--checkpoint", str(checkpoint), "--data", str(export_root), "--out", str(out),
                 "--plots", "1", "--max-episodes", "2", "--quiet"])
    assert code == 0
    printed = capsys.readouterr().out
    assert "| Metric | reach bulb |" in printed and "report.json" in printed
    report = json.loads((out / "report.json").read_text())
    assert report["num_episodes"] == 2 and report["label"] == "tiny_lamp"
    assert report["checkpoint"] == str(checkpoint) and report["checkpoint_metadata"] == {"task": LAMP.name}
    assert report["active_source"] == "tracker" and report["memory_capacity"] == 1
    assert sorted(p.name for p in (out / "plots").iterdir()) == ["lamp_0.png"]
    assert (out / "report.md").read_text().count("| Pearson r |") == 1


def test_eval_json_oracle_and_perturbation(checkpoint, export_root, tmp_path, capsys) -> None:
    out = tmp_path / "eval"
    assert main(["eval", "--checkpoint", str(checkpoint), "--data", str(export_root), "--out", str(out),
                 "--plots", "0", "--active-source", "oracle", "--perturb", "blur:7", "--max-episodes", "2",
                 "--json", "--quiet"]) == 0
    summary = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert summary["episodes"] == 2 and summary["task"] == LAMP.name
    assert summary["overall"]["mse"]["count"] == 10
    report = json.loads((out / "report.json").read_text())
    assert report["perturbation"] == "blur:7" and report["active_source"] == "oracle"
    assert not (out / "plots").exists()


def test_eval_exports_bags_first(checkpoint, tmp_path, capsys) -> None:
    bags = tmp_path / "bags"
    spec = PatternBagSpec(episode="lamp_bag_0", duration_s=1.2, rgb_size=(128, 96), tactile_size=(64, 48), seed=3)
    write_pattern_bag(bags / "lamp_bag_0", spec)
    out = tmp_path / "eval"
    keep = tmp_path / "exported"
    assert main(["eval", "--checkpoint", str(checkpoint), "--data", str(bags), "--out", str(out),
                 "--plots", "0", "--export-dir", str(keep), "--quiet", "--json"]) == 0
    report = json.loads((out / "report.json").read_text())
    assert report["num_episodes"] == 1 and report["episodes"][0]["episode"] == "lamp_bag_0"
    assert report["episodes"][0]["num_ticks"] >= 25  # ~1.2 s at the 25 Hz tactile rate, minus drops
    exported = np.load(keep / "lamp_bag_0" / "rgb.npy", mmap_mode="r")
    assert exported.shape[1:] == (48, 64, 3)  # exported straight at the model's input size


def test_eval_errors_are_one_line_with_status_2(checkpoint, export_root, tmp_path, capsys) -> None:
    assert main(["eval", "--checkpoint", str(tmp_path / "nope"), "--data", str(export_root),
                 "--out", str(tmp_path / "o"), "--quiet"]) == 2
    assert "not a checkpoint" in capsys.readouterr().err
    assert main(["eval", "--checkpoint", str(checkpoint), "--data", str(export_root), "--out", str(tmp_path / "o"),
                 "--perturb", "warp:3", "--quiet"]) == 2
    assert "unknown perturbation 'warp'" in capsys.readouterr().err
    assert main(["eval", "--checkpoint", str(checkpoint), "--data", str(export_root), "--out", str(tmp_path / "o"),
                 "--task", "bottle_capping", "--quiet"]) == 2
    assert "bottle_capping" in capsys.readouterr().err
    assert main(["eval", "--checkpoint", str(checkpoint), "--data", str(export_root), "--out", str(tmp_path / "o"),
                 "--split", "train", "--quiet"]) == 2
    err = capsys.readouterr().err
    assert f"the 'train' split of {export_root} is empty: all 3 episode(s) (lamp_0, lamp_1, lamp_2) are in 'test'" in err
    assert "--test-episodes NAME_OR_PATTERN" in err  # and how to choose one
    assert main(["eval", "--checkpoint", str(checkpoint), "--data", str(export_root), "--out", str(tmp_path / "o"),
                 "--test-episodes", "lamp_9", "--quiet"]) == 2
    assert "test episode name(s) ['lamp_9'] match no episode" in capsys.readouterr().err


def test_eval_named_episodes_and_predictions_as_mcap(checkpoint, export_root, tmp_path, capsys) -> None:
    out = tmp_path / "eval"
    assert main(["eval", "--checkpoint", str(checkpoint), "--data", str(export_root), "--out", str(out), "--plots", "0",
                 "--test-episodes", "lamp_[02]", "--mcap", str(tmp_path / "mcap"), "--quiet", "--json"]) == 0
    summary = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert summary["episodes"] == 2 and summary["task"] == LAMP.name  # the checkpoint's task, no --task
    assert summary["mcap"] == [str(tmp_path / "mcap" / f"lamp_{i}.skillformer.mcap") for i in (0, 2)]
    report = json.loads((out / "report.json").read_text())
    assert [e["episode"] for e in report["episodes"]] == ["lamp_0", "lamp_2"]
    assert report["prediction_mcaps"] == summary["mcap"]
    from mcap.reader import make_reader

    with open(summary["mcap"][0], "rb") as fh:
        counts = make_reader(fh).get_summary().statistics.channel_message_counts
    assert sum(counts.values()) == 30 + len(report["episodes"][0]["events"])  # a message per tick, plus events


def test_eval_flags_a_constant_model(export_root, tmp_path, capsys) -> None:
    # A model whose output barely depends on its input (the head's last layer scaled to 1e-4, bias 0.3),
    # as an undertrained one: Pearson r of such a curve measures its wiggle; the report says so.
    torch.manual_seed(0)
    enc = EncoderConfig(channels=(8, 8, 8, 8))
    model = build_model(ModelConfig(d_model=16, n_heads=2, n_layers=1, ff_mult=2, dropout=0.0, memory_slots=1,
                                    rgb_encoder=enc, tactile_encoder=enc))
    with torch.no_grad():
        model.head[2].weight.mul_(1e-4)
        model.head[2].bias.fill_(0.3)
    embeddings = SkillEmbeddings(LAMP.name, LAMP.skill_names, torch.randn(LAMP.num_skills, 384))
    path = save_checkpoint(tmp_path / "flat", model, {LAMP.name: embeddings}, metadata={"task": LAMP.name})
    out = tmp_path / "eval"
    assert main(["eval", "--checkpoint", str(path), "--data", str(export_root), "--out", str(out), "--plots", "0",
                 "--quiet"]) == 0
    captured = capsys.readouterr()
    report = json.loads((out / "report.json").read_text())
    flagged = report["constant_predictions"]
    assert flagged["pairs"] == 15 and flagged["all_skills"] and flagged["per_skill"] == dict.fromkeys(LAMP.skill_names, 3)
    stds = [e["prediction_std"] for e in flagged["episodes"]]
    assert max(stds) < 1e-3 and max(stds) > 0.0  # nearly, not exactly, constant
    assert report["aggregate"]["overall"]["pearson_r"]["count"] == 0  # every r left out
    assert "**Warning: near-constant predictions.** 15 of 15 (episode, skill) pairs" in (out / "report.md").read_text()
    assert "warning: 15 of 15 (episode, skill) pairs whose target moves have a (nearly) constant" in captured.err


def test_eval_engines_agree_and_are_recorded(checkpoint, export_root, tmp_path, capsys) -> None:
    reports = {}
    for engine in ("torch", "onnxruntime"):
        out = tmp_path / engine
        assert main(["eval", "--checkpoint", str(checkpoint), "--data", str(export_root), "--out", str(out),
                     "--plots", "0", "--max-episodes", "1", "--engine", engine, "--onnx-cache-dir",
                     str(tmp_path / "onnx"), "--quiet", "--json"]) == 0
        reports[engine] = json.loads((out / "report.json").read_text())
        assert reports[engine]["environment"]["engine"] == engine
        curves = np.load(out / "predictions" / "lamp_0.npz")
        reports[engine]["progress"] = curves["progress"]
    np.testing.assert_allclose(reports["onnxruntime"]["progress"], reports["torch"]["progress"], atol=1e-4)
    from skillformer_core.engine.onnx_cache import checkpoint_key

    assert (tmp_path / "onnx" / checkpoint_key(checkpoint)[:16] / "rgb_encoder.onnx").is_file()  # the given cache
    # A precision only torch runs selects torch when no engine is named, and says so.
    assert main(["eval", "--checkpoint", str(checkpoint), "--data", str(export_root), "--out", str(tmp_path / "bf"),
                 "--plots", "0", "--max-episodes", "1", "--precision", "mixed", "--quiet", "--json"]) == 0
    assert "bf16 run with engine torch" in capsys.readouterr().err
    assert json.loads((tmp_path / "bf" / "report.json").read_text())["environment"]["engine"] == "torch"
    assert main(["eval", "--checkpoint", str(checkpoint), "--data", str(export_root), "--out", str(tmp_path / "x"),
                 "--engine", "onnxruntime", "--precision", "mixed", "--quiet"]) == 2
    assert "needs engine: torch" in capsys.readouterr().err


def test_export_onnx_command(checkpoint, tmp_path, capsys) -> None:
    cache = tmp_path / "cache"
    assert main(["export-onnx", str(checkpoint), "--cache-dir", str(cache)]) == 0
    first = capsys.readouterr().out.splitlines()
    assert [line.rsplit("/", 1)[1] for line in first] == [
        "rgb_encoder.onnx: exported (not exported yet)", "tactile_encoder.onnx: exported (not exported yet)",
        "fusion_s5_k1.onnx: exported (not exported yet)"]
    assert main(["export-onnx", str(checkpoint), "--cache-dir", str(cache)]) == 0
    assert all(line.endswith(": reused") for line in capsys.readouterr().out.splitlines())


def test_eval_scores_the_rewind_baseline(export_root, tmp_path, capsys) -> None:
    from tests.factories import tiny_rewind_checkpoint

    ckpt = tiny_rewind_checkpoint(tmp_path / "rewind_lamp", "lamp_replacement")
    out = tmp_path / "rw"
    assert main(["eval", "--checkpoint", str(ckpt), "--data", str(export_root), "--out", str(out), "--json",
                 "--plots", "0"]) == 0
    summary = json.loads(capsys.readouterr().out)
    report = json.loads((out / "report.json").read_text())
    assert summary["episodes"] == 3 and report["active_source"] == "none" and report["memory_capacity"] == 0
    assert report["aggregate"]["overall"]["mse"]["mean"] >= 0.0
