"""``python -m skillformer_ros.results``: every shipped kind of checkpoint is found and evaluated the way
it was trained -- the K=1 ablation with one memory slot, the ReWiND baseline through its causal clips --
and lands in one combined table with its training cost."""

from __future__ import annotations

import json
from dataclasses import replace

import pytest

from skillformer_core.engine import DEFAULT_ENGINE
from skillformer_core.recordings.dataset import open_dataset
from skillformer_core.evaluation.run import evaluate
from skillformer_ros import results
from tests.factories import tiny_checkpoint, tiny_export, tiny_rewind_checkpoint


def test_results_table_covers_k1_rewind_and_seeds(tmp_path) -> None:
    data = tmp_path / "export"
    tiny_export(data / "blind_cube_search", "blind_cube_search", episodes=1, ticks=30)
    ckpts = tmp_path / "checkpoints"
    tiny_checkpoint(ckpts / "cpu_blind_cube_search", seed=1)
    tiny_checkpoint(ckpts / "cpu_blind_cube_search_seed1", seed=3)
    tiny_checkpoint(ckpts / "cpu_blind_cube_search_k1", seed=2, memory_slots=1)
    tiny_rewind_checkpoint(ckpts / "rewind_blind_cube_search", "blind_cube_search")
    (ckpts / "cpu_blind_cube_search" / "train_cost.json").write_text(
        json.dumps({"config": "cpu_blind_cube_search", "train_seconds": 600, "step": "step_00001152"}))
    (tmp_path / "checkpoints" / "not_a_model").mkdir()
    tiny_checkpoint(ckpts / "cpu_blind_cube_search_typo_seed1", seed=4)  # no such variant: not in the table

    found = results.discover(ckpts)
    assert [(e.task, e.label, e.seed) for e in found] == [
        ("blind_cube_search", "SkillFormer", 0), ("blind_cube_search", "SkillFormer", 1),
        ("blind_cube_search", "SkillFormer (K=1)", 0), ("blind_cube_search", "ReWiND", 0)]

    out = tmp_path / "results"
    assert results.main(["--checkpoints", str(ckpts), "--data", str(data), "--out", str(out), "--plots", "0"]) == 0
    doc = json.loads((out / "results.json").read_text())
    rows = doc["tasks"]["blind_cube_search"]
    assert set(rows) == {"SkillFormer", "SkillFormer (K=1)", "ReWiND"}
    assert rows["SkillFormer"]["active_source"] == "oracle"  # the paper's protocol
    tracker_rows = json.loads((out / "tracker" / "results.json").read_text())["tasks"]["blind_cube_search"]
    assert set(tracker_rows) == {"SkillFormer", "SkillFormer (K=1)"} and tracker_rows["SkillFormer"]["active_source"] == "tracker"
    markdown = (out / "results.md").read_text()
    assert "| ReWiND | Delay@0.9 (ticks)" in markdown and "| SkillFormer (K=1) |" in markdown
    assert "| blind_cube_search | SkillFormer | 0 | 1152 | 10.0 min |" in markdown
    assert (out / "blind_cube_search" / "SkillFormer" / "seed1" / "tracker" / "report.json").is_file()

    # The summary: the mean over both seeds of SkillFormer, each seed being the plain evaluation's figure.
    episodes = open_dataset(data / "blind_cube_search", split="test")
    per_seed = [evaluate(ckpts / name, episodes, active_source=mode, engine=DEFAULT_ENGINE).aggregate.overall["mse"].mean
                for name in ("cpu_blind_cube_search", "cpu_blind_cube_search_seed1") for mode in ("oracle", "tracker")]
    summary = json.loads((out / "summary.json").read_text())
    full = summary["tasks"]["blind_cube_search"]["SkillFormer"]
    assert full["seeds"] == [0, 1]
    assert full["annotated"]["mse"] == pytest.approx((per_seed[0] + per_seed[2]) / 2, rel=1e-9)
    assert full["tracker"]["mse"] == pytest.approx((per_seed[1] + per_seed[3]) / 2, rel=1e-9)
    assert full["annotated_seed_spread"]["mse"] == pytest.approx(abs(per_seed[0] - per_seed[2]) / 2 ** 0.5, rel=1e-9)
    assert full["tracker_ratio"] == pytest.approx(full["tracker"]["mse"] / full["annotated"]["mse"])
    assert 0.0 <= full["agreement"] <= 1.0
    rewind_row = summary["tasks"]["blind_cube_search"]["ReWiND"]
    assert "tracker" not in rewind_row and rewind_row["agreement"] is None
    text = (out / "summary.md").read_text()
    assert "| blind cube search | SkillFormer | 2 |" in text and "| blind cube search | SkillFormer (K=1) | 1 |" in text
    assert [line for line in text.splitlines() if "| ReWiND |" in line][0].endswith("| – | – |")
    # The claims: the full model against the other two methods; memory and touch not evaluated (no such rows).
    claims = {c["claim"].split(" of ")[0].split(";")[0]: c for c in summary["claims"]}
    lowest = claims["lowest overall MSE (annot.)"]
    others = [rows["SkillFormer (K=1)"]["aggregate"]["overall"]["mse"]["mean"],
              rows["ReWiND"]["aggregate"]["overall"]["mse"]["mean"]]
    assert lowest["met"] == (full["annotated"]["mse"] < min(others))
    assert "memory: overall MSE below w/o Events" not in claims
    assert claims["Delay@0.9 (annot.)"]["target"] == "<= 16.1 ticks"
    assert "## Claims" in text and "| blind cube search | Delay@0.9 (annot.) |" in text

    # The K=1 checkpoint ran with one slot (min(task K, model slots)); the figures are the plain evaluation's.
    k1 = evaluate(ckpts / "cpu_blind_cube_search_k1", episodes, active_source="oracle", engine=DEFAULT_ENGINE)
    assert k1.memory_capacity == 1
    mse = rows["SkillFormer (K=1)"]["aggregate"]["overall"]["mse"]["mean"]
    assert abs(mse - k1.aggregate.overall["mse"].mean) < 1e-9
    rewind = evaluate(ckpts / "rewind_blind_cube_search", episodes)
    assert rewind.active_source == "none" and rewind.memory_capacity == 0
    assert abs(rows["ReWiND"]["aggregate"]["overall"]["mse"]["mean"] - rewind.aggregate.overall["mse"].mean) < 1e-9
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


def test_claims_name_the_gap() -> None:
    row = lambda mse, key=None, delay=5.0, r=0.97, agreement=0.95, tracker=None: {  # noqa: E731
        "seeds": [0], "per_seed": {"0": {}}, "annotated": {"mse": mse, "key_mse": key if key is not None else mse,
                                                             "delay_ticks": delay, "pearson_r": r},
        "tracker": {"mse": tracker or mse}, "tracker_ratio": (tracker or mse) / mse, "agreement": agreement}
    summary = {"tasks": {"bottle_capping": {
        "SkillFormer": row(0.010, key=0.010, delay=12.0, tracker=0.014),
        "Vision Only": row(0.030, key=0.030),
        "ReWiND": row(0.008),
    }}}
    claims = {c["claim"]: c for c in results.check_claims(summary)}
    lowest = claims["lowest overall MSE (annot.) of 3 methods; closest: ReWiND"]
    assert lowest["met"] is False and lowest["target"] == "< 8.0 ×10⁻³"
    touch = claims["touch: slide cap MSE below Vision Only"]
    assert touch["value"] == pytest.approx(2 / 3) and touch["met"] is False  # 67% < the paper's 79%
    assert claims["Delay@0.9 (annot.)"]["met"] is False and claims["Pearson r (annot.)"]["met"] is True
    assert claims["tracker-mode MSE / annotated-mode MSE"]["met"] is False  # 1.4 > 1.25


def test_resume_reuses_matching_evaluations_and_redoes_changed_ones(tmp_path, capsys, monkeypatch) -> None:
    data = tmp_path / "export"
    tiny_export(data / "lamp_replacement", "lamp_replacement", episodes=1, ticks=30)
    ckpts = tmp_path / "checkpoints"
    tiny_checkpoint(ckpts / "cpu_lamp_replacement", seed=1)
    tiny_checkpoint(ckpts / "cpu_lamp_replacement_no_events", seed=2)
    out = tmp_path / "results"
    argv = ["--checkpoints", str(ckpts), "--data", str(data), "--out", str(out), "--plots", "0", "--resume"]
    assert results.main(argv) == 0
    first = json.loads((out / "summary.json").read_text())
    assert capsys.readouterr().out.count("evaluated ") == 4
    assert results.main(argv) == 0
    assert capsys.readouterr().out.count("reused ") == 4
    assert json.loads((out / "summary.json").read_text()) == first  # read back and scored again: the same
    combined = (out / "results.md").read_text()
    # A cell whose report was saved under another name (evaluated as a run directory, then shipped) is
    # filed under the checkpoint's method, not the saved label.
    saved = out / "lamp_replacement" / "w_o_Events" / "report.json"
    doc = json.loads(saved.read_text())
    doc["label"] = "model"
    saved.write_text(json.dumps(doc))
    assert results.main(argv) == 0
    assert capsys.readouterr().out.count("reused ") == 4
    assert (out / "results.md").read_text() == combined and "| model |" not in combined
    # The task as the tracker reads it is part of a cell: a changed task file is evaluated again.
    real = results.builtin_task
    monkeypatch.setattr(results, "builtin_task",
                        lambda name: replace(real(name), successor_evidence=0.9, successor_ticks=2))
    assert results.main(argv) == 0
    assert capsys.readouterr().out.count("evaluated ") == 4
    monkeypatch.setattr(results, "builtin_task", real)
    assert results.main(argv) == 0
    assert capsys.readouterr().out.count("evaluated ") == 4
    tiny_checkpoint(ckpts / "cpu_lamp_replacement_no_events", seed=5)  # retrained: other weights
    assert results.main(argv) == 0
    printed = capsys.readouterr().out
    assert printed.count("reused SkillFormer ") == 2 and printed.count("evaluated w/o Events ") == 2
    again = json.loads((out / "summary.json").read_text())["tasks"]["lamp_replacement"]
    assert again["SkillFormer"] == first["tasks"]["lamp_replacement"]["SkillFormer"]
    assert again["w/o Events"]["annotated"] != first["tasks"]["lamp_replacement"]["w/o Events"]["annotated"]


def test_engine_choice_is_recorded_and_both_engines_agree(tmp_path) -> None:
    data = tmp_path / "export"
    tiny_export(data / "lamp_replacement", "lamp_replacement", episodes=1, ticks=30)
    ckpts = tmp_path / "checkpoints"
    tiny_checkpoint(ckpts / "cpu_lamp_replacement", seed=1)
    figures = {}
    for engine in ("torch", "onnxruntime"):
        out = tmp_path / engine
        assert results.main(["--checkpoints", str(ckpts), "--data", str(data), "--out", str(out), "--plots", "0",
                             "--engine", engine]) == 0
        for mode in ("", "tracker/"):
            report = json.loads((out / "lamp_replacement" / "SkillFormer" / mode / "report.json").read_text())
            assert report["environment"]["engine"] == engine
        figures[engine] = json.loads((out / "summary.json").read_text())["tasks"]["lamp_replacement"]["SkillFormer"]
    assert DEFAULT_ENGINE == "onnxruntime"  # what `make results` runs unless told otherwise
    for mode in ("annotated", "tracker"):
        assert figures["onnxruntime"][mode]["mse"] == pytest.approx(figures["torch"][mode]["mse"], rel=1e-5, abs=1e-9)


def test_a_checkpoint_replaced_during_the_run_is_evaluated_again(tmp_path, capsys, monkeypatch) -> None:
    """A training that ships a checkpoint while the results run evaluates the old one must not leave a cell
    that names the new content: --resume would then reuse the old weights' figures for the new ones."""
    data = tmp_path / "export"
    tiny_export(data / "lamp_replacement", "lamp_replacement", episodes=1, ticks=30)
    ckpts = tmp_path / "checkpoints"
    tiny_checkpoint(ckpts / "cpu_lamp_replacement", seed=1)
    out = tmp_path / "results"
    argv = ["--checkpoints", str(ckpts), "--data", str(data), "--out", str(out), "--plots", "0", "--resume"]
    real = results._evaluate_one
    shipped = []

    def evaluate_then_ship(job):
        report = real(job)
        if not shipped:  # the first evaluation ran on seed 1's weights; now seed 3's are shipped
            tiny_checkpoint(ckpts / "cpu_lamp_replacement", seed=3)
            shipped.append(True)
        return report

    monkeypatch.setattr(results, "_evaluate_one", evaluate_then_ship)
    assert results.main(argv) == 0
    captured = capsys.readouterr()
    assert "changed while it was evaluated" in captured.err
    # neither cell is kept: both were taken before the run, when the checkpoint held seed 1's weights
    assert not list(out.rglob(results.CELL_FILE))
    monkeypatch.setattr(results, "_evaluate_one", real)
    assert results.main(argv) == 0
    assert capsys.readouterr().out.count("evaluated SkillFormer ") == 2
    fresh = json.loads((out / "summary.json").read_text())
    reference = tmp_path / "reference"
    assert results.main(["--checkpoints", str(ckpts), "--data", str(data), "--out", str(reference),
                         "--plots", "0"]) == 0
    assert fresh == json.loads((reference / "summary.json").read_text())
