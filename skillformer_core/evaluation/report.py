"""An evaluation's report: per-episode results, aggregates and the files of :meth:`EvalReport.write`.

- ``report.json``: task, checkpoint path and metadata, model config, active source, perturbation,
  software versions (no git state), per-episode per-skill metrics, every event, aggregates, latency.
- ``report.md``: the paper's table shape -- rows Delay@0.9 / MSE (x1e-3) / MAE (x1e-3) / Pearson r,
  columns = skills + Overall, cells "mean ± std" over episodes -- plus detection statistics.
- ``plots/<episode>.png``: predicted vs. target progress per skill with events and the active skill.
- ``predictions/<episode>.npz``: the raw curves (progress, targets, active skill, tick stamps).

Reports are produced by :func:`~skillformer_core.evaluation.run.evaluate` and
:func:`~skillformer_core.evaluation.run.report_from_predictions`.
"""

from __future__ import annotations

import datetime as _dt
import json
import math
import os
import platform
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np
import torch

from .. import __version__
from ..fsutil import atomic_write_text as _atomic_write_text
from .metrics import Aggregate, SkillMetrics, switch_lags, tracker_agrees
from ..estimator.online import EpisodeRun, EventRecord
from ..tasks import TaskSpec

__all__ = ["REPORT_FORMAT", "REPORT_VERSION", "TABLE_ROWS", "EpisodeEval", "EvalReport", "run_environment"]


REPORT_FORMAT = "skillformer.eval_report"


REPORT_VERSION = 1


#: Table rows of the paper's shape: (metric, label, scale, digits).
TABLE_ROWS: tuple[tuple[str, str, float, int], ...] = (
    ("delay_ticks", "Delay@0.9 (ticks)", 1.0, 2),
    ("mse", "MSE (×10⁻³)", 1e3, 1),
    ("mae", "MAE (×10⁻³)", 1e3, 1),
    ("pearson_r", "Pearson r", 1.0, 3),
)


def _json_float(value: float) -> float | None:
    return None if value is None or (isinstance(value, float) and math.isnan(value)) else float(value)


def _nan_to_none(value: Any) -> Any:
    """``value`` with every NaN float (in nested dicts) as ``None``, for strict JSON."""
    if isinstance(value, Mapping):
        return {k: _nan_to_none(v) for k, v in value.items()}
    return _json_float(value) if isinstance(value, float) else value


def _latency_summary(latency_ms: np.ndarray) -> dict[str, float | None]:
    values = np.asarray(latency_ms, dtype=np.float64)
    if values.size == 0:
        return {"p50_ms": None, "p99_ms": None, "mean_ms": None, "max_ms": None, "ticks": 0}
    return {
        "p50_ms": float(np.percentile(values, 50)),
        "p99_ms": float(np.percentile(values, 99)),
        "mean_ms": float(values.mean()),
        "max_ms": float(values.max()),
        "ticks": int(values.size),
    }


@dataclass(frozen=True)
class EpisodeEval:
    """Scores of one episode plus the run they came from (the run is not serialised)."""

    episode: str
    num_ticks: int
    tick_rate_hz: float
    metrics: dict[str, SkillMetrics]
    events: tuple[EventRecord, ...]
    run: EpisodeRun = field(repr=False, compare=False)
    targets: np.ndarray = field(repr=False, compare=False)  # (T, S)
    annotated_active: np.ndarray = field(repr=False, compare=False)  # (T,)

    def to_dict(self) -> dict[str, Any]:
        return {
            "episode": self.episode,
            "num_ticks": self.num_ticks,
            "tick_rate_hz": _json_float(self.tick_rate_hz),
            "metrics": {name: m.to_dict() for name, m in self.metrics.items()},
            "events": [e.to_dict() for e in self.events],
            "latency": _latency_summary(self.run.latency_ms),
            "active_agreement": _json_float(self.active_agreement),
        }

    @property
    def active_agreement(self) -> float:
        """Fraction of ticks whose active skill (tracker, planner or oracle) agrees with the annotation
        (:func:`~skillformer_core.evaluation.metrics.tracker_agrees`; NaN for a report without an
        estimator, whose ``run.active`` is all -1)."""
        if not self.num_ticks or not (self.run.active >= 0).any():
            return float("nan")
        return float(np.mean(tracker_agrees(self.run.active, self.annotated_active)))


@dataclass
class EvalReport:
    """Everything one evaluation produced, with writers for JSON, Markdown, plots and raw curves."""

    task: TaskSpec
    episodes: list[EpisodeEval]
    aggregate: Aggregate
    active_source: str
    perturbation: str
    memory_capacity: int
    checkpoint: str | None = None
    label: str | None = None
    model_config: dict[str, Any] = field(default_factory=dict)
    checkpoint_metadata: dict[str, Any] = field(default_factory=dict)
    environment: dict[str, Any] = field(default_factory=dict)
    #: MCAP files the per-tick predictions were written to (``skillformer-bag eval --mcap``).
    prediction_mcaps: list[str] = field(default_factory=list)

    @property
    def skill_names(self) -> tuple[str, ...]:
        return self.task.skill_names

    def constant_predictions(self) -> dict[str, Any]:
        """(episode, skill) pairs whose prediction is (nearly) constant while the target moves.

        Such a pair has no Pearson r (:data:`~skillformer_core.evaluation.metrics.NEAR_CONSTANT_STD`); ``per_skill``
        counts them, ``episodes`` lists them with the prediction's std, ``all_skills`` says whether the
        model's output did not follow the input for any skill, and ``message`` is the warning the report
        and the CLI print ("" when there is none)."""
        from .metrics import NEAR_CONSTANT_STD

        flagged = [(e.episode, name, e.metrics[name].prediction_std) for e in self.episodes
                   for name in self.skill_names if e.metrics[name].near_constant]
        moving = sum(1 for e in self.episodes for name in self.skill_names
                     if e.metrics[name].near_constant or not math.isnan(e.metrics[name].pearson_r))
        per_skill = {name: sum(1 for _, s, _ in flagged if s == name) for name in self.skill_names}
        message = ""
        if flagged:
            worst = ", ".join(f"{s} ({n} of {len(self.episodes)})" for s, n in per_skill.items() if n)
            message = (f"{len(flagged)} of {moving} (episode, skill) pairs whose target moves have a (nearly) constant "
                       f"prediction (std < {NEAR_CONSTANT_STD:g}): {worst}; their Pearson r is left out. The model's "
                       "output does not follow its input there (undertrained, or a broken input stream?).")
        return {
            "threshold_std": NEAR_CONSTANT_STD,
            "pairs": len(flagged),
            "pairs_with_moving_target": moving,
            "all_skills": bool(flagged) and len(flagged) == moving,
            "per_skill": per_skill,
            "episodes": [{"episode": ep, "skill": name, "prediction_std": std} for ep, name, std in flagged],
            "message": message,
        }

    @property
    def pairs(self) -> list[SkillMetrics]:
        """All (episode, skill) pairs, for across-task aggregation."""
        return [e.metrics[name] for e in self.episodes for name in self.skill_names]

    def error_by_phase(self) -> dict[str, Any]:
        """Pooled squared error split by phase (:func:`~skillformer_core.evaluation.metrics.error_by_phase`).

        ``per_skill[skill][phase]`` is that phase's contribution to the pooled MSE (summed squared error
        over all episodes / all ticks x skills), so all cells add up to ``pooled_mse``; ``share`` is each
        phase's fraction of it over all skills. (The table's overall MSE is the mean over (episode, skill)
        pairs, equal to the pooled one when all episodes have the same length.)
        """
        from .metrics import PHASES, error_by_phase

        total = np.zeros((len(self.skill_names), len(PHASES)))
        cells = 0
        for ep in self.episodes:
            total += error_by_phase(ep.run.progress, ep.targets, ep.annotated_active)
            cells += ep.num_ticks * len(self.skill_names)
        pooled = total / max(cells, 1)
        overall = float(pooled.sum())
        return {
            "phases": list(PHASES),
            "pooled_mse": overall,
            "per_skill": {name: dict(zip(PHASES, map(float, pooled[i]))) for i, name in enumerate(self.skill_names)},
            "share": {phase: (float(pooled[:, j].sum()) / overall if overall > 0 else 0.0)
                      for j, phase in enumerate(PHASES)},
        }

    def tracking(self) -> dict[str, Any]:
        """How well the active skill was followed: what a planner reading ``active_skill`` gets.

        ``agreement``: fraction of all ticks whose active skill agrees with the annotation
        (:func:`~skillformer_core.evaluation.metrics.tracker_agrees`: the executing skill; on a tick
        where none is executed, none or the next one to be executed); ``per_skill[s]``: of the ticks
        where ``s`` is annotated active, the fraction where the estimator also had ``s`` active;
        ``events_by_trigger``: events fired by the paper's threshold rule vs recovered from a successor (:meth:`SkillTracker.successor_evidence`);
        ``switch_lag[s]``: when the estimator's event for ``s`` came against the end of each annotated
        instance (:func:`~skillformer_core.evaluation.metrics.switch_lags`; ticks, negative early):
        ``instances``, ``missed`` (no event), ``median`` and ``mean_abs`` over the others.
        A report without an estimator (``active_source == "none"``: ReWiND, precomputed curves) has none.
        """
        if not self.episodes or self.active_source == "none":
            return {"agreement": float("nan"), "per_skill": {}, "events_by_trigger": {}, "switch_lag": {}}
        active = np.concatenate([e.run.active for e in self.episodes])
        annotated = np.concatenate([np.asarray(e.annotated_active) for e in self.episodes])
        agrees = np.concatenate([tracker_agrees(e.run.active, e.annotated_active) for e in self.episodes])
        per_skill = {}
        for i, name in enumerate(self.skill_names):
            mask = annotated == i
            per_skill[name] = float(np.mean(active[mask] == i)) if mask.any() else float("nan")
        triggers: dict[str, int] = {}
        for e in self.episodes:
            for ev in e.events:
                triggers[ev.trigger] = triggers.get(ev.trigger, 0) + 1
        lags: list[list[int | None]] = [[] for _ in self.skill_names]
        for e in self.episodes:
            ticks = [[ev.tick for ev in e.events if ev.skill_index == i and ev.trigger != "revision"]
                     for i in range(len(self.skill_names))]
            for i, values in enumerate(switch_lags(ticks, e.annotated_active)):
                lags[i] += values
        switch_lag = {}
        for name, values in zip(self.skill_names, lags):
            got = np.asarray([v for v in values if v is not None], dtype=np.float64)
            switch_lag[name] = {"instances": len(values), "missed": len(values) - int(got.size),
                                "median": float(np.median(got)) if got.size else float("nan"),
                                "mean_abs": float(np.mean(np.abs(got))) if got.size else float("nan")}
        return {"agreement": float(np.mean(agrees)), "per_skill": per_skill,
                "events_by_trigger": triggers, "switch_lag": switch_lag}

    @property
    def latency(self) -> dict[str, float | None]:
        if not self.episodes:
            return _latency_summary(np.zeros(0))
        return _latency_summary(np.concatenate([e.run.latency_ms for e in self.episodes]))

    def to_dict(self) -> dict[str, Any]:
        return {
            "format": REPORT_FORMAT,
            "version": REPORT_VERSION,
            "label": self.label,
            "task": self.task.to_dict(),
            "checkpoint": self.checkpoint,
            "checkpoint_metadata": self.checkpoint_metadata,
            "model_config": self.model_config,
            "active_source": self.active_source,
            "perturbation": self.perturbation,
            "memory_capacity": self.memory_capacity,
            "environment": self.environment,
            "num_episodes": len(self.episodes),
            "aggregate": self.aggregate.to_dict(),
            "latency": self.latency,
            "error_by_phase": self.error_by_phase(),
            "tracking": _nan_to_none(self.tracking()),
            "constant_predictions": self.constant_predictions(),
            "prediction_mcaps": list(self.prediction_mcaps),
            "episodes": [e.to_dict() for e in self.episodes],
        }

    def to_markdown(self) -> str:
        title = self.label or (Path(self.checkpoint).name if self.checkpoint else "model")
        lines = [
            f"# Evaluation: {title} on {self.task.name}",
            "",
            f"- episodes: {len(self.episodes)}, ticks: {sum(e.num_ticks for e in self.episodes)}",
            f"- active skill source: {self.active_source}; event memory K = {self.memory_capacity}; "
            f"perturbation: {self.perturbation}",
        ]
        if self.checkpoint:
            lines.append(f"- checkpoint: `{self.checkpoint}`")
        constant = self.constant_predictions()
        if constant["pairs"]:
            lines += ["", f"> **Warning: near-constant predictions.** {constant['message']}"]
        lines += ["", "Cells are mean ± std over episodes; Overall is over all (episode, skill) pairs.", ""]
        lines += _metric_table(self.skill_names, [(None, self.aggregate)])
        lines += ["", "## Detection", ""]
        lines += _detection_table(self)
        lines += ["", "## Where the error is", ""]
        lines += _phase_table(self.error_by_phase())
        latency = self.latency
        if latency["ticks"]:
            lines += ["", f"Per-tick latency (encode + fuse, this machine): p50 {latency['p50_ms']:.2f} ms, "
                          f"p99 {latency['p99_ms']:.2f} ms over {latency['ticks']} ticks."]
        return "\n".join(lines) + "\n"

    def write(self, out_dir: str | Path, plots: int = 4, predictions: bool = True) -> dict[str, Any]:
        """Write report.json, report.md, ``plots`` episode figures and the raw curves; return the paths."""
        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        written: dict[str, Any] = {
            # allow_nan=False: undefined metrics are null, and a NaN that slipped through is a bug.
            "json": _atomic_write_text(out / "report.json",
                                       json.dumps(self.to_dict(), indent=1, allow_nan=False) + "\n"),
            "markdown": _atomic_write_text(out / "report.md", self.to_markdown()),
            "plots": [],
            "predictions": [],
        }
        if plots > 0:
            from .plots import plot_episode  # matplotlib only when figures are asked for

            for ep in self.episodes[:plots]:
                written["plots"].append(plot_episode(
                    out / "plots" / f"{ep.episode}.png", ep.episode, self.skill_names, ep.run.progress,
                    ep.targets, ep.run.active, ep.events, ep.metrics,
                    title=f"{ep.episode} ({self.task.name}, {self.active_source}, {self.perturbation})",
                ))
        if predictions:
            (out / "predictions").mkdir(exist_ok=True)
            for ep in self.episodes:
                path = out / "predictions" / f"{ep.episode}.npz"
                np.savez_compressed(
                    path, progress=ep.run.progress, targets=ep.targets, active=ep.run.active,
                    annotated_active=ep.annotated_active, tick_stamps_ns=ep.run.tick_stamps_ns,
                    memory_size=ep.run.memory_size, latency_ms=ep.run.latency_ms,
                    skill_names=np.array(self.skill_names),
                )
                written["predictions"].append(path)
        return written


def _metric_table(
    skill_names: Sequence[str], rows: Sequence[tuple[str | None, Aggregate]]
) -> list[str]:
    """Markdown rows: (method,) metric, skills..., Overall. ``rows`` = (method label or None, aggregate)."""
    with_method = any(label is not None for label, _ in rows)
    header = (["Method"] if with_method else []) + ["Metric", *skill_names, "**Overall**"]
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    for label, agg in rows:
        for i, (metric, name, scale, digits) in enumerate(TABLE_ROWS):
            cells = [agg.per_skill[s][metric].format(scale, digits) for s in skill_names]
            cells.append(agg.overall[metric].format(scale, digits))
            prefix = ([label if i == 0 else ""] if with_method else [])
            lines.append("| " + " | ".join(prefix + [name] + cells) + " |")
    return lines


def _phase_table(phases: dict[str, Any]) -> list[str]:
    """Markdown: each skill's contribution to the pooled MSE (x1e-3) before / while / after it is active."""
    names = phases["phases"]
    lines = ["Contribution to the pooled MSE (x1e-3; all cells add up to "
             f"{phases['pooled_mse'] * 1e3:.1f}) by phase of the queried skill: before its annotated instance, "
             "while it is active, after it ended, or in episodes that never execute it.", "",
             "| skill | " + " | ".join(names) + " |", "|" + "---|" * (len(names) + 1)]
    for skill, cells in phases["per_skill"].items():
        lines.append(f"| {skill} | " + " | ".join(f"{cells[n] * 1e3:.1f}" for n in names) + " |")
    lines.append("| **share** | " + " | ".join(f"{phases['share'][n] * 100:.0f}%" for n in names) + " |")
    return lines


def _detection_table(report: EvalReport) -> list[str]:
    agg = report.aggregate
    header = ["", *report.skill_names, "**Overall**"]
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]

    def rate(v: float) -> str:
        return "--" if math.isnan(v) else f"{v:.2f}"

    executed = [sum(e.metrics[s].target_cross_tick is not None for e in report.episodes) for s in report.skill_names]
    lines.append("| episodes where the target crosses 0.9 | " + " | ".join(map(str, executed))
                 + f" | {sum(executed)} |")
    lines.append("| Delay@0.9 (s) | " + " | ".join(agg.per_skill[s]["delay_s"].format(1.0, 2)
                                                   for s in report.skill_names)
                 + f" | {agg.overall['delay_s'].format(1.0, 2)} |")
    lines.append("| never detected (delay censored at episode end) | "
                 + " | ".join(str(agg.censored[s]) for s in report.skill_names) + f" | {agg.overall_censored} |")
    lines.append("| false detection rate (target never crosses) | "
                 + " | ".join(rate(agg.false_detection_rate[s]) for s in report.skill_names)
                 + f" | {rate(agg.overall_false_detection_rate)} |")
    events = [sum(ev.skill_index == i for e in report.episodes for ev in e.events)
              for i in range(len(report.skill_names))]
    lines.append("| events retained (estimator) | " + " | ".join(map(str, events)) + f" | {sum(events)} |")
    if report.active_source == "none":
        return lines  # no estimator, no active skill
    tracking = report.tracking()
    lines.append(f"| active skill agrees with the annotation ({report.active_source}) | "
                 + " | ".join(rate(tracking["per_skill"][s]) for s in report.skill_names)
                 + f" | {rate(tracking['agreement'])} |")
    lag = tracking["switch_lag"]
    lines.append("| its event against the annotated end, ticks: median (mean abs.; missed) | "
                 + " | ".join(_lag_cell(lag[s]) for s in report.skill_names) + " | |")
    recoveries = {"successor": "were recovered from a successor's progress (the task's `successor_evidence`)",
                  "plateau": "ended a continuous skill whose progress had stalled high up (the task's "
                             "`plateau_level`)",
                  "revision": "revised a conditional skill's outcome that its own later progress contradicted "
                              "(the task's `revision_level`)"}
    for trigger, what in recoveries.items():
        count = tracking["events_by_trigger"].get(trigger, 0)
        if count:
            lines += ["", f"{count} of {sum(events)} events {what}, not fired by the skill's own threshold."]
    return lines


def _lag_cell(lag: Mapping[str, Any]) -> str:
    if not lag["instances"]:
        return "–"
    if lag["missed"] == lag["instances"]:
        return f"missed {lag['missed']}"
    cell = f"{lag['median']:+.1f} ({lag['mean_abs']:.1f}"
    return cell + (f"; {lag['missed']} missed)" if lag["missed"] else ")")


def run_environment() -> dict[str, Any]:
    """Where a report was produced: versions, platform, CPU count and torch threads, and when."""
    return {
        "created_utc": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
        "skillformer": __version__,
        "python": sys.version.split()[0],
        "torch": torch.__version__,
        "numpy": np.__version__,
        "platform": platform.platform(),
        "cpus": os.cpu_count(),
        "torch_threads": torch.get_num_threads(),
    }

