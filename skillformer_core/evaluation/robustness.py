"""The paper's robustness suite (Fig. robustness, appendix "Robustness"): every model, every perturbation.

:func:`run_suite` evaluates each model on the same held-out episodes clean and under every perturbation
of :func:`~skillformer_core.estimator.perturbations.paper_suite` (or a subset), each run through
:func:`~skillformer_core.evaluation.run.evaluate` -- the causal, as-deployed protocol of ``skillformer-bag
eval`` -- so the clean row is exactly a plain evaluation. It keeps the MSE of every (model, perturbation)
*cell*: per skill (mean +- std over episodes) and overall (over all (episode, skill) pairs), plus the
overall Delay@0.9 and Pearson r.

With a ``cache_dir``, every finished cell is stored as one JSON file keyed by the checkpoint's
``config.json`` digest (which holds the weights' SHA-256), the task (its graph and tracker settings), the
episodes, the active-skill source, the memory capacity and the precision; ``resume=True`` reuses matching cells, so an interrupted suite goes on
where it stopped.

The suite's models, perturbations and cells are defined in
:mod:`~skillformer_core.evaluation.robustness_cells`; what it returns, and the files it writes, in
:mod:`~skillformer_core.evaluation.robustness_result` (tables in
:mod:`~skillformer_core.evaluation.robustness_tables`, the figure in
:mod:`~skillformer_core.evaluation.robustness_radar`). Their public names are importable from here too.
"""

from __future__ import annotations

import hashlib
import json
import os
import time
from pathlib import Path
from typing import Any, Callable, Literal, Mapping, Sequence

import torch

from .. import __version__
from ..errors import ConfigError, DatasetError
from ..estimator.perturbations import Perturbation
from ..fsutil import atomic_write_text as _atomic_write_text
from ..model.resolve import resolve_model
from ..tasks import TaskSpec
from .combined import safe_name
from .report import EpisodeEval, run_environment
from .robustness_cells import (
    CLEAN,
    MSE_SCALE,
    OVERALL_METRICS,
    Increase,
    SuiteCell,
    SuiteModel,
    resolve_perturbations,
)
from .robustness_radar import plot_radar, skill_letters
from .robustness_result import ROBUSTNESS_FORMAT, ROBUSTNESS_VERSION, RobustnessResult, load_result
# episode_id / task_of: the suite keys its cache by the same episode ids and task evaluate() reports.
from .run import episode_id, evaluate, task_of

__all__ = [
    "ROBUSTNESS_FORMAT",
    "CLEAN",
    "SuiteModel",
    "SuiteCell",
    "Increase",
    "RobustnessResult",
    "resolve_perturbations",
    "run_suite",
    "load_result",
    "skill_letters",
    "plot_radar",
    "ROBUSTNESS_VERSION",
    "OVERALL_METRICS",
    "MSE_SCALE",
]

#: format of one cached cell under ``cache_dir``
CELL_FORMAT = "skillformer.robustness_cell"


def _checkpoint_digest(checkpoint: Any) -> str | None:
    """SHA-256 of a checkpoint directory's config.json (it lists the weights' SHA-256); None otherwise."""
    if not isinstance(checkpoint, (str, os.PathLike)):
        return None
    config = Path(checkpoint) / "config.json"
    try:
        return hashlib.sha256(config.read_bytes()).hexdigest()
    except OSError:
        return None


def run_suite(
    models: Sequence[SuiteModel],
    episodes: Sequence[Any],
    task: TaskSpec | str | None = None,
    perturbations: Sequence[str | Perturbation] | None = None,
    active_source: Literal["tracker", "oracle"] = "tracker",
    *,
    device: str = "cpu",
    dtype: torch.dtype | None = None,
    cache_dir: str | Path | None = None,
    resume: bool = False,
    on_episode: Callable[[str, str, EpisodeEval | None], None] | None = None,
    on_cell: Callable[[SuiteCell, bool], None] | None = None,
    engine: str = "torch",
) -> RobustnessResult:
    """Evaluate every model clean and under every perturbation on the same ``episodes``.

    ``perturbations``: names (``"blur:7"``) or :class:`Perturbation` objects; ``None`` = the whole paper
    suite. ``cache_dir``: store each finished cell there; with ``resume``, reuse the stored cells whose
    key matches (checkpoint directories only: an in-memory model has no digest). ``on_episode(model,
    perturbation, episode_eval)`` follows every scored episode (``None`` for each episode of a reused
    cell); ``on_cell(cell, reused)`` every finished cell. ``engine`` computes the ticks (see
    :func:`~skillformer_core.evaluation.run.evaluate`; "onnxruntime" needs checkpoint directories). Both
    engines give the same progress to float rounding, so a stored cell is reused whichever engine made it.
    """
    if not models:
        raise ConfigError("run_suite() needs at least one model")
    if not episodes:
        raise DatasetError("run_suite() needs at least one episode")
    labels = [m.label for m in models]
    if len(set(labels)) != len(labels):
        raise ConfigError(f"model labels must be distinct, got {labels}")
    task = task_of(task, episodes)
    episode_ids = tuple(episode_id(e, i) for i, e in enumerate(episodes))  # the ids evaluate() reports
    chosen = [None, *resolve_perturbations(perturbations)]
    started = time.perf_counter()
    cells: dict[tuple[str, str], SuiteCell] = {}
    checkpoints: dict[str, str | None] = {}
    cache = Path(cache_dir) if cache_dir is not None else None
    for model in models:
        digest = _checkpoint_digest(model.checkpoint)
        checkpoints[model.label] = str(model.checkpoint) if digest is not None else None
        resolved = None  # loaded at the first cell that is not reused
        for perturbation in chosen:
            label = CLEAN if perturbation is None else perturbation.label
            cell_path = key = None
            if cache is not None and digest is not None:
                cell_path = cache / safe_name(model.label) / f"{safe_name(label)}.json"
                key = {"task": task.to_dict(), "checkpoint_config_sha256": digest, "episodes": list(episode_ids),
                       "active_source": active_source, "memory_capacity": model.memory_capacity,
                       "dtype": None if dtype is None else str(dtype), "perturbation": label,
                       "skillformer": __version__}
            cell = _reuse(cell_path, key) if resume else None
            if cell is not None:
                cells[(model.label, label)] = cell
                if on_episode is not None:
                    for _ in cell.episodes:
                        on_episode(model.label, label, None)
                if on_cell is not None:
                    on_cell(cell, True)
                continue
            if resolved is None:
                resolved = resolve_model(model.checkpoint, model.skill_embeddings, clip_models=True)
            cell_started = time.perf_counter()
            report = evaluate(
                resolved, episodes, task, active_source, perturbation, device=device, dtype=dtype,
                memory_capacity=model.memory_capacity, label=model.label, engine=engine,
                on_episode=None if on_episode is None else (
                    lambda result, _m=model.label, _p=label: on_episode(_m, _p, result)),
            )
            cell = SuiteCell.from_report(model.label, report, time.perf_counter() - cell_started)
            cells[(model.label, label)] = cell
            if cell_path is not None:
                document = {"format": CELL_FORMAT, "key": key, "cell": cell.to_dict()}
                _atomic_write_text(cell_path, json.dumps(document, indent=1, allow_nan=False) + "\n")
            if on_cell is not None:
                on_cell(cell, False)
    return RobustnessResult(
        task=task.name, skill_names=task.skill_names, models=tuple(labels),
        perturbations=tuple(CLEAN if p is None else p.label for p in chosen), cells=cells,
        checkpoints=checkpoints, active_source=active_source, episodes=episode_ids,
        environment=run_environment(), wall_s=time.perf_counter() - started,
    )


def _reuse(cell_path: Path | None, key: Mapping[str, Any] | None) -> SuiteCell | None:
    """The stored cell at ``cell_path`` if its key equals ``key``; ``None`` if absent, stale or unreadable."""
    if cell_path is None or key is None or not cell_path.is_file():
        return None
    try:
        stored = json.loads(cell_path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    if not isinstance(stored, dict) or stored.get("format") != CELL_FORMAT or stored.get("key") != key:
        return None
    try:
        return SuiteCell.from_dict(stored["cell"])
    except DatasetError:
        return None
