"""Several reports side by side: one table per task, like the paper's main results, plus an
across-task overall table (``results.md`` / ``results.json``).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any, Sequence


from ..fsutil import atomic_write_text as _atomic_write_text
from .metrics import Summary, summarize_pairs
from .report import TABLE_ROWS, EvalReport, _json_float, _metric_table, _nan_to_none

__all__ = ["write_combined", "safe_name", "across_tasks", "combined_dict", "combined_markdown"]


def write_combined(reports: Sequence[EvalReport], out_dir: str | Path) -> None:
    """The combined ``results.md`` / ``results.json`` of ``reports`` under ``out_dir`` (atomically)."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    _atomic_write_text(out / "results.md", combined_markdown(reports))
    _atomic_write_text(out / "results.json", json.dumps(combined_dict(reports), indent=1, allow_nan=False) + "\n")


def safe_name(label: str) -> str:
    return "".join(c if c.isalnum() or c in "-_." else "_" for c in label) or "model"


def across_tasks(reports: Sequence[EvalReport]) -> tuple[dict[str, Summary], float, int]:
    """Overall summaries over the union of all (episode, skill) pairs of ``reports``."""
    return summarize_pairs([p for r in reports for p in r.pairs])


def combined_dict(reports: Sequence[EvalReport]) -> dict[str, Any]:
    """Machine-readable aggregates of many reports, grouped by task then label."""
    out: dict[str, Any] = {"format": "skillformer.eval_results", "version": 1, "tasks": {}, "across_tasks": {}}
    for report in reports:
        label = report.label or report.checkpoint or "model"
        out["tasks"].setdefault(report.task.name, {})[label] = {
            "checkpoint": report.checkpoint,
            "active_source": report.active_source,
            "perturbation": report.perturbation,
            "num_episodes": len(report.episodes),
            "aggregate": report.aggregate.to_dict(),
            "latency": report.latency,
            "tracking": _nan_to_none(report.tracking()),
        }
    for label, group in _by_label(reports).items():
        summaries, fdr, censored = across_tasks(group)
        out["across_tasks"][label] = {
            "tasks": [r.task.name for r in group],
            "overall": {k: v.to_dict() for k, v in summaries.items()},
            "false_detection_rate": _json_float(fdr),
            "censored": censored,
        }
    return out


def _by_label(reports: Sequence[EvalReport]) -> dict[str, list[EvalReport]]:
    groups: dict[str, list[EvalReport]] = {}
    for report in reports:
        groups.setdefault(report.label or report.checkpoint or "model", []).append(report)
    return groups


def combined_markdown(reports: Sequence[EvalReport]) -> str:
    """One table per task (rows = method x metric, columns = skills + Overall) and an across-task table."""
    by_task: dict[str, list[EvalReport]] = {}
    for report in reports:
        by_task.setdefault(report.task.name, []).append(report)
    lines = ["# Progress estimation results", "",
             "Cells are mean ± std over held-out episodes; Overall is over all (episode, skill) pairs.", ""]
    for task_name, group in by_task.items():
        skills = group[0].skill_names
        lines += [f"## {task_name}", ""]
        lines += _metric_table(skills, [(r.label or r.checkpoint or "model", r.aggregate) for r in group])
        lines.append("")
    lines += ["## Overall across tasks", "", "| Method | tasks | " + " | ".join(n for _, n, _, _ in TABLE_ROWS) + " |",
              "|" + "---|" * (2 + len(TABLE_ROWS))]
    for label, group in _by_label(reports).items():
        summaries, _, _ = across_tasks(group)
        cells = [summaries[m].format(scale, digits) for m, _, scale, digits in TABLE_ROWS]
        lines.append(f"| {label} | {', '.join(r.task.name for r in group)} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"

