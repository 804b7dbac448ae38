"""The project report's inputs: where each lives, what its section says when it is missing, how it is read.

A section whose input is missing says :data:`NOT_RUN` for it, with the command that produces it.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ..errors import DatasetError

__all__ = ["ReportInputs", "NOT_RUN"]

#: what each missing input's section says, with the command that produces the input
NOT_RUN = {
    "results": "not run: run `make results` (trains every ablation, then writes artifacts/results/results.json)",
    "progress": "not run: run `make results` or `make demo` (both write per-episode progress plots)",
    "demo": "not run: run `make demo` (evaluates the shipped checkpoints on the sample recordings)",
    "robustness": "not run: run `make robustness` (the whole paper suite for every checkpoint; "
                  "see the README's Robustness section)",
    "benchmarks": "not run: run `.venv/bin/python benchmarks/bench_online.py --ticks 200 --sizes cpu_default "
                  "--out artifacts/benchmarks/bench_online.json` (other benchmarks/*.py print JSON that can be "
                  "saved under artifacts/benchmarks/ too)",
    "training": "no train_cost.json under the checkpoints directory: run `make checkpoints`",
}


@dataclass(frozen=True)
class ReportInputs:
    """Where each section's input lives; ``None`` or a missing path = that section was not run."""

    results: Path | None = None  # make results: results.json, train_cost.json, <task>/<method>/
    robustness: Path | None = None  # make robustness: <task>/robustness.json + radar_<task>.png
    benchmarks: Path | None = None  # *.json from benchmarks/*.py
    checkpoints: Path | None = None  # */train_cost.json
    demo: Path | None = None  # make demo: <task>/report.json + plots/
    plots_per_task: int = 1  # example episodes per task in "Progress per skill"


def _read_json(path: Path) -> Any:
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError) as exc:
        raise DatasetError(f"Could not read {path}: {exc}") from None


def _is_dir(path: Path | None) -> bool:
    return path is not None and Path(path).is_dir()


def _png(path: Path) -> bytes:
    data = path.read_bytes()
    if data[:8] != b"\x89PNG\r\n\x1a\n":
        raise DatasetError(f"{path} is not a PNG image")
    return data


def _safe(text: str) -> str:
    return "".join(c if c.isalnum() or c in "-_." else "_" for c in text) or "x"
