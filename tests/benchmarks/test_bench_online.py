"""bench_online runs end to end (a few ticks): every variant it is asked for is timed, and its ratios are
of the variants present. Timings themselves are never asserted (benchmarks measure them, tests do not)."""

from __future__ import annotations

import importlib.util
import json
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "tests"))
from factories import tiny_checkpoint  # noqa: E402

pytest.importorskip("onnxruntime")


def _bench_online():
    spec = importlib.util.spec_from_file_location("bench_online", ROOT / "benchmarks" / "bench_online.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_checkpoint_and_size_runs_time_every_variant_asked_for(tmp_path: Path, capsys) -> None:
    bench = _bench_online()
    checkpoint = tiny_checkpoint(tmp_path / "cpu_lamp_replacement", n_layers=2)
    document = json.loads((checkpoint / "config.json").read_text())
    document["metadata"]["task"] = "lamp_replacement"  # the task the benchmark runs it on, as training records
    (checkpoint / "config.json").write_text(json.dumps(document))
    out = tmp_path / "bench.json"
    variants = ["cache_onnxruntime", "cache_skill_independent", "cache_onnxruntime_skill_independent"]
    assert bench.main(["--checkpoints", str(checkpoint), "--sizes", "cpu_default", "--tasks", "lamp_replacement",
                       "--variants", *variants, "--ticks", "3", "--warmup", "1", "--threads", "1",
                       "--out", str(out)]) == 0
    document = json.loads(out.read_text())
    assert json.loads(capsys.readouterr().out) == document
    timed = document["checkpoints"]["cpu_lamp_replacement"]
    assert timed["torch"]["ticks"] == 3 and timed["onnxruntime"]["ticks"] == 3
    assert timed["onnxruntime_ahead"]["ticks"] == 3 and timed["onnxruntime_over_onnxruntime_ahead_p50"] > 0
    sizes = document["results"]["cpu_default"]["tasks"]["lamp_replacement"]
    assert sorted(k for k, v in sizes.items() if isinstance(v, dict) and "p50_ms" in v) == sorted(["cache", *variants])
    assert all(sizes[name]["p50_ms"] > 0 for name in ["cache", *variants])
    assert sizes["full_over_skill_independent_onnxruntime_p50"] > 0
    assert "full_over_skill_independent_mixed_p99" not in sizes  # neither mixed variant ran
