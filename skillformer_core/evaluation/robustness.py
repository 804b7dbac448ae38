"""The paper's robustness suite (Fig. robustness, appendix "Robustness"): every model, every perturbation.

:func:`run_suite` evaluates each model on the same held-out episodes clean and under every perturbation
of :func:`~skillformer_core.estimator.perturbations.paper_suite` (or a subset), each run through
:func:`~skillformer_core.evaluation.run.evaluate` -- the causal, as-deployed protocol of ``skillformer-bag
eval`` -- so the clean row is exactly a plain evaluation. It keeps the MSE of every (model, perturbation)
*cell*: per skill (mean +- std over episodes) and overall (over all (episode, skill) pairs), plus the
overall Delay@0.9 and Pearson r.

:meth:`RobustnessResult.write` writes, each file atomically (temp + rename):

- ``robustness.json``: every cell, the episodes, the models and their checkpoints, the largest increase;
- ``robustness.md``: in the paper's units (MSE x1e-3): rows = perturbation:level, columns = models, then
  the skill with the largest increase per cell, then one per-skill table per model;
- ``radar_<task>.png``: the figure. Left, as in the paper: one spoke per perturbation, one polygon per
  model (its overall MSE; closer to the centre is better), its clean value as a dashed circle, and at
  each spoke a letter in the model's colour naming the skill with the largest error increase over clean.
  Right: the skills as spokes for the model and perturbation with the largest per-skill increase, clean
  dashed; that skill is starred and named in the title.

The radius is ``log10(1 + MSE x1e3)`` with ticks labelled in MSE x1e-3: blackouts raise the error by
orders of magnitude, which a linear radius would turn into one spike and a dot.

With a ``cache_dir``, every finished cell is stored as one JSON file keyed by the checkpoint's
``config.json`` digest (which holds the weights' SHA-256), the episodes, the active-skill source, the
memory capacity and the precision; ``resume=True`` reuses matching cells, so an interrupted suite goes on
where it stopped.
"""

from __future__ import annotations

import hashlib
import io
import json
import math
import os
import re
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Literal, Mapping, Sequence

import numpy as np
import torch

from .. import __version__
from ..fsutil import atomic_write_bytes as _atomic_write_bytes
from ..fsutil import atomic_write_text as _atomic_write_text
from ..errors import ConfigError, DatasetError
from ..formats import check_header
# episode_id / task_of: the suite keys its cache by the same episode ids and task evaluate() reports.
from ..model.resolve import resolve_model
from .report import EpisodeEval, EvalReport, run_environment
from .combined import safe_name
from .run import episode_id, evaluate, task_of
from .metrics import Summary
from ..estimator.perturbations import Perturbation, paper_suite, parse_perturbation
from ..tasks import TaskSpec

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
]

ROBUSTNESS_FORMAT = "skillformer.robustness"
ROBUSTNESS_VERSION = 1
CELL_FORMAT = "skillformer.robustness_cell"
CLEAN = "clean"
#: overall metrics kept per cell besides the per-skill MSE
OVERALL_METRICS = ("mse", "delay_ticks", "pearson_r")
MSE_SCALE = 1e3  # tables and figures print MSE x1e-3, like the paper


@dataclass(frozen=True)
class SuiteModel:
    """One column of the suite: a method name and what :func:`~skillformer_core.evaluation.run.evaluate` takes."""

    label: str
    checkpoint: Any  # checkpoint directory, loaded checkpoint, ResolvedModel, or model (+ skill_embeddings)
    skill_embeddings: Any = None
    memory_capacity: int | None = None

    def __post_init__(self) -> None:
        if not isinstance(self.label, str) or not self.label.strip():
            raise ConfigError(f"SuiteModel.label must be a non-empty string, got {self.label!r}")


def _summary_from(data: Mapping[str, Any]) -> Summary:
    mean, std = data.get("mean"), data.get("std")
    return Summary(math.nan if mean is None else float(mean), math.nan if std is None else float(std),
                   int(data.get("count", 0)))


@dataclass(frozen=True)
class SuiteCell:
    """One model under one perturbation: MSE per skill (over episodes) and overall metrics."""

    model: str
    perturbation: str
    mse: dict[str, Summary]  # skill -> MSE mean +- std over episodes
    overall: dict[str, Summary]  # "mse", "delay_ticks", "pearson_r" over all (episode, skill) pairs
    episodes: tuple[str, ...]
    wall_s: float

    @classmethod
    def from_report(cls, model: str, report: EvalReport, wall_s: float) -> "SuiteCell":
        agg = report.aggregate
        return cls(
            model=model, perturbation=report.perturbation,
            mse={name: agg.per_skill[name]["mse"] for name in report.skill_names},
            overall={metric: agg.overall[metric] for metric in OVERALL_METRICS},
            episodes=tuple(e.episode for e in report.episodes), wall_s=float(wall_s),
        )

    def to_dict(self) -> dict[str, Any]:
        return {
            "model": self.model, "perturbation": self.perturbation,
            "mse": {name: s.to_dict() for name, s in self.mse.items()},
            "overall": {metric: s.to_dict() for metric, s in self.overall.items()},
            "episodes": list(self.episodes), "wall_s": self.wall_s,
        }

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> "SuiteCell":
        try:
            return cls(
                model=str(data["model"]), perturbation=str(data["perturbation"]),
                mse={str(k): _summary_from(v) for k, v in data["mse"].items()},
                overall={str(k): _summary_from(v) for k, v in data["overall"].items()},
                episodes=tuple(str(e) for e in data["episodes"]), wall_s=float(data.get("wall_s", 0.0)),
            )
        except (KeyError, TypeError, AttributeError, ValueError) as exc:
            raise DatasetError(f"malformed robustness cell: {exc!r}") from None


@dataclass(frozen=True)
class Increase:
    """A skill's MSE change under a perturbation, against the same model's clean run (means, not x1e-3)."""

    model: str
    perturbation: str
    skill: str
    clean_mse: float
    perturbed_mse: float

    @property
    def increase(self) -> float:
        return self.perturbed_mse - self.clean_mse

    def to_dict(self) -> dict[str, Any]:
        return {"model": self.model, "perturbation": self.perturbation, "skill": self.skill,
                "clean_mse": self.clean_mse, "perturbed_mse": self.perturbed_mse, "increase": self.increase}


def skill_letters(skill_names: Sequence[str]) -> dict[str, str]:
    """Short labels for the figure, like the paper's R / A / S / T / I / W.

    The verb's initial plus the skill's digits (``"reach box 2"`` -> ``R2``); where two skills would
    share one, the initials of every word (``"reach bulb"`` -> ``RB``, ``"reach lamp socket"`` -> ``RLS``),
    and a counter if even those collide.
    """
    def digits(name: str) -> str:
        return "".join(re.findall(r"\d+", name))

    def initials(name: str, every_word: bool) -> str:
        words = [w for w in re.split(r"\s+", name.strip()) if w and not w.isdigit()]
        letters = "".join(w[0] for w in (words if every_word else words[:1])).upper() or "?"
        return letters + digits(name)

    short = {name: initials(name, every_word=False) for name in skill_names}
    for every_word in (True, None):
        counts: dict[str, int] = {}
        for value in short.values():
            counts[value] = counts.get(value, 0) + 1
        clashing = [name for name in skill_names if counts[short[name]] > 1]
        if not clashing:
            break
        for i, name in enumerate(clashing):
            short[name] = initials(name, every_word=True) if every_word else f"{short[name]}{i + 1}"
    return short


def _finite(value: float) -> bool:
    return value is not None and not math.isnan(value)


@dataclass
class RobustnessResult:
    """Every (model, perturbation) cell of one task; ``perturbations[0]`` is ``"clean"``."""

    task: str
    skill_names: tuple[str, ...]
    models: tuple[str, ...]
    perturbations: tuple[str, ...]
    cells: dict[tuple[str, str], SuiteCell]
    checkpoints: dict[str, str | None]
    active_source: str
    episodes: tuple[str, ...]
    environment: dict[str, Any]
    wall_s: float = 0.0

    def __post_init__(self) -> None:
        if not self.perturbations or self.perturbations[0] != CLEAN:
            raise ConfigError(f"RobustnessResult.perturbations must start with {CLEAN!r}, got {self.perturbations}")
        missing = [(m, p) for m in self.models for p in self.perturbations if (m, p) not in self.cells]
        if missing:
            raise ConfigError(f"RobustnessResult of {self.task}: no cell for {missing[:3]}")

    def cell(self, model: str, perturbation: str) -> SuiteCell:
        return self.cells[(model, perturbation)]

    @property
    def perturbed(self) -> tuple[str, ...]:
        """The perturbation labels, clean left out (the figure's spokes)."""
        return self.perturbations[1:]

    def increases(self, model: str, perturbation: str) -> list[Increase]:
        """Per-skill MSE change of ``model`` under ``perturbation`` (skills whose MSE is defined in both)."""
        clean, cell = self.cell(model, CLEAN), self.cell(model, perturbation)
        return [Increase(model, perturbation, name, clean.mse[name].mean, cell.mse[name].mean)
                for name in self.skill_names if _finite(clean.mse[name].mean) and _finite(cell.mse[name].mean)]

    def largest_increase(self, model: str | None = None, perturbation: str | None = None) -> Increase | None:
        """The skill whose MSE rose most over clean, among the given model / perturbation (default: all).

        ``None`` when there is nothing to compare (only the clean run). Ties go to the first in table
        order (models, then perturbations, then skills).
        """
        models = self.models if model is None else (model,)
        perturbations = self.perturbed if perturbation is None else (perturbation,)
        best: Increase | None = None
        for m in models:
            for p in perturbations:
                if p == CLEAN:
                    continue
                for inc in self.increases(m, p):
                    if best is None or inc.increase > best.increase:
                        best = inc
        return best

    # ------------------------------------------------------------------------------------ serialise

    def to_dict(self) -> dict[str, Any]:
        largest = self.largest_increase()
        return {
            "format": ROBUSTNESS_FORMAT,
            "version": ROBUSTNESS_VERSION,
            "task": self.task,
            "skill_names": list(self.skill_names),
            "models": [{"label": m, "checkpoint": self.checkpoints.get(m)} for m in self.models],
            "perturbations": list(self.perturbations),
            "active_source": self.active_source,
            "episodes": list(self.episodes),
            "mse_units": "raw (tables and figures multiply by 1e3)",
            "cells": {m: {p: self.cell(m, p).to_dict() for p in self.perturbations} for m in self.models},
            "largest_increase": None if largest is None else largest.to_dict(),
            "largest_increase_per_cell": {
                m: {p: (lambda inc: None if inc is None else inc.to_dict())(self.largest_increase(m, p))
                    for p in self.perturbed}
                for m in self.models
            },
            "environment": self.environment,
            "wall_s": self.wall_s,
        }

    @classmethod
    def from_dict(cls, data: Mapping[str, Any], source: str = "robustness.json") -> "RobustnessResult":
        check_header(data, ROBUSTNESS_FORMAT, ROBUSTNESS_VERSION, source, DatasetError)
        try:
            models = tuple(str(m["label"]) for m in data["models"])
            cells = {(m, p): SuiteCell.from_dict(cell)
                     for m, by_pert in data["cells"].items() for p, cell in by_pert.items()}
            return cls(
                task=str(data["task"]), skill_names=tuple(data["skill_names"]), models=models,
                perturbations=tuple(data["perturbations"]), cells=cells,
                checkpoints={str(m["label"]): m.get("checkpoint") for m in data["models"]},
                active_source=str(data.get("active_source", "tracker")),
                episodes=tuple(data.get("episodes", ())), environment=dict(data.get("environment", {})),
                wall_s=float(data.get("wall_s", 0.0)),
            )
        except (KeyError, TypeError, AttributeError) as exc:
            raise DatasetError(f"{source}: malformed {ROBUSTNESS_FORMAT} document ({exc!r})") from None

    # ------------------------------------------------------------------------------------ tables

    def overall_table(self) -> tuple[list[str], list[list[str]]]:
        """Header and rows: perturbation, then per model "MSE mean ± std (change of the mean)" x1e-3."""
        header = ["perturbation", *self.models]
        rows = []
        for p in self.perturbations:
            cells = [p]
            for m in self.models:
                summary = self.cell(m, p).overall["mse"]
                text = summary.format(MSE_SCALE, 1)
                clean = self.cell(m, CLEAN).overall["mse"].mean
                if p != CLEAN and summary.count and _finite(clean):
                    text += f" ({(summary.mean - clean) * MSE_SCALE:+.1f})"
                cells.append(text)
            rows.append(cells)
        return header, rows

    def worst_skill_table(self) -> tuple[list[str], list[list[str]]]:
        """Header and rows: perturbation, then per model the skill with the largest increase and by how much."""
        header = ["perturbation", *self.models]
        rows = []
        for p in self.perturbed:
            cells = [p]
            for m in self.models:
                inc = self.largest_increase(m, p)
                cells.append("--" if inc is None else f"{inc.skill} {inc.increase * MSE_SCALE:+.1f}")
            rows.append(cells)
        return header, rows

    def skill_table(self, model: str) -> tuple[list[str], list[list[str]]]:
        """Header and rows of one model: perturbation, MSE mean per skill x1e-3, Overall; the skill with
        the largest increase of each row in bold."""
        header = ["perturbation", *self.skill_names, "Overall"]
        rows = []
        for p in self.perturbations:
            cell = self.cell(model, p)
            worst = None if p == CLEAN else self.largest_increase(model, p)
            cells = [p]
            for name in self.skill_names:
                s = cell.mse[name]
                text = "--" if not s.count else f"{s.mean * MSE_SCALE:.1f}"
                cells.append(f"**{text}**" if worst is not None and worst.skill == name else text)
            overall = cell.overall["mse"]
            cells.append("--" if not overall.count else f"{overall.mean * MSE_SCALE:.1f}")
            rows.append(cells)
        return header, rows

    def headline(self) -> str:
        largest = self.largest_increase()
        if largest is None:
            return "only the clean run: no perturbation to compare"
        return (f"largest per-skill increase over clean: {largest.skill} ({largest.model}, "
                f"{largest.perturbation}): {largest.clean_mse * MSE_SCALE:.1f} -> "
                f"{largest.perturbed_mse * MSE_SCALE:.1f} ({largest.increase * MSE_SCALE:+.1f}) x1e-3")

    def to_markdown(self, radar: str | None = None) -> str:
        lines = [
            f"# Robustness: {self.task}",
            "",
            f"- models: {', '.join(self.models)}; episodes: {len(self.episodes)} ({', '.join(self.episodes)}); "
            f"active skill source: {self.active_source}; perturbations: {len(self.perturbed)}",
            "- MSE ×10⁻³, mean ± std over all (episode, skill) pairs; in brackets the change of the mean "
            "against the same model's clean run.",
            f"- {self.headline().replace('x1e-3', '×10⁻³')}",
            "",
            "## Overall MSE (×10⁻³)",
            "",
        ]
        lines += _markdown_table(*self.overall_table())
        if self.perturbed:
            lines += ["", "## Skill with the largest increase over clean (MSE ×10⁻³)", ""]
            lines += _markdown_table(*self.worst_skill_table())
        for model in self.models:
            lines += ["", f"## Per skill: {model} (MSE ×10⁻³, mean over episodes; bold = largest increase)", ""]
            lines += _markdown_table(*self.skill_table(model))
        if radar:
            lines += ["", f"![robustness radar of {self.task}]({radar})"]
        return "\n".join(lines) + "\n"

    # ------------------------------------------------------------------------------------ files

    def write(self, out_dir: str | Path, radar: bool = True) -> dict[str, Path]:
        """Write robustness.json, robustness.md and (``radar``) ``radar_<task>.png``, each atomically."""
        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        written: dict[str, Path] = {}
        radar_name = f"radar_{self.task}.png"
        if radar:
            written["radar"] = plot_radar(self, out / radar_name)
        written["json"] = _atomic_write_text(out / "robustness.json",
                                             json.dumps(self.to_dict(), indent=1, allow_nan=False) + "\n")
        written["markdown"] = _atomic_write_text(out / "robustness.md",
                                                 self.to_markdown(radar_name if radar else None))
        return written


def load_result(path: str | Path) -> RobustnessResult:
    """A :class:`RobustnessResult` from a ``robustness.json`` (or the directory holding one)."""
    path = Path(path)
    if path.is_dir():
        path = path / "robustness.json"
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError) as exc:
        raise DatasetError(f"Could not read {path}: {exc}") from None
    return RobustnessResult.from_dict(data, source=str(path))


def _markdown_table(header: Sequence[str], rows: Sequence[Sequence[str]]) -> list[str]:
    return ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)] + [
        "| " + " | ".join(row) + " |" for row in rows]


# --------------------------------------------------------------------------------------- running


def resolve_perturbations(items: Sequence[str | Perturbation] | None) -> list[Perturbation]:
    """Perturbations to run after clean: ``None`` = the paper suite; names are parsed; clean and
    duplicates are dropped (clean always runs first)."""
    chosen = paper_suite() if items is None else [
        parse_perturbation(item) if isinstance(item, str) else item for item in items]
    out: list[Perturbation] = []
    seen = {CLEAN}
    for p in chosen:
        if not isinstance(p, Perturbation):
            raise ConfigError(f"not a perturbation: {p!r}")
        if p.label not in seen:
            seen.add(p.label)
            out.append(p)
    return out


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
) -> RobustnessResult:
    """Evaluate every model clean and under every perturbation on the same ``episodes``.

    ``perturbations``: names (``"blur:7"``) or :class:`Perturbation` objects; ``None`` = the whole paper
    suite. ``cache_dir``: store each finished cell there; with ``resume``, reuse the stored cells whose
    key matches (checkpoint directories only: an in-memory model has no digest). ``on_episode(model,
    perturbation, episode_eval)`` follows every scored episode (``None`` for each episode of a reused
    cell); ``on_cell(cell, reused)`` every finished cell.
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
                key = {"task": task.name, "checkpoint_config_sha256": digest, "episodes": list(episode_ids),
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
                memory_capacity=model.memory_capacity, label=model.label,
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


# --------------------------------------------------------------------------------------- figure


def _radius(mse: np.ndarray | float) -> np.ndarray:
    """Radial coordinate of an MSE (raw units): log10(1 + MSE x1e3), 0 at the centre."""
    return np.log10(1.0 + np.maximum(np.asarray(mse, dtype=np.float64), 0.0) * MSE_SCALE)


def _radial_ticks(ax: Any, top: float) -> None:
    values = [v for v in (0.0, 1.0, 3.0, 10.0, 30.0, 100.0, 300.0, 1000.0) if v <= max(top, 1.0) * 1.05]
    ax.set_yticks(np.log10(1.0 + np.asarray(values)))
    ax.set_yticklabels([f"{v:g}" for v in values], fontsize=6, color="0.4")
    ax.set_ylim(0.0, float(np.log10(1.0 + max(top, 1.0))) + 0.3)  # room for the letters outside


def _closed(values: Sequence[float]) -> np.ndarray:
    return np.concatenate([values, values[:1]])


def plot_radar(result: RobustnessResult, path: str | Path, dpi: int = 110) -> Path:
    """Write the task's robustness figure (see the module docstring) to ``path`` atomically."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg  # matplotlib only when drawing
    from matplotlib.figure import Figure

    path = Path(path)
    letters = skill_letters(result.skill_names)
    largest = result.largest_increase()
    colors = [f"C{i % 10}" for i in range(len(result.models))]
    figure = Figure(figsize=(13.0, 6.4), dpi=dpi)
    FigureCanvasAgg(figure)
    left = figure.add_subplot(1, 2, 1, projection="polar")
    right = figure.add_subplot(1, 2, 2, projection="polar")

    # Left: spokes = perturbations, polygons = models (overall MSE), clean dashed, letters = worst skill.
    spokes = list(result.perturbed)
    n = max(len(spokes), 1)
    angles = np.linspace(0.0, 2.0 * np.pi, n, endpoint=False)
    circle = np.linspace(0.0, 2.0 * np.pi, 181)
    top = 0.0
    for model, color in zip(result.models, colors):
        clean = result.cell(model, CLEAN).overall["mse"].mean
        values = np.array([result.cell(model, p).overall["mse"].mean for p in spokes], dtype=np.float64)
        top = max(top, np.nanmax(np.append(values, clean)) * MSE_SCALE)
        if _finite(clean):
            left.plot(circle, np.full_like(circle, _radius(clean)), color=color, lw=0.9, ls="--")
        if spokes:
            left.plot(_closed(angles), _closed(_radius(values)), color=color, lw=1.6, marker="o", ms=3,
                      label=f"{model} (clean {clean * MSE_SCALE:.1f})")
            left.fill(_closed(angles), _closed(_radius(values)), color=color, alpha=0.06)
    _radial_ticks(left, top)
    for i, (model, color) in enumerate(zip(result.models, colors)):
        for angle, p in zip(angles, spokes):
            inc = result.largest_increase(model, p)
            if inc is None:
                continue
            shift = (i - (len(result.models) - 1) / 2.0) * 0.07  # side by side when several models
            radius = float(_radius(result.cell(model, p).overall["mse"].mean))  # just outside the point
            left.text(angle + shift, radius + 0.18, letters[inc.skill], color=color, fontsize=8,
                      fontweight="bold", ha="center", va="center", zorder=6)
    if largest is not None:
        k = spokes.index(largest.perturbation)
        m = result.models.index(largest.model)
        left.plot([angles[k]], [_radius(result.cell(largest.model, largest.perturbation).overall["mse"].mean)],
                  marker="*", ms=16, color=colors[m], markeredgecolor="black", zorder=5, ls="none")
    left.set_xticks(angles if spokes else [])
    left.set_xticklabels(spokes, fontsize=7)
    left.tick_params(axis="x", pad=8)
    left.set_title("overall MSE ×10⁻³ per perturbation (log radius; closer to the centre is better);\n"
                   "dashed: clean; letters: skill with the largest increase", fontsize=8, pad=18)
    key = ", ".join(f"{letters[s]} = {s}" for s in result.skill_names)
    handles, labels = left.get_legend_handles_labels()
    if handles:
        left.legend(handles, labels, loc="upper center", bbox_to_anchor=(0.5, -0.08), fontsize=7, frameon=False,
                    ncol=min(3, len(handles)), title=key, title_fontsize=7)

    # Right: spokes = skills for the worst (model, perturbation); clean dashed; the worst skill starred.
    skill_angles = np.linspace(0.0, 2.0 * np.pi, len(result.skill_names), endpoint=False)
    focus_model = largest.model if largest is not None else result.models[0]
    focus_color = colors[result.models.index(focus_model)]
    clean_cell = result.cell(focus_model, CLEAN)
    clean_values = np.array([clean_cell.mse[s].mean for s in result.skill_names], dtype=np.float64)
    right.plot(_closed(skill_angles), _closed(_radius(np.nan_to_num(clean_values))), color="black", lw=1.2,
               ls="--", label=f"{focus_model}, clean")
    top = np.nanmax(clean_values) * MSE_SCALE if np.isfinite(clean_values).any() else 1.0
    if largest is not None:
        cell = result.cell(focus_model, largest.perturbation)
        values = np.array([cell.mse[s].mean for s in result.skill_names], dtype=np.float64)
        top = max(top, np.nanmax(values) * MSE_SCALE)
        right.plot(_closed(skill_angles), _closed(_radius(np.nan_to_num(values))), color=focus_color, lw=1.6,
                   marker="o", ms=3, label=f"{focus_model}, {largest.perturbation}")
        right.fill(_closed(skill_angles), _closed(_radius(np.nan_to_num(values))), color=focus_color, alpha=0.08)
        s = result.skill_names.index(largest.skill)
        right.plot([skill_angles[s]], [_radius(largest.perturbed_mse)], marker="*", ms=18, color=focus_color,
                   markeredgecolor="black", zorder=5, ls="none",
                   label=f"largest increase: {largest.skill} ({largest.increase * MSE_SCALE:+.1f})")
    _radial_ticks(right, top)
    right.set_xticks(skill_angles)
    right.set_xticklabels([f"{letters[s]}: {s}" for s in result.skill_names], fontsize=7)
    for tick, name in zip(right.get_xticklabels(), result.skill_names):
        if largest is not None and name == largest.skill:
            tick.set_fontweight("bold")
            tick.set_color(focus_color)
    right.tick_params(axis="x", pad=8)
    right.set_title("per-skill MSE ×10⁻³ (log radius)", fontsize=8, pad=18)
    right.legend(loc="upper center", bbox_to_anchor=(0.5, -0.08), fontsize=7, frameon=False)

    if largest is None:
        title = f"Robustness: {result.task} (clean only)"
    else:
        title = (f"Robustness: {result.task} -- largest increase over clean: {largest.skill} "
                 f"({letters[largest.skill]}) under {largest.perturbation}, {largest.model}: "
                 f"{largest.clean_mse * MSE_SCALE:.1f} → {largest.perturbed_mse * MSE_SCALE:.1f} ×10⁻³")
    figure.suptitle(title, fontsize=10, y=0.98)
    figure.subplots_adjust(left=0.05, right=0.95, top=0.80, bottom=0.2, wspace=0.35)
    buffer = io.BytesIO()
    figure.savefig(buffer, format="png")
    return _atomic_write_bytes(path, buffer.getvalue())
