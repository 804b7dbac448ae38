"""The result of a robustness suite: every (model, perturbation) cell of one task, and its files.

:class:`RobustnessResult` compares each cell with the same model's clean run (the largest increase) and
reads and writes ``robustness.json``; :func:`load_result` reads one back. :meth:`RobustnessResult.write`
writes, each file atomically (temp + rename):

- ``robustness.json``: every cell, the episodes, the models and their checkpoints, the largest increase;
- ``robustness.md``: in the paper's units (MSE x1e-3): rows = perturbation:level, columns = models, then
  the skill with the largest increase per cell, then one per-skill table per model
  (:mod:`~skillformer_core.evaluation.robustness_tables`);
- ``radar_<task>.png``: the figure (:mod:`~skillformer_core.evaluation.robustness_radar`).
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping

from ..errors import ConfigError, DatasetError
from ..formats import check_header
from ..fsutil import atomic_write_text as _atomic_write_text
from .robustness_cells import CLEAN, Increase, SuiteCell, _finite
from .robustness_radar import plot_radar
from .robustness_tables import RobustnessTables

__all__ = ["ROBUSTNESS_FORMAT", "ROBUSTNESS_VERSION", "RobustnessResult", "load_result"]

ROBUSTNESS_FORMAT = "skillformer.robustness"
ROBUSTNESS_VERSION = 1


@dataclass
class RobustnessResult(RobustnessTables):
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
