"""``python -m skillformer_ros.results``: every shipped kind of checkpoint is found and evaluated the way
it was trained -- the K=1 ablation with one memory slot, the ReWiND baseline through its causal clips --
and lands in one combined table with its training cost."""

from __future__ import annotations

import json

import pytest
import torch

from skillformer_core.dataset import open_dataset
from skillformer_core.evaluation import evaluate
from skillformer_core.model import EncoderConfig, SkillEmbeddings, save_checkpoint
from skillformer_core.model.rewind import ReWiNDModel, RewindConfig
from skillformer_core.tasks import builtin_task
from skillformer_ros import results
from tests.factories import tiny_checkpoint, tiny_export


def _rewind_checkpoint(path, task_name: str):
    torch.manual_seed(0)
    config = RewindConfig(image_encoder=EncoderConfig(channels=(8, 16), norm_groups=4, freeze=True), d_model=32,
                          n_heads=2, n_layers=1, dropout=0.0, max_frames=4)
    task = builtin_task(task_name)
    emb = torch.nn.functional.normalize(torch.randn(task.num_skills, 384), dim=1)
    save_checkpoint(path, ReWiNDModel(config, load_pretrained=False),
                    skill_embeddings=[SkillEmbeddings(task=task.name, skill_names=task.skill_names, embeddings=emb)],
                    metadata={"rewind": {"clip_frames": 3, "frame_stride": 2}})
    return path


def test_results_table_covers_k1_and_rewind(tmp_path) -> None:
    data = tmp_path / "export"
    tiny_export(data / "blind_cube_search", "blind_cube_search", episodes=1, ticks=30)
    ckpts = tmp_path / "checkpoints"
    tiny_checkpoint(ckpts / "cpu_blind_cube_search", seed=1)
    tiny_checkpoint(ckpts / "cpu_blind_cube_search_k1", seed=2, memory_slots=1)
    _rewind_checkpoint(ckpts / "rewind_blind_cube_search", "blind_cube_search")
    (ckpts / "cpu_blind_cube_search" / "train_cost.json").write_text(
        json.dumps({"config": "cpu_blind_cube_search", "train_seconds": 600, "step": "step_00001152"}))
    (tmp_path / "checkpoints" / "not_a_model").mkdir()

    found = results.discover(ckpts)
    assert [(t, label) for t, label, _ in found] == [
        ("blind_cube_search", "SkillFormer"), ("blind_cube_search", "SkillFormer (K=1)"),
        ("blind_cube_search", "ReWiND")]

    out = tmp_path / "results"
    assert results.main(["--checkpoints", str(ckpts), "--data", str(data), "--out", str(out), "--plots", "0"]) == 0
    doc = json.loads((out / "results.json").read_text())
    rows = doc["tasks"]["blind_cube_search"]
    assert set(rows) == {"SkillFormer", "SkillFormer (K=1)", "ReWiND"}
    markdown = (out / "results.md").read_text()
    assert "| ReWiND | Delay@0.9 (ticks)" in markdown and "| SkillFormer (K=1) |" in markdown
    assert "| blind_cube_search | SkillFormer | 1152 | 10.0 min |" in markdown
    summary = (out / "summary.md").read_text()
    assert "| blind cube search | SkillFormer (K=1) |" in summary and "| 1152 steps, 10.0 min |" in summary
    # The active-skill column: the tracker's agreement for window models, none for ReWiND (no tracker).
    agreement = rows["SkillFormer"]["tracking"]["agreement"]
    assert 0.0 <= agreement <= 1.0 and f"| {agreement:.2f} | 1152 steps, 10.0 min |" in summary
    assert rows["ReWiND"]["tracking"]["agreement"] is None
    assert [line for line in summary.splitlines() if "| ReWiND |" in line][0].endswith("| – | – |")

    # The K=1 checkpoint ran with one slot (min(task K, model slots)); the figures are the plain evaluation's.
    episodes = open_dataset(data / "blind_cube_search", split="test")
    k1 = evaluate(ckpts / "cpu_blind_cube_search_k1", episodes)
    assert k1.memory_capacity == 1
    mse = rows["SkillFormer (K=1)"]["aggregate"]["overall"]["mse"]["mean"]
    assert abs(mse - k1.aggregate.overall["mse"].mean) < 1e-9
    rewind = evaluate(ckpts / "rewind_blind_cube_search", episodes)
    # Two worker processes give the same table.
    parallel = tmp_path / "parallel"
    assert results.main(["--checkpoints", str(ckpts), "--data", str(data), "--out", str(parallel), "--plots", "0",
                         "--workers", "2"]) == 0
    again = json.loads((parallel / "results.json").read_text())["tasks"]["blind_cube_search"]
    assert set(again) == set(rows)
    for label in rows:  # one torch thread in the workers: equal up to float summation order
        for metric in ("mse", "mae", "delay_ticks"):
            assert again[label]["aggregate"]["overall"][metric]["mean"] == pytest.approx(
                rows[label]["aggregate"]["overall"][metric]["mean"], rel=1e-4, abs=1e-6)
    assert rewind.active_source == "none" and rewind.memory_capacity == 0
    assert abs(rows["ReWiND"]["aggregate"]["overall"]["mse"]["mean"] - rewind.aggregate.overall["mse"].mean) < 1e-9
