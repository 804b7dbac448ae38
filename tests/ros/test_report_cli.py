"""``python -m skillformer_ros.report`` and the tail of ``make demo`` on synthetic folders."""

from __future__ import annotations

import json
import sys
from pathlib import Path

from skillformer_ros import demo
from skillformer_ros.report import default_inputs, main

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from factories import fake_eval_dir, tiny_png  # noqa: E402


def test_report_cli_on_a_fresh_checkout_names_what_was_not_run(tmp_path, capsys) -> None:
    checkpoints = tmp_path / "checkpoints" / "cpu_lamp_replacement"
    checkpoints.mkdir(parents=True)
    (checkpoints / "train_cost.json").write_text(json.dumps({"config": "cpu_lamp_replacement", "train_seconds": 600,
                                                             "step": "step_00000100", "train_args": ""}))
    inputs = default_inputs(tmp_path)
    out = tmp_path / "artifacts" / "report"
    assert main(["--out", str(out), "--results", str(inputs.results), "--robustness", str(inputs.robustness),
                 "--benchmarks", str(inputs.benchmarks), "--checkpoints", str(tmp_path / "checkpoints"),
                 "--demo", str(inputs.demo)]) == 0
    assert "report.html" in capsys.readouterr().out
    md = (out / "report.md").read_text()
    assert "not run: run `make results`" in md and "not run: run `make robustness`" in md
    assert "not run: run `make demo`" in md and "| cpu_lamp_replacement | cpu_lamp_replacement | 100 | 10.0 |  |" in md
    assert (out / "report.html").read_text().startswith("<!DOCTYPE html>")


def test_demo_tail_writes_the_report_with_its_evaluation(tmp_path) -> None:
    eval_dir = tmp_path / "artifacts" / "demo" / "eval"
    fake_eval_dir(eval_dir / "lamp_replacement", "SkillFormer (lamp_replacement)", "lamp_replacement_0000", True)
    written = demo.write_report(eval_dir, root=tmp_path)
    assert written["markdown"] == tmp_path / "artifacts" / "report" / "report.md"
    md = written["markdown"].read_text()
    assert "## Demo evaluation (sample recordings)" in md and "| lamp_replacement | SkillFormer (lamp_replacement) |" in md
    assert "not run: run `make results`" in md
    assert (tmp_path / "artifacts" / "report" / "img" / "progress_lamp_replacement_lamp_replacement_0000.png"
            ).read_bytes() == tiny_png(10)
    assert written["html"].read_text().count("data:image/png;base64,") == 1
