"""A cue-probe run end to end: every requested cue's samples, features and probes, the JSON-ready
report, and its Markdown table."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

from .cues import CUES, CueSpec, cue_samples
from .probes import CONV_VIEWS, ConvProbeConfig, ProbeRow, conv_probe, probe_view
from .views import VIEWS, frozen_modalities, view_features

__all__ = ["run_cue_probes", "markdown_table"]


def run_cue_probes(cues: Sequence[str], train: Mapping[str, Sequence[Any]], test: Mapping[str, Sequence[Any]],
                   checkpoints: Mapping[str, str | Path], cache_dir: Path, cv_folds: int = 0,
                   views: Sequence[str] = VIEWS, seed: int = 0, conv: ConvProbeConfig | None = None,
                   log: Callable[[str], None] = lambda _: None) -> dict[str, Any]:
    """Probe ``cues``: ``train`` / ``test`` / ``checkpoints`` map each cue's task to its training episodes,
    held-out episodes and SkillFormer checkpoint. Logistic probes of ``views`` (with ``cv_folds``-fold
    cross-validation when >= 2); with ``conv``, instead the conv probe trained from scratch on those of
    ``views`` in :data:`CONV_VIEWS`. Returns the JSON-ready report (rows and inputs)."""
    rows: list[ProbeRow] = []
    inputs: dict[str, Any] = {}
    by_task: dict[str, list[CueSpec]] = {}
    for name in cues:
        by_task.setdefault(CUES[name].task, []).append(CUES[name])
    for task, specs in by_task.items():
        episodes = list(train[task]) + list(test[task])
        fit_count = len(train[task])
        rgb, tactile, about = frozen_modalities(checkpoints[task], episodes, cache_dir / task)
        inputs[task] = {"checkpoint": about, "train_episodes": fit_count, "test_episodes": len(test[task])}
        log(f"{task}: features of {len(episodes)} episodes ready")
        for spec in specs:
            samples = cue_samples(spec, episodes)
            fit = samples.episode < fit_count
            if conv is not None:
                modalities = {"rgb": rgb, "tactile": tactile}
                for view in (v for v in views if v in CONV_VIEWS and modalities[v.split()[0]] is not None):
                    rows.append(conv_probe(spec.name, view, modalities[view.split()[0]], samples, fit, conv, seed))
                    log(json.dumps(rows[-1].to_dict()))
                continue
            features = view_features(samples, rgb, tactile, views)
            for view, x in features.items():
                rows.append(probe_view(spec.name, view, x[fit], samples.label[fit], samples.episode[fit], x[~fit],
                                       samples.label[~fit], samples.episode[~fit], cv_folds, seed))
                log(json.dumps(rows[-1].to_dict()))
    return {"cues": {n: {"task": CUES[n].task, "meant_for": CUES[n].meant_for, "label": CUES[n].label} for n in cues},
            "inputs": inputs, "cv_folds": cv_folds if conv is None else 0, "seed": seed,
            "conv": None if conv is None else dataclasses.asdict(conv), "rows": [r.to_dict() for r in rows]}


def markdown_table(report: Mapping[str, Any]) -> str:
    """The report's rows as one Markdown table per cue and view (accuracy [95% interval], chance)."""
    cv = int(report.get("cv_folds", 0)) >= 2

    def cell(acc: float | None, interval: Sequence[float | None]) -> str:
        if acc is None:
            return "n/a"
        lo, hi = interval
        return f"{acc:.2f} [{lo:.2f}, {hi:.2f}]"

    header = "| cue | probe | view | held-out accuracy [95% CI] | chance |"
    rule = "| --- | --- | --- | --- | --- |"
    if cv:
        header += f" {report['cv_folds']}-fold CV (train episodes) [95% CI] | CV chance |"
        rule += " --- | --- |"
    lines = [header, rule]
    for row in report["rows"]:
        line = (f"| {row['cue']} | {row['learner']} | {row['view']} | {cell(row['accuracy'], row['interval'])} | "
                f"{row['chance']:.2f} |")
        if cv:
            line += f" {cell(row['cv_accuracy'], row['cv_interval'])} | {row['cv_chance']:.2f} |"
        lines.append(line)
    return "\n".join(lines)
