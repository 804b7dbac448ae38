"""Offline evaluation: run held-out episodes through the online estimator and score every skill.

The paper's protocol (Sec. 4, "Evaluation pipeline"): every skill is queried throughout each held-out
episode and its predicted progress is compared with the targets derived from the annotations. Here
the episodes are replayed tick by tick through :class:`~skillformer_core.estimator.online.OnlineEstimator` -- the
code the live node runs -- so the event memory is filled by the model's own detections (``active_source
="tracker"``, the deployed behaviour) or by the annotated active skill (``"oracle"``). Metrics are those
of :mod:`skillformer_core.evaluation.metrics` (MSE, MAE, Pearson r, Delay@0.9 and the rules for undefined and
censored cases); the result is an :class:`~skillformer_core.evaluation.report.EvalReport`.

:func:`evaluate_many` runs several (model, task) pairs and writes them side by side
(:mod:`skillformer_core.evaluation.combined`).
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Iterable, Literal, Mapping, Sequence

import numpy as np
import torch

from ..engine import check_engine, make_engine
from ..errors import ConfigError, DatasetError
from .metrics import aggregate, episode_metrics, tick_rate_hz
from ..estimator.online import AHEAD_TICKS, EpisodeRun, OnlineEstimator, run_episode
from ..estimator.perturbations import Perturbation
from ..tasks import TaskSpec, resolve_task
from ..model.resolve import ResolvedModel, is_rewind, resolve_model, skill_embeddings_for
from .combined import safe_name, write_combined
from .report import EpisodeEval, EvalReport, run_environment

__all__ = ["EvalSpec", "evaluate", "evaluate_many", "report_from_predictions", "episode_id", "task_of"]


def episode_id(episode: Any, index: int) -> str:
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


def task_of(task: TaskSpec | str | None, episodes: Sequence[Any]) -> TaskSpec:
    """``task`` resolved, else the one task all ``episodes`` name; ConfigError (TaskError when the name
    does not resolve) otherwise."""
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
    ahead_ticks: int = AHEAD_TICKS,
) -> EvalReport:
    """Run ``episodes`` (exported :class:`~skillformer_core.recordings.dataset.EpisodeData`) and score every skill.

    ``checkpoint_or_model``: a checkpoint directory, a loaded checkpoint, a :class:`ResolvedModel`, or a
    model (then pass ``skill_embeddings``). ``task`` defaults to the episodes' task. ``perturbation`` is
    applied to every episode (robustness suite); ``None`` is the clean evaluation.

    ``engine`` computes the ticks (:mod:`skillformer_core.engine`): "torch", or "onnxruntime" with its
    graphs cached next to the checkpoint or in ``onnx_cache_dir`` (required for a model given without a
    checkpoint directory). ``ahead_ticks``: the frames of that many coming ticks are encoded in one call
    (:func:`~skillformer_core.estimator.online.run_episode`; 1 = tick by tick). The ReWiND baseline is a
    clip model outside the per-tick engines: it always runs in torch. The report's ``environment`` names the engine that ran and its version.

    DatasetError for no episodes or one whose skills or targets do not fit the task, ConfigError /
    TaskError when the task cannot be inferred or resolved, CheckpointError when the model or its
    embeddings for the task cannot be had.
    """
    if not episodes:
        raise DatasetError("evaluate() needs at least one episode")
    task = task_of(task, episodes)
    resolved = resolve_model(checkpoint_or_model, skill_embeddings, clip_models=True)
    embeddings = skill_embeddings_for(resolved.skill_embeddings, task)
    if is_rewind(resolved.model):
        return _evaluate_rewind(resolved, embeddings, episodes, task, perturbation, device, label, on_episode)
    low_precision = any(value not in (None, torch.float32) for value in (dtype, encoder_dtype))
    check_engine(engine, device, "bf16" if low_precision else "fp32")
    tick_engine = make_engine(engine, resolved.model, resolved.checkpoint, onnx_cache_dir)
    estimator = OnlineEstimator(resolved.model, task, embeddings, device=device, memory_capacity=memory_capacity,
                                active_source=active_source, dtype=dtype, encoder_dtype=encoder_dtype,
                                engine=tick_engine)
    results: list[EpisodeEval] = []
    for i, episode in enumerate(episodes):
        name = episode_id(episode, i)
        _check_episode(episode, task, name)
        run = run_episode(estimator, episode, perturbation=perturbation, ahead_ticks=ahead_ticks)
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
    :func:`~skillformer_core.evaluation.rewind_predict.rewind_predict_episode`): wrist-image appearance
    and flips, sampling speed and frame reversal; it has no touch or event memory, so tactile
    blackout, memory blackout and event jitter leave its predictions as they are."""
    from .rewind_predict import rewind_predict_episode

    settings = dict(resolved.metadata.get("rewind") or {})
    model = resolved.model.to(device)
    emb = torch.as_tensor(np.asarray(embeddings) if not isinstance(embeddings, torch.Tensor) else embeddings,
                          dtype=torch.float32)
    predictions = {}
    for i, episode in enumerate(episodes):
        name = episode_id(episode, i)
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
    There are no events, latencies or estimator active skills (-1) in such a report. DatasetError for no
    episodes, an episode that does not fit the task, or a missing or mis-shaped curve.
    """
    if not episodes:
        raise DatasetError("report_from_predictions() needs at least one episode")
    task = task_of(task, episodes)
    results: list[EpisodeEval] = []
    for i, episode in enumerate(episodes):
        name = episode_id(episode, i)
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
            report.write(Path(out_dir) / report.task.name / safe_name(spec.label), plots=plots)
        if on_report is not None:
            on_report(spec, report)
        reports.append(report)
    if out_dir is not None:
        write_combined(reports, out_dir)
    return reports

