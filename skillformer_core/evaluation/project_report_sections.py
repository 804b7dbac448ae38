"""The project report's sections on the results, progress per skill, the demo, robustness and training cost.

Each function turns one kind of output of the other tools into a :class:`~.project_report_document.Section`,
or into a section that says it was not run (:data:`~.project_report_inputs.NOT_RUN`) when the output is
missing. The benchmarks' section is in :mod:`.project_report_benchmarks`.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping

from .project_report_document import Block, Figure, Section, Table, Text
from .project_report_inputs import NOT_RUN, _is_dir, _png, _read_json, _safe

__all__ = ["results_section", "progress_section", "demo_section", "robustness_section", "training_section"]


def _summary(data: Mapping[str, Any] | None, scale: float = 1.0, digits: int = 1) -> str:
    """``mean ± std`` of a serialised :class:`~skillformer_core.evaluation.metrics.Summary` (``--`` if undefined)."""
    if not data or not data.get("count") or data.get("mean") is None:
        return "--"
    std = data.get("std") or 0.0
    return f"{data['mean'] * scale:.{digits}f} ± {std * scale:.{digits}f}"


def _steps(cost: Mapping[str, Any]) -> str:
    step = str(cost.get("step", ""))
    digits = step.removeprefix("step_").lstrip("0")
    return digits or ("0" if step else "?")


def _cost_text(cost: Mapping[str, Any] | None) -> str:
    if not cost:
        return "--"
    seconds = cost.get("train_seconds")
    minutes = f"{seconds / 60:.1f} min" if isinstance(seconds, (int, float)) else "?"
    return f"{_steps(cost)} steps, {minutes}"


def results_section(results: Path | None) -> Section:
    section = Section("Results (held-out test split)")
    path = None if results is None else Path(results) / "results.json"
    if path is None or not path.is_file():
        section.blocks.append(Text(NOT_RUN["results"]))
        return section
    data = _read_json(path)
    costs_path = Path(results) / "train_cost.json"
    costs = _read_json(costs_path) if costs_path.is_file() else {}
    section.blocks.append(Text(
        "Causal evaluation as deployed (the active skill from the estimator's own events), mean ± std over "
        "held-out episodes; Delay@0.9 in ticks (25 Hz synchronized sets), MSE ×10⁻³. Source: "
        f"`{path}`."))
    rows = []
    for task, methods in data.get("tasks", {}).items():
        for label, entry in methods.items():
            agg = entry.get("aggregate", {})
            per_skill = agg.get("per_skill", {})
            key = max(per_skill, key=lambda s: per_skill[s]["mse"].get("mean") or -1.0, default=None)
            key_text = "--" if key is None else f"{key} {_summary(per_skill[key]['mse'], 1e3)}"
            overall = agg.get("overall", {})
            rows.append((task, label, str(entry.get("num_episodes", "?")), _summary(overall.get("delay_ticks"), 1, 2),
                         _summary(overall.get("mse"), 1e3), _summary(overall.get("pearson_r"), 1, 3), key_text,
                         _cost_text(costs.get(f"{task}/{label}"))))
    section.blocks.append(Table(("task", "method", "episodes", "Delay@0.9 ↓", "MSE ×10⁻³ ↓", "Pearson r ↑",
                                 "key skill (highest MSE ×10⁻³)", "training cost"), tuple(rows)))
    for task, methods in data.get("tasks", {}).items():
        skills: list[str] = []
        for entry in methods.values():
            skills += [s for s in entry.get("aggregate", {}).get("per_skill", {}) if s not in skills]
        table_rows = []
        for label, entry in methods.items():
            agg = entry.get("aggregate", {})
            table_rows.append((label, *(_summary(agg.get("per_skill", {}).get(s, {}).get("mse"), 1e3) for s in skills),
                               _summary(agg.get("overall", {}).get("mse"), 1e3)))
        section.blocks += [Text(f"**{task}**: MSE ×10⁻³ per skill"),
                           Table(("method", *skills, "Overall"), tuple(table_rows))]
    return section


def _method_dirs(root: Path) -> list[Path]:
    """The evaluation directories one level under ``root`` (``<results>/<task>/<method>/``, ``<demo>/<task>/``)."""
    return sorted(p.parent for p in root.glob("*/report.json"))


def _episode_figures(report_dir: Path, limit: int, scratch: Path) -> list[tuple[str, bytes]]:
    """Up to ``limit`` (episode, PNG) of one evaluation: its plots, else drawn from its raw curves."""
    plots = sorted((report_dir / "plots").glob("*.png")) if (report_dir / "plots").is_dir() else []
    if plots:
        return [(p.stem, _png(p)) for p in plots[:limit]]
    predictions = sorted((report_dir / "predictions").glob("*.npz")) if (report_dir / "predictions").is_dir() else []
    if not predictions:
        return []
    import numpy as np

    from .plots import plot_episode  # matplotlib only when a figure has to be drawn

    report = _read_json(report_dir / "report.json")
    by_episode = {e.get("episode"): e for e in report.get("episodes", [])}
    out = []
    for path in predictions[:limit]:
        with np.load(path) as curves:
            names = [str(s) for s in curves["skill_names"]]
            episode = by_episode.get(path.stem, {})
            events = [_PlotEvent(int(e["skill_index"]), int(e["outcome"]), int(e["tick"]))
                      for e in episode.get("events", [])]
            target = scratch / f"{_safe(report_dir.name)}_{path.stem}.png"
            plot_episode(target, path.stem, names, curves["progress"], curves["targets"], curves["active"], events,
                         title=f"{path.stem} ({report.get('task', {}).get('name', '')}, "
                               f"{report.get('label') or report_dir.name}, {report.get('active_source', '')})")
        out.append((path.stem, _png(target)))
    return out


@dataclass(frozen=True)
class _PlotEvent:
    """The three fields of an event the episode figure draws."""

    skill_index: int
    outcome: int
    tick: int


def progress_section(results: Path | None, demo: Path | None, per_task: int, scratch: Path) -> Section:
    section = Section("Progress per skill (example episodes)")
    sources = []
    if results is not None and (Path(results) / "results.json").is_file():
        data = _read_json(Path(results) / "results.json")
        for task, methods in data.get("tasks", {}).items():
            label = "SkillFormer" if "SkillFormer" in methods else next(iter(methods), None)
            for d in _method_dirs(Path(results) / task) if (Path(results) / task).is_dir() else []:
                info = _read_json(d / "report.json")
                if info.get("label") == label:
                    sources.append((task, label, d, "held-out test split"))
                    break
    if not sources and _is_dir(demo):
        for d in _method_dirs(Path(demo)):
            info = _read_json(d / "report.json")
            sources.append((info.get("task", {}).get("name", d.name), info.get("label") or d.name, d,
                            "sample recording"))
    blocks: list[Block] = []
    for task, label, report_dir, what in sources:
        for episode, png in _episode_figures(report_dir, per_task, scratch):
            blocks.append(Figure(f"progress_{_safe(task)}_{_safe(episode)}.png", png,
                                 f"{task}, {label}, {episode} ({what}): predicted (blue) vs. target (dashed) "
                                 "progress per skill, events as vertical lines, the estimator's active skill shaded"))
    section.blocks = blocks or [Text(NOT_RUN["progress"])]
    return section


def demo_section(demo: Path | None) -> Section:
    section = Section("Demo evaluation (sample recordings)")
    dirs = _method_dirs(Path(demo)) if _is_dir(demo) else []
    if not dirs:
        section.blocks.append(Text(NOT_RUN["demo"]))
        return section
    rows = []
    for d in dirs:
        r = _read_json(d / "report.json")
        overall = r.get("aggregate", {}).get("overall", {})
        events = sum(len(e.get("events", [])) for e in r.get("episodes", []))
        ticks = sum(int(e.get("num_ticks", 0)) for e in r.get("episodes", []))
        latency = r.get("latency", {}) or {}
        lat = ("--" if latency.get("p50_ms") is None
               else f"{latency['p50_ms']:.1f} / {latency['p99_ms']:.1f}")
        rows.append((r.get("task", {}).get("name", d.name), r.get("label") or "", Path(r.get("checkpoint") or "").name,
                     str(ticks), _summary(overall.get("delay_ticks"), 1, 2), _summary(overall.get("mse"), 1e3),
                     _summary(overall.get("pearson_r"), 1, 3), str(events), lat))
    section.blocks += [
        Text("One synthetic sample recording per task (`bags/`), exported and replayed through the online "
             "estimator with the shipped checkpoint; a single episode, so ± is over its skills only in Overall."),
        Table(("task", "method", "checkpoint", "ticks", "Delay@0.9", "MSE ×10⁻³", "Pearson r", "events",
               "latency p50 / p99 ms"), tuple(rows)),
    ]
    return section


def robustness_section(robustness: Path | None) -> Section:
    from .robustness_result import load_result

    section = Section("Robustness")
    files = []
    if _is_dir(robustness):
        root = Path(robustness)
        files = sorted(root.glob("*/robustness.json")) or sorted(root.glob("robustness.json"))
    if not files:
        section.blocks.append(Text(NOT_RUN["robustness"]))
        return section
    section.blocks.append(Text(
        "The paper's perturbations at test time (brightness, hue, blur, sampling speed, frame reversal, h-flip, "
        "h-flip + swap, tactile blackout, event-memory blackout, event jitter), overall MSE ×10⁻³ (mean ± std "
        "over (episode, skill) pairs; in brackets the change against clean), and the skill whose MSE rose most."))
    for path in files:
        result = load_result(path)
        section.blocks.append(Text(
            f"**{result.task}** ({len(result.episodes)} episodes, {len(result.perturbed)} perturbations, "
            f"{result.environment.get('created_utc', '?')}): {result.headline().replace('x1e-3', '×10⁻³')}"))
        header, rows = result.overall_table()
        section.blocks.append(Table(tuple(header), tuple(tuple(r) for r in rows)))
        if result.perturbed:
            header, rows = result.worst_skill_table()
            section.blocks += [Text("Skill with the largest increase over clean (MSE ×10⁻³):"),
                               Table(tuple(header), tuple(tuple(r) for r in rows))]
        radar = path.parent / f"radar_{result.task}.png"
        if radar.is_file():
            section.blocks.append(Figure(f"radar_{_safe(result.task)}.png", _png(radar),
                                         f"{result.task}: overall MSE per perturbation and model (left), per skill "
                                         "for the largest increase (right); closer to the centre is better"))
    return section


def training_section(checkpoints: Path | None) -> Section:
    section = Section("Training cost")
    files = sorted(Path(checkpoints).glob("*/train_cost.json")) if _is_dir(checkpoints) else []
    if not files:
        section.blocks.append(Text(NOT_RUN["training"]))
        return section
    rows = []
    for path in files:
        cost = _read_json(path)
        seconds = cost.get("train_seconds")
        rows.append((path.parent.name, str(cost.get("config", "")), _steps(cost),
                     "?" if not isinstance(seconds, (int, float)) else f"{seconds / 60:.1f}",
                     str(cost.get("train_args") or "")))
    section.blocks += [
        Text("Wall time of each shipped checkpoint's training (`train_cost.json`, written by "
             "`scripts/train_and_ship.sh`) on the machine that trained it; the project's CPU checkpoints were "
             "trained on a shared 2-core CPU machine, so times vary with its load."),
        Table(("checkpoint", "config", "steps", "train time (min)", "extra arguments"), tuple(rows)),
    ]
    return section
