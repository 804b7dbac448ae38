"""The robustness suite's terms: its columns (models), its rows (clean, then perturbations) and its cells.

A :class:`SuiteModel` is one column; :func:`resolve_perturbations` chooses the rows that follow
:data:`CLEAN`; a :class:`SuiteCell` keeps what one model scored under one perturbation -- the MSE per skill
(mean +- std over episodes) and the :data:`OVERALL_METRICS` over all (episode, skill) pairs -- and an
:class:`Increase` is one skill's change of MSE against the same model's clean run.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Mapping, Sequence

from ..errors import ConfigError, DatasetError
from ..estimator.perturbations import Perturbation, paper_suite, parse_perturbation
from .metrics import Summary
from .report import EvalReport

__all__ = [
    "CLEAN",
    "OVERALL_METRICS",
    "MSE_SCALE",
    "SuiteModel",
    "SuiteCell",
    "Increase",
    "resolve_perturbations",
]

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


def _finite(value: float) -> bool:
    return value is not None and not math.isnan(value)
