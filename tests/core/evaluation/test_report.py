"""The project report from synthetic inputs: every section, missing inputs, embedded images."""

from __future__ import annotations

import base64
import json
import re
import sys
from pathlib import Path

import numpy as np
import pytest

from skillformer_core.evaluation.metrics import Summary
from skillformer_core.evaluation.project_report import NOT_RUN, Figure, Report, ReportInputs, Section, Table, Text, build_report, write_report
from skillformer_core.evaluation.robustness import CLEAN, RobustnessResult, SuiteCell

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))
from factories import FAKE_SKILLS as SKILLS  # noqa: E402
from factories import fake_eval_aggregate, fake_eval_dir, tiny_png  # noqa: E402


def robustness_result() -> RobustnessResult:
    means = {CLEAN: (0.004, 0.020), "blur:15": (0.005, 0.060), "hflip": (0.030, 0.021)}
    cells = {("SkillFormer", p): SuiteCell("SkillFormer", p, {s: Summary(v, 0.0, 3) for s, v in zip(SKILLS, m)},
                                           {"mse": Summary(float(np.mean(m)), 0.001, 6)}, ("e0", "e1", "e2"), 1.0)
             for p, m in means.items()}
    return RobustnessResult("lamp_replacement", SKILLS, ("SkillFormer",), tuple(means), cells,
                            {"SkillFormer": "checkpoints/cpu_lamp_replacement"}, "tracker", ("e0", "e1", "e2"),
                            {"created_utc": "2026-01-01T00:00:00+00:00"})


@pytest.fixture()
def inputs(tmp_path) -> ReportInputs:
    results = tmp_path / "results"
    results.mkdir()
    (results / "results.json").write_text(json.dumps({"format": "skillformer.eval_results", "tasks": {
        "lamp_replacement": {
            "SkillFormer": {"num_episodes": 3, "aggregate": fake_eval_aggregate((0.004, 0.020), 6.53, 0.963)},
            "Vision Only": {"num_episodes": 3, "aggregate": fake_eval_aggregate((0.003, 0.017), 9.47, 0.967)},
        }}}))
    (results / "train_cost.json").write_text(json.dumps({"lamp_replacement/SkillFormer": {
        "train_seconds": 1755, "step": "step_00001152"}}))
    fake_eval_dir(results / "lamp_replacement" / "SkillFormer", "SkillFormer", "lamp_0001", with_plot=False)
    fake_eval_dir(results / "lamp_replacement" / "Vision_Only", "Vision Only", "lamp_0001", with_plot=False)
    robustness = tmp_path / "robustness"
    robustness_result().write(robustness / "lamp_replacement")
    benchmarks = tmp_path / "benchmarks"
    benchmarks.mkdir()
    (benchmarks / "bench_online.json").write_text(json.dumps({
        "benchmark": "online_estimator_tick_latency", "ticks": 200, "load_average_before": [0.4, 0.5, 0.6],
        "machine": {"platform": "Linux-test", "torch": "2.13.0+cpu", "threads": 2},
        "checkpoints": {"cpu_lamp_replacement": {
            "torch": {"p50_ms": 8.0, "p99_ms": 11.0}, "onnxruntime": {"p50_ms": 3.6, "p99_ms": 4.9},
            "torch_over_onnxruntime_p50": 2.22, "torch_over_onnxruntime_mean": 2.1, "skills": 5, "memory_slots": 1}},
        "results": {"cpu_default": {"tasks": {"lamp_replacement": {
            "cache": {"p50_ms": 9.4, "p99_ms": 13.3}, "cache_raw": {"p50_ms": 9.9, "p99_ms": 14.0},
            "naive": {"p50_ms": 16.0, "p99_ms": 25.0}, "cache_bf16": {"p50_ms": 7.7, "p99_ms": 10.4},
            "naive_over_cache_p50": 1.702, "fp32_over_bf16_p50": 1.221, "skills": 5, "memory_slots": 2}}}}}))
    (benchmarks / "bench_export.json").write_text(json.dumps({"cpus": 2, "variants": {"raw": {"x_realtime": 43.64}}}))
    checkpoints = tmp_path / "checkpoints"
    (checkpoints / "cpu_lamp_replacement").mkdir(parents=True)
    (checkpoints / "cpu_lamp_replacement" / "train_cost.json").write_text(json.dumps({
        "config": "cpu_lamp_replacement", "train_seconds": 1755, "step": "step_00001152", "train_args": ""}))
    demo = tmp_path / "demo"
    fake_eval_dir(demo / "lamp_replacement", "SkillFormer (lamp_replacement)", "lamp_replacement_0000", True)
    return ReportInputs(results=results, robustness=robustness, benchmarks=benchmarks, checkpoints=checkpoints,
                        demo=demo, plots_per_task=1)


def section(report: Report, title_start: str) -> Section:
    return next(s for s in report.sections if s.title.startswith(title_start))


def rows(sec: Section, index: int = 0) -> list[tuple[str, ...]]:
    return list([b for b in sec.blocks if isinstance(b, Table)][index].rows)


def test_every_section_from_its_inputs(inputs, tmp_path) -> None:
    report = build_report(inputs)
    assert [s.title for s in report.sections] == [
        "About this report", "Results (held-out test split)", "Progress per skill (example episodes)",
        "Demo evaluation (sample recordings)", "Robustness", "Latency and throughput (benchmarks)", "Training cost"]
    results = rows(section(report, "Results"))
    assert results[0] == ("lamp_replacement", "SkillFormer", "3", "6.53 ± 1.00", "12.0 ± 2.0", "0.963 ± 0.010",
                          "twist bulb 20.0 ± 0.0", "1152 steps, 29.2 min")
    assert results[1][1] == "Vision Only" and results[1][-1] == "--"  # no cost recorded for it
    assert rows(section(report, "Results"), 1)[0] == ("SkillFormer", "4.0 ± 0.0", "20.0 ± 0.0", "12.0 ± 2.0")
    # Progress: the results' SkillFormer run has only raw curves, so its figure is drawn from them.
    progress = [b for b in section(report, "Progress").blocks if isinstance(b, Figure)]
    assert [f.name for f in progress] == ["progress_lamp_replacement_lamp_0001.png"]
    assert progress[0].png[:8] == b"\x89PNG\r\n\x1a\n" and len(progress[0].png) > 10_000
    demo = rows(section(report, "Demo"))
    assert demo == [("lamp_replacement", "SkillFormer (lamp_replacement)", "cpu_SkillFormer (lamp_replacement)",
                     "30", "6.50 ± 1.00", "12.0 ± 2.0", "0.960 ± 0.010", "1", "8.2 / 12.5")]
    robust = section(report, "Robustness")
    texts = " ".join(b.text for b in robust.blocks if isinstance(b, Text))
    assert "twist bulb (SkillFormer, blur:15): 20.0 -> 60.0 (+40.0)" in texts
    assert rows(robust)[1] == ("blur:15", "32.5 ± 1.0 (+20.5)")
    assert rows(robust, 1) == [("blur:15", "twist bulb +40.0"), ("hflip", "reach bulb +26.0")]
    radar = [b for b in robust.blocks if isinstance(b, Figure)]
    assert radar[0].png == (inputs.robustness / "lamp_replacement" / "radar_lamp_replacement.png").read_bytes()
    bench = section(report, "Latency")  # files in name order: bench_export.json, then bench_online.json
    assert ("cpus", "2") in rows(bench, 0) and ("variants.raw.x_realtime", "43.64") in rows(bench, 0)
    # Every variant a column, the ratios a table of their own (means left out); checkpoints first, then sizes.
    assert rows(bench, 1) == [("cpu_lamp_replacement", "5", "1", "8.0 / 11.0", "3.6 / 4.9")]
    assert [b for b in bench.blocks if isinstance(b, Table)][1].header == ("checkpoint", "skills", "K", "torch",
                                                                          "onnxruntime")
    assert rows(bench, 2) == [("cpu_lamp_replacement", "torch / onnxruntime (p50)", "2.22x")]
    assert rows(bench, 3)[0] == ("cpu_default", "lamp_replacement", "5", "2", "9.4 / 13.3", "9.9 / 14.0", "16.0 / 25.0",
                                 "7.7 / 10.4")
    assert [b for b in bench.blocks if isinstance(b, Table)][3].header == (
        "size", "task", "skills", "K", "cache", "cache_raw", "naive", "cache_bf16")
    assert rows(bench, 4) == [("cpu_default / lamp_replacement", "naive / cache (p50)", "1.70x"),
                              ("cpu_default / lamp_replacement", "fp32 / bf16 (p50)", "1.22x")]
    assert rows(section(report, "Training")) == [("cpu_lamp_replacement", "cpu_lamp_replacement", "1152", "29.2", "")]
    assert not any(isinstance(b, Text) and b.text.startswith("not run") for s in report.sections for b in s.blocks)


def test_written_markdown_and_self_contained_html(inputs, tmp_path) -> None:
    report = build_report(inputs)
    out = tmp_path / "report"
    written = write_report(report, out)
    md = written["markdown"].read_text()
    page = written["html"].read_text()
    figures = report.figures
    assert len(figures) == 2  # the results' example episode (the demo's stands in only without results), the radar
    names = {f.name for f in figures}
    assert sorted(p.name for p in (out / "img").iterdir()) == sorted(names)
    for f in figures:
        assert f"(img/{f.name})" in md and (out / "img" / f.name).read_bytes() == f.png
    embedded = re.findall(r'src="data:image/png;base64,([A-Za-z0-9+/=]+)"', page)
    assert sorted(base64.b64decode(e) for e in embedded) == sorted(f.png for f in figures)
    assert "img/" not in page.replace("<img", "") and "http" not in page.replace("http-equiv", "")
    assert "## Robustness" in md and "| blur:15 | 32.5 ± 1.0 (+20.5) |" in md
    assert "<h2 id=\"s4\">Robustness</h2>" in page and "<td>blur:15</td><td>32.5 ± 1.0 (+20.5)</td>" in page
    assert "<code>" in page and "<strong>lamp_replacement</strong>" in page
    # A second report without the robustness run drops its image from img/.
    smaller = build_report(ReportInputs(results=inputs.results, checkpoints=inputs.checkpoints))
    write_report(smaller, out)
    assert sorted(p.name for p in (out / "img").iterdir()) == ["progress_lamp_replacement_lamp_0001.png"]
    assert not list(out.rglob("*.tmp"))


def test_missing_inputs_are_named_not_fatal(tmp_path) -> None:
    nothing = tmp_path / "absent"
    report = build_report(ReportInputs(results=nothing, robustness=nothing, benchmarks=nothing,
                                       checkpoints=nothing, demo=nothing))
    texts = {s.title: [b.text for b in s.blocks if isinstance(b, Text)] for s in report.sections}
    assert texts["Results (held-out test split)"] == [NOT_RUN["results"]]
    assert texts["Progress per skill (example episodes)"] == [NOT_RUN["progress"]]
    assert texts["Demo evaluation (sample recordings)"] == [NOT_RUN["demo"]]
    assert texts["Robustness"] == [NOT_RUN["robustness"]]
    assert texts["Latency and throughput (benchmarks)"] == [NOT_RUN["benchmarks"]]
    assert texts["Training cost"] == [NOT_RUN["training"]]
    assert "`make results`" in NOT_RUN["results"] and "`make robustness`" in NOT_RUN["robustness"]
    written = write_report(report, tmp_path / "out")
    page = written["html"].read_text()
    assert "<img" not in page and page.count('class="missing"') == 6
    assert "not run: run `make demo`" in written["markdown"].read_text()


def test_demo_plots_stand_in_when_results_are_missing(inputs) -> None:
    report = build_report(ReportInputs(demo=inputs.demo))
    progress = [b for b in section(report, "Progress").blocks if isinstance(b, Figure)]
    assert [f.name for f in progress] == ["progress_lamp_replacement_lamp_replacement_0000.png"]
    assert progress[0].png == tiny_png(10)  # the demo's own plot, reused as it is
    assert "sample recording" in progress[0].caption


def test_html_escapes_text_and_markdown_escapes_pipes() -> None:
    report = Report("t <x>", [Section("s & t", [Text("a <b> `c|d` **e**"), Table(("h|1",), (("<v>",),)),
                                                 Figure("f.png", tiny_png(3), "cap")])])
    page = report.to_html()
    assert "a &lt;b&gt; <code>c|d</code> <strong>e</strong>" in page and "<td>&lt;v&gt;</td>" in page
    assert "<title>t &lt;x&gt;</title>" in page
    md = report.to_markdown()
    assert "| h\\|1 |" in md and "![f](img/f.png)" in md and "*cap*" in md


def test_pipeline_sync_wait_and_soak_benchmarks_get_their_own_tables(tmp_path) -> None:
    from skillformer_core.evaluation.project_report import benchmarks_section

    bench = tmp_path / "benchmarks"
    bench.mkdir()
    (bench / "bench_pipeline.json").write_text(json.dumps({
        "benchmark": "bench_pipeline", "load_before": [0.5, 0.4, 0.3],
        "tasks": {"lamp_replacement": {"progress_messages": 170,
                                       "end_to_end": {"n": 170, "p50_ms": 21.04, "p99_ms": 48.5},
                                       "compute": {"n": 170, "p50_ms": 8.1, "p99_ms": 11.26}},
                  "bottle_capping": {"latest/bf16": {"progress_messages": 90,
                                                     "end_to_end": {"n": 90, "p50_ms": 12.0, "p99_ms": 20.5},
                                                     "compute": {"n": 90, "p50_ms": 7.0, "p99_ms": 9.0}}}}}))
    (bench / "bench_soak.json").write_text(json.dumps({
        "benchmark": "bench_soak", "ok": False, "run_s": 600.0,
        "criteria": {"invalid_messages": {"value": 0, "limit": 0, "ok": True},
                     "infer.rss_slope_mb_per_min": {"value": 1.5, "limit": 1.0, "ok": False}}}))
    (bench / "bench_sync_wait.json").write_text(json.dumps({
        "benchmark": "bench_sync_wait", "bags": ["a", "b"],
        "settings": {"exact (no bounds)": {"sets": 10, "p50_ms": 24.71, "p90_ms": 34.6, "p99_ms": 48.1,
                                           "spread_p50_ms": 14.8, "spread_p99_ms": 25.1,
                                           "same_sets_as_exact": True, "bound_violations": 0}}}))
    section = benchmarks_section(bench)
    tables = [b for b in section.blocks if isinstance(b, Table)]
    assert tables[0].rows == (("lamp_replacement", "approximate/fp32", "170", "21.0", "48.5", "8.1", "11.3"),
                              ("bottle_capping", "latest/bf16", "90", "12.0", "20.5", "7.0", "9.0"))
    assert tables[1].rows == (("invalid_messages", "0", "0", "pass"), ("infer.rss_slope_mb_per_min", "1.5", "1.0", "FAIL"))
    assert tables[2].rows == (("exact (no bounds)", "10", "24.7", "34.6", "48.1", "14.8", "25.1", "yes", "0"),)
    texts = [b.text for b in section.blocks if isinstance(b, Text)]
    assert "10.0 min; overall: FAIL" in texts[1] and "2 recordings" in texts[2]
