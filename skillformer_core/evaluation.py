"""Offline evaluation: run held-out episodes through the online estimator and score every skill.

The paper's protocol (Sec. 4, "Evaluation pipeline"): every skill is queried throughout each held-out
episode and its predicted progress is compared with the targets derived from the annotations. Here
the episodes are replayed tick by tick through :class:`~skillformer_core.online.OnlineEstimator` -- the
code the live node runs -- so the event memory is filled by the model's own detections (``active_source
="tracker"``, the deployed behaviour) or by the annotated active skill (``"oracle"``). Metrics are those
of :mod:`skillformer_core.metrics` (MSE, MAE, Pearson r, Delay@0.9 and the rules for undefined and
censored cases).

Outputs of :meth:`EvalReport.write`:

- ``report.json``: task, checkpoint path and metadata, model config, active source, perturbation,
  software versions (no git state), per-episode per-skill metrics, every event, aggregates, latency.
- ``report.md``: the paper's table shape -- rows Delay@0.9 / MSE (x1e-3) / MAE (x1e-3) / Pearson r,
  columns = skills + Overall, cells "mean ± std" over episodes -- plus detection statistics.
- ``plots/<episode>.png``: predicted vs. target progress per skill with events and the active skill.
- ``predictions/<episode>.npz``: the raw curves (progress, targets, active skill, tick stamps).

:func:`evaluate_many` runs several (model, task) pairs and :func:`combined_markdown` puts them in one
table per task, like the paper's main results, plus an across-task overall table.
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
from typing import Any, Callable, Iterable, Literal, Mapping, Sequence

import numpy as np
import torch
from torch import Tensor, nn

from . import __version__
from .engine import check_engine, make_engine
from .errors import CheckpointError, ConfigError, DatasetError
from .fsutil import atomic_write_text as _atomic_write_text
from .metrics import (
    Aggregate,
    SkillMetrics,
    Summary,
    aggregate,
    episode_metrics,
    summarize_pairs,
    tick_rate_hz,
)
from .online import EpisodeRun, EventRecord, OnlineEstimator, run_episode
from .perturbations import Perturbation
from .tasks import TaskSpec, resolve_task

__all__ = [
    "EpisodeEval",
    "EvalReport",
    "EvalSpec",
    "evaluate",
    "evaluate_many",
    "report_from_predictions",
    "write_combined",
    "combined_markdown",
    "ResolvedModel",
    "resolve_model",
    "across_tasks",
    "combined_dict",
    "skill_embeddings_for",
]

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
        """Fraction of ticks whose active skill (tracker, planner or oracle) is the annotated one (NaN for a
        report without an estimator, whose ``run.active`` is all -1)."""
        if not self.num_ticks or not (self.run.active >= 0).any():
            return float("nan")
        return float(np.mean(self.run.active == self.annotated_active))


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

        Such a pair has no Pearson r (:data:`~skillformer_core.metrics.NEAR_CONSTANT_STD`); ``per_skill``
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
        """Pooled squared error split by phase (:func:`~skillformer_core.metrics.error_by_phase`).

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

        ``agreement``: fraction of all ticks whose active skill equals the annotated one (-1 = none on
        both sides counts as agreement); ``per_skill[s]``: of the ticks where ``s`` is annotated active,
        the fraction where the estimator also had ``s`` active; ``events_by_trigger``: events fired by the
        paper's threshold rule vs recovered from a successor (:meth:`SkillTracker.successor_evidence`).
        A report without an estimator (``active_source == "none"``: ReWiND, precomputed curves) has none.
        """
        if not self.episodes or self.active_source == "none":
            return {"agreement": float("nan"), "per_skill": {}, "events_by_trigger": {}}
        active = np.concatenate([e.run.active for e in self.episodes])
        annotated = np.concatenate([np.asarray(e.annotated_active) for e in self.episodes])
        per_skill = {}
        for i, name in enumerate(self.skill_names):
            mask = annotated == i
            per_skill[name] = float(np.mean(active[mask] == i)) if mask.any() else float("nan")
        triggers: dict[str, int] = {}
        for e in self.episodes:
            for ev in e.events:
                triggers[ev.trigger] = triggers.get(ev.trigger, 0) + 1
        return {"agreement": float(np.mean(active == annotated)), "per_skill": per_skill,
                "events_by_trigger": triggers}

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
    recovered = tracking["events_by_trigger"].get("successor", 0)
    if recovered:
        lines += ["", f"{recovered} of {sum(events)} events were recovered from a successor's progress "
                  "(the task's `successor_evidence`), not fired by the skill's own threshold."]
    return lines


# --------------------------------------------------------------------------------------- models


def skill_embeddings_for(source: Any, task: TaskSpec) -> Tensor:
    """``(S, E)`` embeddings of ``task``'s vocabulary in its order, from what a checkpoint stores.

    Accepts a :class:`~skillformer_core.model.text.SkillEmbeddings`, a mapping ``task name -> that``
    (a checkpoint serving several tasks), or an ``(S, E)`` tensor already in task order.
    """
    if source is None:
        raise CheckpointError(f"no skill embeddings for task {task.name!r}: pass skill_embeddings=")
    if isinstance(source, Tensor):
        if source.ndim != 2 or source.shape[0] != task.num_skills:
            raise CheckpointError(
                f"skill embeddings of shape {tuple(source.shape)} do not fit task {task.name!r} "
                f"({task.num_skills} skills)"
            )
        return source
    if hasattr(source, "for_task"):
        return source.for_task(task)
    if isinstance(source, Mapping):
        if task.name not in source:
            raise CheckpointError(
                f"the checkpoint has no skill embeddings for task {task.name!r}; it has {sorted(source)}"
            )
        return skill_embeddings_for(source[task.name], task)
    raise CheckpointError(f"unsupported skill embeddings {type(source).__name__} for task {task.name!r}")


@dataclass(frozen=True)
class ResolvedModel:
    model: nn.Module
    skill_embeddings: Any
    checkpoint: str | None
    metadata: dict[str, Any]


def resolve_model(source: Any, skill_embeddings: Any = None, clip_models: bool = False) -> ResolvedModel:
    """A model and its skill embeddings from a checkpoint directory, a loaded checkpoint or a module.

    ``clip_models``: also accept the ReWiND baseline (a clip model, not a per-tick window model).
    """
    if isinstance(source, ResolvedModel):
        if skill_embeddings is None:
            return source
        return ResolvedModel(source.model, skill_embeddings, source.checkpoint, source.metadata)
    checkpoint: str | None = None
    if isinstance(source, (str, os.PathLike)):
        from .model.checkpoint import load_checkpoint  # torch model package only when a path is given

        checkpoint = str(source)
        source = load_checkpoint(source)
    if isinstance(source, nn.Module):
        model, metadata, embeddings = source, {}, skill_embeddings
    else:
        model = getattr(source, "model", None)
        if not isinstance(model, nn.Module):
            raise CheckpointError(f"cannot evaluate a {type(source).__name__}: expected a checkpoint directory, "
                                  "a loaded checkpoint (.model) or a model")
        metadata = dict(getattr(source, "metadata", None) or {})
        embeddings = skill_embeddings if skill_embeddings is not None else getattr(source, "skill_embeddings", None)
        if checkpoint is None and getattr(source, "path", None) is not None:
            checkpoint = str(source.path)
    missing = [name for name in ("encode_rgb", "encode_tactile", "fuse") if not callable(getattr(model, name, None))]
    if missing and not (clip_models and _is_rewind(model)):
        raise CheckpointError(
            f"{checkpoint or type(model).__name__}: a {type(model).__name__} is not a per-tick window model "
            f"(no {', '.join(missing)}); score its predictions with report_from_predictions()"
        )
    return ResolvedModel(model, embeddings, checkpoint, metadata)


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


def _episode_id(episode: Any, index: int) -> str:
    for attr in ("episode", "episode_id", "name"):
        value = getattr(episode, attr, None)
        if isinstance(value, str) and value:
            return value
    return f"episode_{index:04d}"


def _check_episode(episode: Any, task: TaskSpec, name: str) -> None:
    names = getattr(episode, "skill_names", None)
    if names is not None and tuple(names) != task.skill_names:
        raise DatasetError(f"episode {name}: skill names {list(names)} differ from task {task.name!r}'s "
                           f"{list(task.skill_names)}")
    targets = np.asarray(episode.targets)
    if targets.shape != (int(episode.num_ticks), task.num_skills):
        raise DatasetError(f"episode {name}: targets shape {targets.shape} != ({episode.num_ticks}, "
                           f"{task.num_skills})")


def _task_of(task: TaskSpec | str | None, episodes: Sequence[Any]) -> TaskSpec:
    if isinstance(task, TaskSpec):
        return task
    if isinstance(task, str):
        return resolve_task(task)
    names = {getattr(e, "task", None) for e in episodes}
    names.discard(None)
    if len(names) != 1:
        raise ConfigError(f"cannot infer the task from the episodes (tasks {sorted(map(str, names))}); pass task=")
    return resolve_task(str(names.pop()))


def evaluate(
    checkpoint_or_model: Any,
    episodes: Sequence[Any],
    task: TaskSpec | str | None = None,
    active_source: Literal["tracker", "oracle"] = "tracker",
    perturbation: Perturbation | None = None,
    *,
    skill_embeddings: Any = None,
    device: str = "cpu",
    dtype: torch.dtype | None = None,
    memory_capacity: int | None = None,
    label: str | None = None,
    on_episode: Callable[[EpisodeEval], None] | None = None,
    encoder_dtype: torch.dtype | None = None,
    engine: str = "torch",
    onnx_cache_dir: str | Path | None = None,
) -> EvalReport:
    """Run ``episodes`` (exported :class:`~skillformer_core.dataset.EpisodeData`) and score every skill.

    ``checkpoint_or_model``: a checkpoint directory, a loaded checkpoint, a :class:`ResolvedModel`, or a
    model (then pass ``skill_embeddings``). ``task`` defaults to the episodes' task. ``perturbation`` is
    applied to every episode (robustness suite); ``None`` is the clean evaluation.

    ``engine`` computes the ticks (:mod:`skillformer_core.engine`): "torch", or "onnxruntime" with its
    graphs cached next to the checkpoint or in ``onnx_cache_dir`` (required for a model given without a
    checkpoint directory). The ReWiND baseline is a clip model outside the per-tick engines: it always
    runs in torch. The report's ``environment`` names the engine that ran and its version.
    """
    if not episodes:
        raise DatasetError("evaluate() needs at least one episode")
    task = _task_of(task, episodes)
    resolved = resolve_model(checkpoint_or_model, skill_embeddings, clip_models=True)
    embeddings = skill_embeddings_for(resolved.skill_embeddings, task)
    if _is_rewind(resolved.model):
        return _evaluate_rewind(resolved, embeddings, episodes, task, perturbation, device, label, on_episode)
    low_precision = any(value not in (None, torch.float32) for value in (dtype, encoder_dtype))
    check_engine(engine, device, "bf16" if low_precision else "fp32")
    tick_engine = make_engine(engine, resolved.model, resolved.checkpoint, onnx_cache_dir)
    estimator = OnlineEstimator(resolved.model, task, embeddings, device=device, memory_capacity=memory_capacity,
                                active_source=active_source, dtype=dtype, encoder_dtype=encoder_dtype,
                                engine=tick_engine)
    results: list[EpisodeEval] = []
    for i, episode in enumerate(episodes):
        name = _episode_id(episode, i)
        _check_episode(episode, task, name)
        run = run_episode(estimator, episode, perturbation=perturbation)
        targets = np.asarray(episode.targets, dtype=np.float32)
        rate = tick_rate_hz(run.tick_stamps_ns)
        metrics = episode_metrics(run.progress, targets, task.skill_names, rate_hz=rate)
        result = EpisodeEval(
            episode=name, num_ticks=run.num_ticks, tick_rate_hz=rate, metrics=metrics, events=run.events,
            run=run, targets=targets, annotated_active=np.asarray(episode.active, dtype=np.int64),
        )
        results.append(result)
        if on_episode is not None:
            on_episode(result)
    config = getattr(resolved.model, "config", None)
    return EvalReport(
        task=task,
        episodes=results,
        aggregate=aggregate([r.metrics for r in results], task.skill_names),
        active_source=active_source,
        perturbation=(perturbation or Perturbation()).label,
        memory_capacity=estimator.memory.capacity,
        checkpoint=resolved.checkpoint,
        label=label,
        model_config=config.to_dict() if hasattr(config, "to_dict") else {},
        checkpoint_metadata=_jsonable(resolved.metadata),
        environment={**run_environment(), "engine": estimator.engine.name,
                     "engine_version": estimator.engine.version},
    )


def _is_rewind(model: Any) -> bool:
    from .model.rewind import ReWiNDModel

    return isinstance(model, ReWiNDModel)


def _evaluate_rewind(
    resolved: ResolvedModel,
    embeddings: Any,
    episodes: Sequence[Any],
    task: TaskSpec,
    perturbation: Perturbation | None,
    device: str,
    label: str | None,
    on_episode: Callable[[EpisodeEval], None] | None,
) -> EvalReport:
    """The ReWiND baseline: causal clips of its frozen frame features (as it was trained), then the
    same metrics as every other model. A perturbation acts through the hooks a clip model has (see
    :func:`~skillformer_core.model.rewind_inference.rewind_predict_episode`): wrist-image appearance
    and flips, sampling speed and frame reversal; it has no touch or event memory, so tactile
    blackout, memory blackout and event jitter leave its predictions as they are."""
    from .model.rewind_inference import rewind_predict_episode

    settings = dict(resolved.metadata.get("rewind") or {})
    model = resolved.model.to(device)
    emb = torch.as_tensor(np.asarray(embeddings) if not isinstance(embeddings, torch.Tensor) else embeddings,
                          dtype=torch.float32)
    predictions = {}
    for i, episode in enumerate(episodes):
        name = _episode_id(episode, i)
        _check_episode(episode, task, name)
        predictions[name] = rewind_predict_episode(
            model, episode, task, emb, frame_stride=int(settings.get("frame_stride", 4)),
            clip_frames=settings.get("clip_frames"), perturbation=perturbation)
    config = getattr(resolved.model, "config", None)
    report = report_from_predictions(
        predictions, episodes, task, label=label, checkpoint=resolved.checkpoint,
        model_config=config.to_dict() if hasattr(config, "to_dict") else None,
        perturbation=(perturbation or Perturbation()).label)
    if on_episode is not None:
        for result in report.episodes:
            on_episode(result)
    return report


def report_from_predictions(
    predictions: Mapping[str, np.ndarray],
    episodes: Sequence[Any],
    task: TaskSpec | str | None = None,
    label: str | None = None,
    checkpoint: str | None = None,
    model_config: Mapping[str, Any] | None = None,
    perturbation: str = "clean",
) -> EvalReport:
    """Score precomputed progress curves ``{episode id: (T, S)}`` with the same metrics and tables.

    For models that are not per-tick window models (e.g. the ReWiND baseline, which re-reads a clip per
    query): they produce their curves their own way and are reported side by side with the others.
    There are no events, latencies or estimator active skills (-1) in such a report.
    """
    if not episodes:
        raise DatasetError("report_from_predictions() needs at least one episode")
    task = _task_of(task, episodes)
    results: list[EpisodeEval] = []
    for i, episode in enumerate(episodes):
        name = _episode_id(episode, i)
        _check_episode(episode, task, name)
        if name not in predictions:
            raise DatasetError(f"no predictions for episode {name!r}")
        progress = np.asarray(predictions[name], dtype=np.float32)
        num_ticks = int(episode.num_ticks)
        if progress.shape != (num_ticks, task.num_skills):
            raise DatasetError(
                f"episode {name}: predictions shape {progress.shape} != ({num_ticks}, {task.num_skills})"
            )
        stamps = np.asarray(episode.tick_stamps_ns, dtype=np.int64)
        run = EpisodeRun(episode=name, progress=progress, active=np.full(num_ticks, -1, dtype=np.int64),
                         memory_size=np.zeros(num_ticks, dtype=np.int64), latency_ms=np.zeros(0),
                         tick_stamps_ns=stamps)
        rate = tick_rate_hz(stamps)
        targets = np.asarray(episode.targets, dtype=np.float32)
        results.append(EpisodeEval(
            episode=name, num_ticks=num_ticks, tick_rate_hz=rate,
            metrics=episode_metrics(progress, targets, task.skill_names, rate_hz=rate), events=(), run=run,
            targets=targets, annotated_active=np.asarray(episode.active, dtype=np.int64),
        ))
    return EvalReport(
        task=task, episodes=results, aggregate=aggregate([r.metrics for r in results], task.skill_names),
        active_source="none", perturbation=perturbation, memory_capacity=0, checkpoint=checkpoint, label=label,
        model_config=dict(model_config or {}), environment=run_environment(),
    )


def _jsonable(value: Any) -> Any:
    """Drop what JSON cannot hold (tensors, arrays) from checkpoint metadata, keeping the rest."""
    try:
        json.dumps(value)
        return value
    except TypeError:
        if isinstance(value, Mapping):
            return {str(k): _jsonable(v) for k, v in value.items()}
        if isinstance(value, (list, tuple)):
            return [_jsonable(v) for v in value]
        return repr(value)


# --------------------------------------------------------------------------------------- many models


@dataclass(frozen=True)
class EvalSpec:
    """One row group of a combined table: a model (label + checkpoint) evaluated on one task."""

    label: str
    checkpoint: Any  # directory, loaded checkpoint, or model (with skill_embeddings)
    task: TaskSpec | str
    episodes: Sequence[Any]
    active_source: Literal["tracker", "oracle"] = "tracker"
    perturbation: Perturbation | None = None
    skill_embeddings: Any = None
    memory_capacity: int | None = None


def evaluate_many(
    specs: Iterable[EvalSpec],
    out_dir: str | Path | None = None,
    plots: int = 0,
    device: str = "cpu",
    on_report: Callable[[EvalSpec, EvalReport], None] | None = None,
) -> list[EvalReport]:
    """Evaluate every spec; with ``out_dir``, write each report under ``<out_dir>/<task>/<label>/`` and
    the combined ``results.md`` / ``results.json`` at the top."""
    reports: list[EvalReport] = []
    for spec in specs:
        report = evaluate(spec.checkpoint, spec.episodes, spec.task, spec.active_source, spec.perturbation,
                          skill_embeddings=spec.skill_embeddings, device=device,
                          memory_capacity=spec.memory_capacity, label=spec.label)
        if out_dir is not None:
            report.write(Path(out_dir) / report.task.name / _safe_name(spec.label), plots=plots)
        if on_report is not None:
            on_report(spec, report)
        reports.append(report)
    if out_dir is not None:
        write_combined(reports, out_dir)
    return reports


def write_combined(reports: Sequence[EvalReport], out_dir: str | Path) -> None:
    """The combined ``results.md`` / ``results.json`` of ``reports`` under ``out_dir`` (atomically)."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    _atomic_write_text(out / "results.md", combined_markdown(reports))
    _atomic_write_text(out / "results.json", json.dumps(combined_dict(reports), indent=1, allow_nan=False) + "\n")


def _safe_name(label: str) -> str:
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
