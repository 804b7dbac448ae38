"""``make report`` / ``python -m skillformer_ros.report``: the project's report from what has been run.

Reads this repository's output folders (``artifacts/results``, ``artifacts/robustness``,
``artifacts/benchmarks``, ``artifacts/demo/eval``, ``checkpoints/``) and writes
``artifacts/report/report.md`` (figures in ``img/``) and the self-contained ``report.html``. A folder that
does not exist yet becomes a "not run: run ``make ...``" section, so this works on a fresh clone. The
sections and their inputs are documented in :mod:`skillformer_core.evaluation.project_report`.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Sequence

from skillformer_core.errors import SkillformerError
from skillformer_core.evaluation.project_report import ReportInputs, build_report, write_report

__all__ = ["ROOT", "default_inputs", "write_project_report", "main"]

ROOT = Path(__file__).resolve().parents[1]


def default_inputs(root: Path = ROOT, plots_per_task: int = 1) -> ReportInputs:
    """The project's own output folders."""
    return ReportInputs(
        results=root / "artifacts" / "results",
        robustness=root / "artifacts" / "robustness",
        benchmarks=root / "artifacts" / "benchmarks",
        checkpoints=root / "checkpoints",
        demo=root / "artifacts" / "demo" / "eval",
        plots_per_task=plots_per_task,
    )


def write_project_report(out: Path | None = None, inputs: ReportInputs | None = None) -> dict[str, Path]:
    """Build and write the report (default: the project's folders into ``artifacts/report``)."""
    report = build_report(inputs or default_inputs())
    return write_report(report, out or ROOT / "artifacts" / "report")


def main(argv: Sequence[str] | None = None) -> int:
    defaults = default_inputs()
    parser = argparse.ArgumentParser(prog="skillformer-report", description=__doc__.splitlines()[0].replace("``", ""))
    parser.add_argument("--out", type=Path, default=ROOT / "artifacts" / "report", help="output directory")
    parser.add_argument("--results", type=Path, default=defaults.results, help="make results' output")
    parser.add_argument("--robustness", type=Path, default=defaults.robustness, help="make robustness' output")
    parser.add_argument("--benchmarks", type=Path, default=defaults.benchmarks, help="benchmark JSON files")
    parser.add_argument("--checkpoints", type=Path, default=defaults.checkpoints, help="checkpoints (train_cost.json)")
    parser.add_argument("--demo", type=Path, default=defaults.demo, help="make demo's evaluation output")
    parser.add_argument("--plots", type=int, default=1, help="example episodes per task (default 1)")
    args = parser.parse_args(argv)
    try:
        inputs = ReportInputs(results=args.results, robustness=args.robustness, benchmarks=args.benchmarks,
                              checkpoints=args.checkpoints, demo=args.demo, plots_per_task=args.plots)
        written = write_project_report(args.out, inputs)
    except SkillformerError as exc:
        print(f"skillformer-report: error: {exc}", file=sys.stderr)
        return 2
    print(f"report written to {written['markdown']} and {written['html']}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
