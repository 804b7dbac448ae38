"""``python -m skillformer_ros.results``: the results table of every trained checkpoint, and its claims.

Evaluates each checkpoint under ``--checkpoints`` (directories named ``cpu_<task>[_<variant>][_seed<N>]``
and ``rewind_<task>[_seed<N>]``, as ``scripts/train_and_ship.sh`` writes them; no suffix = seed 0) on the
held-out split of ``--data/<task>`` with the causal, online-style protocol of ``skillformer-bag eval``:
every skill queried on every tick, the event memory filled only by the model's own events, on the default
inference engine (``--engine``, onnxruntime: the same progress as torch to float rounding, 2.2x faster per
tick; docs/performance.md). Each window
model is evaluated twice: with the annotated active skill (the paper's protocol, ``--active-source
oracle``) and with the node's own tracker (as deployed). ReWiND has no active skill and no memory: one
evaluation.

Written under ``--out``:

- ``results.md`` / ``results.json``: per task, every method (seed 0) x every skill, Delay@0.9 / MSE /
  MAE / Pearson r as mean +- std over episodes, annotated active skill; ``tracker/results.{md,json}``
  the same with the tracker; each evaluation's own report under ``<task>/<method>/[seed<N>/][tracker/]``;
- ``summary.md`` / ``summary.json``: one row per (task, method) with the mean over its seeds (the spread
  over seeds beside it where there are several), the tracker-mode MSE and its ratio to the annotated one,
  the key skill and its change against Vision Only / w/o Events, active-skill agreement, training cost;
  then every acceptance claim (:data:`CLAIMS` below) checked against those figures: met or not, with the
  measured value;
- ``train_cost.json``: every checkpoint's ``train_cost.json``.

``--resume`` reuses an evaluation already under ``--out`` when its ``cell.json`` names the same
checkpoint content (SHA-256 of its files), the same episodes and the same active source: the report is
read back from ``report.json`` and the raw curves, and scored again with the same metrics.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import math
import re
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from skillformer_core.engine import DEFAULT_ENGINE, ENGINES
from skillformer_core.recordings.dataset import open_dataset
from skillformer_core.errors import SkillformerError
from skillformer_core.evaluation.combined import safe_name, write_combined
from skillformer_core.evaluation.report import EpisodeEval, EvalReport
from skillformer_core.evaluation.run import evaluate
from skillformer_core.fsutil import atomic_write_text
from skillformer_core.evaluation.metrics import aggregate, episode_metrics
from skillformer_core.estimator.online import EpisodeRun, EventRecord
from skillformer_core.tasks import builtin_task, builtin_task_names, task_from_dict

__all__ = ["VARIANT_LABELS", "KEY_SKILLS", "Entry", "discover", "checkpoint_digest", "read_report", "summarize",
           "summary_table", "check_claims", "main"]

#: checkpoint-name suffix -> the method's name in the paper's tables
VARIANT_LABELS = {
    "": "SkillFormer",
    "vision_only": "Vision Only",
    "no_events": "w/o Events",
    "film": "FiLM",
    "h2": "SkillFormer (h=2)",
    "no_faf": "w/o FAF",
    "no_tactile_no_events": "No tactile, no events",
    "k1": "SkillFormer (K=1)",
}

#: The skill each task's ablations are about (the paper's discussion): quoted beside the overall figures.
KEY_SKILLS = {"lamp_replacement": "twist bulb", "bottle_capping": "slide cap", "blind_cube_search": None}

#: Baselines trained by their own configs: directory prefix -> label.
BASELINE_LABELS = {"rewind": "ReWiND"}

#: The paper's figures the project's table is held to (issue #18's acceptance): Delay@0.9 at most the
#: paper's per task; the key skill's MSE reduction against Vision Only at least the paper's; blind
#: search's overall MSE at least 50% below w/o Events (paper: 92%); Pearson r and active-skill
#: agreement floors; tracker-mode MSE within 1.25x of the annotated-mode MSE.
PAPER_DELAY = {"lamp_replacement": 7.6, "bottle_capping": 10.7, "blind_cube_search": 16.1}
TOUCH_REDUCTION = {"lamp_replacement": 0.37, "bottle_capping": 0.79}
MEMORY_REDUCTION = {"blind_cube_search": 0.50}
MIN_PEARSON_R = 0.95
MIN_AGREEMENT = 0.9
MAX_TRACKER_RATIO = 1.25

_SEED = re.compile(r"^(?P<base>.+?)_seed(?P<seed>\d+)$")


@dataclass(frozen=True)
class Entry:
    """One checkpoint directory: its task, method label and seed."""

    task: str
    label: str
    seed: int
    path: Path

    @property
    def windowed(self) -> bool:
        """A per-tick window model (it has an active skill and a memory): not a baseline."""
        return self.label not in BASELINE_LABELS.values()


def discover(checkpoints: Path) -> list[Entry]:
    """Every ``cpu_<task>[_variant][_seed<N>]`` and ``rewind_<task>[_seed<N>]`` directory with a config.json,
    in table order (task, method, seed)."""
    names: dict[str, tuple[str, str]] = {}
    for task in builtin_task_names():
        for variant, label in VARIANT_LABELS.items():
            names[f"cpu_{task}" + (f"_{variant}" if variant else "")] = (task, label)
        for prefix, label in BASELINE_LABELS.items():
            names[f"{prefix}_{task}"] = (task, label)
    order = {name: i for i, name in enumerate(names)}
    found = []
    for path in sorted(checkpoints.iterdir()) if checkpoints.is_dir() else []:
        if not (path / "config.json").is_file():
            continue
        base, seed = path.name, 0
        match = _SEED.match(path.name)
        if match and match["base"] in names:
            base, seed = match["base"], int(match["seed"])
        if base in names:
            found.append((order[base], seed, Entry(*names[base], seed, path)))
    return [entry for _, _, entry in sorted(found, key=lambda item: (item[0], item[1]))]


def _report_dir(out: Path, entry: Entry, mode: str) -> Path:
    path = out / entry.task / safe_name(entry.label)
    if entry.seed:
        path = path / f"seed{entry.seed}"
    return path / "tracker" if mode == "tracker" else path


def _jobs(found: Sequence[Entry]) -> list[tuple[Entry, str]]:
    """(entry, active source) of every evaluation: annotated and tracker for window models, one for baselines."""
    return [(entry, mode) for entry in found for mode in (("oracle", "tracker") if entry.windowed else ("oracle",))]


def _evaluate_one(job: tuple[str, str, str, str, str, str, str]) -> EvalReport:
    """One evaluation on ``data/task``'s split, in a worker process (one torch thread)."""
    import torch

    torch.set_num_threads(1)
    task, label, checkpoint, data, split, mode, engine = job
    return evaluate(checkpoint, open_dataset(Path(data) / task, split=split), task, active_source=mode, label=label,
                    engine=engine)


CELL_FILE = "cell.json"


def checkpoint_digest(path: Path) -> str:
    """SHA-256 over a checkpoint directory's files (names and contents), in name order."""
    digest = hashlib.sha256()
    for file in sorted(p for p in path.iterdir() if p.is_file() and p.suffix in (".json", ".safetensors")
                       and p.name != "train_cost.json"):
        digest.update(file.name.encode() + b"\0")
        with file.open("rb") as fh:
            for block in iter(lambda: fh.read(1 << 20), b""):
                digest.update(block)
    return digest.hexdigest()


def _cell(entry: Entry, mode: str, episodes: Sequence[Any]) -> dict[str, Any]:
    """What an evaluation depends on: the checkpoint's content, the active source, the task as the tracker
    reads it (a changed task file, e.g. its successor evidence, is evaluated again) and the episodes (name,
    length and tick stamps' span, so a re-export under the same names is not mistaken for the old one)."""
    return {"format": "skillformer.results_cell", "version": 2, "checkpoint_sha256": checkpoint_digest(entry.path),
            "active_source": mode, "task": builtin_task(entry.task).to_dict(),
            "episodes": [[e.episode, int(e.num_ticks), int(e.tick_stamps_ns[0]), int(e.tick_stamps_ns[-1])]
                         for e in episodes]}


def read_report(directory: Path, episodes: Sequence[Any], label: str | None = None) -> EvalReport:
    """An :class:`EvalReport` from what :meth:`EvalReport.write` left in ``directory`` (``report.json`` and
    ``predictions/<episode>.npz``), scored again on ``episodes`` (their targets and annotated skills).
    ``label``: the method's name in the tables (default: the one saved with the report). The results
    table passes the checkpoint's own, so a report written under another name -- an evaluation of the
    run directory before it was shipped -- is still filed under its method."""
    doc = json.loads((directory / "report.json").read_text())
    task = task_from_dict(doc["task"], source=str(directory / "report.json"))
    by_name = {e["episode"]: e for e in doc["episodes"]}
    results = []
    for episode in episodes:
        saved = by_name[episode.episode]
        with np.load(directory / "predictions" / f"{episode.episode}.npz", allow_pickle=False) as z:
            events = tuple(EventRecord(**e) for e in saved["events"])
            run = EpisodeRun(episode=episode.episode, progress=z["progress"], active=z["active"],
                             memory_size=z["memory_size"], latency_ms=z["latency_ms"],
                             tick_stamps_ns=z["tick_stamps_ns"], events=events)
        targets = np.asarray(episode.targets, dtype=np.float32)
        rate = float(saved["tick_rate_hz"])
        results.append(EpisodeEval(
            episode=episode.episode, num_ticks=run.num_ticks, tick_rate_hz=rate,
            metrics=episode_metrics(run.progress, targets, task.skill_names, rate_hz=rate), events=events, run=run,
            targets=targets, annotated_active=np.asarray(episode.active, dtype=np.int64)))
    return EvalReport(
        task=task, episodes=results, aggregate=aggregate([r.metrics for r in results], task.skill_names),
        active_source=doc["active_source"], perturbation=doc["perturbation"], memory_capacity=doc["memory_capacity"],
        checkpoint=doc["checkpoint"], label=doc["label"] if label is None else label, model_config=doc["model_config"],
        checkpoint_metadata=doc["checkpoint_metadata"], environment=doc["environment"])


def _reusable(directory: Path, cell: dict[str, Any]) -> bool:
    try:
        return json.loads((directory / CELL_FILE).read_text()) == cell and (directory / "report.json").is_file()
    except (OSError, ValueError):
        return False


def _evaluate_all(found: Sequence[Entry], data: Path, split: str, workers: int, out: Path,
                  resume: bool, engine: str = DEFAULT_ENGINE
                  ) -> tuple[list[EvalReport], list[bool], list[dict[str, Any]]]:
    """Every evaluation of :func:`_jobs`, in order, whether each was read back (``resume``), and each one's
    cell as it stood *before* it was evaluated (a checkpoint replaced during the run then no longer matches
    its cell, see :func:`_save_cell`)."""
    jobs = _jobs(found)
    episodes = {task: open_dataset(data / task, split=split) for task in {e.task for e in found}}
    reports: list[EvalReport | None] = [None] * len(jobs)
    reused = [False] * len(jobs)
    cells = [_cell(entry, mode, episodes[entry.task]) for entry, mode in jobs]
    if resume:
        for i, ((entry, mode), cell) in enumerate(zip(jobs, cells)):
            directory = _report_dir(out, entry, mode)
            if _reusable(directory, cell):
                reports[i], reused[i] = read_report(directory, episodes[entry.task], label=entry.label), True
    todo = [i for i, report in enumerate(reports) if report is None]
    args = [(jobs[i][0].task, jobs[i][0].label, str(jobs[i][0].path), str(data), split, jobs[i][1], engine)
            for i in todo]
    if workers <= 1:
        fresh = [_evaluate_one(a) for a in args]
    else:
        import multiprocessing
        from concurrent.futures import ProcessPoolExecutor

        with ProcessPoolExecutor(max_workers=workers, mp_context=multiprocessing.get_context("spawn")) as pool:
            fresh = list(pool.map(_evaluate_one, args))
    for i, report in zip(todo, fresh):
        reports[i] = report
    return [r for r in reports if r is not None], reused, cells


def _save_cell(directory: Path, entry: Entry, cell: dict[str, Any]) -> bool:
    """Write ``cell`` (taken before the evaluation) next to a fresh report, unless the checkpoint's content
    changed since (a training shipped it mid-run): then which weights were evaluated is unknown, the cell is
    left out so that ``--resume`` evaluates it again, and False is returned."""
    if checkpoint_digest(entry.path) != cell["checkpoint_sha256"]:
        (directory / CELL_FILE).unlink(missing_ok=True)
        return False
    atomic_write_text(directory / CELL_FILE, json.dumps(cell, indent=1) + "\n")
    return True


def _mean(values: Sequence[float]) -> float | None:
    values = [v for v in values if v is not None and not math.isnan(v)]
    return sum(values) / len(values) if values else None


def _spread(values: Sequence[float]) -> float | None:
    """Sample standard deviation over seeds (None for fewer than two)."""
    values = [v for v in values if v is not None and not math.isnan(v)]
    if len(values) < 2:
        return None
    mean = sum(values) / len(values)
    return math.sqrt(sum((v - mean) ** 2 for v in values) / (len(values) - 1))


def _figures(report: EvalReport, key: str | None) -> dict[str, float | None]:
    overall = report.aggregate.overall
    figures = {"mse": overall["mse"].mean, "delay_ticks": overall["delay_ticks"].mean,
               "pearson_r": overall["pearson_r"].mean,
               "key_mse": report.aggregate.per_skill[key]["mse"].mean if key else overall["mse"].mean}
    return {k: (None if v is None or math.isnan(v) else float(v)) for k, v in figures.items()}


def summarize(found: Sequence[Entry], reports: Sequence[EvalReport], costs: dict[str, Any]) -> dict[str, Any]:
    """Per task and method: the figures of each seed and their mean (and spread) over seeds."""
    by_job = {(entry, mode): report for (entry, mode), report in zip(_jobs(found), reports)}
    tasks: dict[str, dict[str, Any]] = {}
    for entry in found:
        key = KEY_SKILLS.get(entry.task)
        row = tasks.setdefault(entry.task, {}).setdefault(entry.label, {"seeds": [], "per_seed": {}})
        annotated = by_job[(entry, "oracle")]
        seed = {"annotated": _figures(annotated, key), "checkpoint": str(entry.path),
                "train_cost": costs.get(str(entry.path))}
        tracker = by_job.get((entry, "tracker"))
        if tracker is not None:
            seed["tracker"] = _figures(tracker, key)
            agreement = tracker.tracking().get("agreement")
            seed["agreement"] = None if agreement is None or math.isnan(agreement) else float(agreement)
        row["seeds"].append(entry.seed)
        row["per_seed"][str(entry.seed)] = seed
    for methods in tasks.values():
        for row in methods.values():
            seeds = list(row["per_seed"].values())
            for mode in ("annotated", "tracker"):
                if all(mode in s for s in seeds):
                    row[mode] = {m: _mean([s[mode][m] for s in seeds]) for m in seeds[0][mode]}
                    row[f"{mode}_seed_spread"] = {m: _spread([s[mode][m] for s in seeds]) for m in seeds[0][mode]}
            row["agreement"] = _mean([s.get("agreement") for s in seeds]) if "tracker" in row else None
            if "tracker" in row and row["annotated"]["mse"]:
                row["tracker_ratio"] = row["tracker"]["mse"] / row["annotated"]["mse"]
    return {"format": "skillformer.results_summary", "version": 1, "tasks": tasks}


def _num(value: float | None, scale: float = 1.0, digits: int = 1) -> str:
    return "–" if value is None else f"{value * scale:.{digits}f}"


def _with_spread(row: dict[str, Any], mode: str, metric: str, scale: float = 1.0, digits: int = 1) -> str:
    value = row.get(mode, {}).get(metric)
    spread = row.get(f"{mode}_seed_spread", {}).get(metric)
    return _num(value, scale, digits) + ("" if spread is None else f" ± {_num(spread, scale, digits)}")


def _change(row: dict[str, Any], other: dict[str, Any] | None, metric: str) -> str:
    mine = row.get("annotated", {}).get(metric)
    ref = None if other is None else other.get("annotated", {}).get(metric)
    if mine is None or not ref or row is other:
        return "–"
    return f"{(mine - ref) / ref * 100:+.0f}%"


def summary_table(summary: dict[str, Any]) -> str:
    """One row per (task, method): the paper's Tables 1-3 and 5 in short, means over seeds."""
    lines = ["| task | method | seeds | MSE ×10⁻³ (annot.) ↓ | MSE ×10⁻³ (tracker) | tracker / annot. | "
             "Delay@0.9 (ticks) ↓ | Pearson r ↑ | key skill MSE ×10⁻³ | vs Vision Only | vs w/o Events | "
             "active skill ✓ ↑ | training |",
             "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    for task, methods in summary["tasks"].items():
        key = KEY_SKILLS.get(task)
        for label, row in methods.items():
            cost = row["per_seed"][str(row["seeds"][0])].get("train_cost")
            cost_cell = "–" if not cost else f"{cost['train_seconds'] / 60:.1f} min"
            key_cell = _with_spread(row, "annotated", "key_mse", 1e3) + f" ({key})" if key else "(overall)"
            lines.append(
                f"| {task.replace('_', ' ')} | {label} | {len(row['seeds'])} | "
                f"{_with_spread(row, 'annotated', 'mse', 1e3)} | {_with_spread(row, 'tracker', 'mse', 1e3)} | "
                f"{_num(row.get('tracker_ratio'), digits=2)} | {_with_spread(row, 'annotated', 'delay_ticks', digits=2)} | "
                f"{_with_spread(row, 'annotated', 'pearson_r', digits=3)} | {key_cell} | "
                f"{_change(row, methods.get('Vision Only'), 'key_mse')} | "
                f"{_change(row, methods.get('w/o Events'), 'key_mse')} | {_num(row.get('agreement'), digits=3)} | "
                f"{cost_cell} |")
    return "\n".join(lines) + "\n"


def check_claims(summary: dict[str, Any]) -> list[dict[str, Any]]:
    """Each acceptance claim for the full model ("SkillFormer") of each task: met (True / False, None when
    a method it compares with was not evaluated), the measured value and the target."""
    claims: list[dict[str, Any]] = []

    def claim(task: str, what: str, value: float | None, target: str, met: bool | None) -> None:
        claims.append({"task": task, "claim": what, "value": value, "target": target, "met": met})

    for task, methods in summary["tasks"].items():
        full = methods.get("SkillFormer")
        if full is None:
            continue
        mse = full["annotated"]["mse"]
        others = {label: row["annotated"]["mse"] for label, row in methods.items() if label != "SkillFormer"}
        best = min(others.items(), key=lambda item: item[1] if item[1] is not None else math.inf, default=None)
        claim(task, f"lowest overall MSE (annot.) of {len(others) + 1} methods"
              + (f"; closest: {best[0]}" if best else ""), mse,
              "< " + (_num(best[1], 1e3) if best else "–") + " ×10⁻³",
              None if best is None or best[1] is None else mse < best[1])
        if task in TOUCH_REDUCTION and "Vision Only" in methods:
            vision = methods["Vision Only"]["annotated"]["key_mse"]
            reduction = None if not vision else 1.0 - full["annotated"]["key_mse"] / vision
            claim(task, f"touch: {KEY_SKILLS[task]} MSE below Vision Only", reduction,
                  f">= {TOUCH_REDUCTION[task]:.0%}", None if reduction is None else reduction >= TOUCH_REDUCTION[task])
        if task in MEMORY_REDUCTION and "w/o Events" in methods:
            without = methods["w/o Events"]["annotated"]["mse"]
            reduction = None if not without else 1.0 - mse / without
            claim(task, "memory: overall MSE below w/o Events", reduction, f">= {MEMORY_REDUCTION[task]:.0%}",
                  None if reduction is None else reduction >= MEMORY_REDUCTION[task])
        delay = full["annotated"]["delay_ticks"]
        claim(task, "Delay@0.9 (annot.)", delay, f"<= {PAPER_DELAY[task]} ticks",
              None if delay is None else delay <= PAPER_DELAY[task])
        r = full["annotated"]["pearson_r"]
        claim(task, "Pearson r (annot.)", r, f">= {MIN_PEARSON_R}", None if r is None else r >= MIN_PEARSON_R)
        claim(task, "active-skill agreement (tracker)", full.get("agreement"), f">= {MIN_AGREEMENT}",
              None if full.get("agreement") is None else full["agreement"] >= MIN_AGREEMENT)
        ratio = full.get("tracker_ratio")
        claim(task, "tracker-mode MSE / annotated-mode MSE", ratio, f"<= {MAX_TRACKER_RATIO}",
              None if ratio is None else ratio <= MAX_TRACKER_RATIO)
    return claims


def _claims_table(claims: Sequence[dict[str, Any]]) -> str:
    def value(c: dict[str, Any]) -> str:
        v = c["value"]
        if v is None:
            return "–"
        if "MSE (annot.)" in c["claim"] and "lowest" in c["claim"]:
            return f"{v * 1e3:.1f} ×10⁻³"
        if "below" in c["claim"]:
            return f"{v:.0%}"
        # r and agreement to three digits: at two, 0.897 would read as the 0.9 it does not meet.
        return f"{v:.3f}" if "r (" in c["claim"] or "agreement" in c["claim"] else f"{v:.2f}"

    lines = ["| task | claim (SkillFormer) | measured | target | met |", "| --- | --- | --- | --- | --- |"]
    for c in claims:
        met = {True: "yes", False: "**no**", None: "not evaluated"}[c["met"]]
        lines.append(f"| {c['task'].replace('_', ' ')} | {c['claim']} | {value(c)} | {c['target']} | {met} |")
    return "\n".join(lines) + "\n"


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="skillformer-results", description=__doc__.splitlines()[0])
    parser.add_argument("--checkpoints", default="checkpoints", type=Path)
    parser.add_argument("--data", default="data/export", type=Path, help="export roots, one per task")
    parser.add_argument("--out", default="artifacts/results", type=Path)
    parser.add_argument("--split", default="test")
    parser.add_argument("--plots", type=int, default=2)
    parser.add_argument("--workers", type=int, default=1,
                        help="evaluate in N processes of one torch thread each (default 1: in this process)")
    parser.add_argument("--resume", action="store_true",
                        help="reuse the evaluations under --out whose checkpoint, episodes and active source match")
    parser.add_argument("--engine", choices=ENGINES, default=DEFAULT_ENGINE,
                        help=f"inference engine of the window models (default {DEFAULT_ENGINE}; both give the same "
                             "progress to float rounding, so --resume reuses either's evaluations)")
    args = parser.parse_args(argv)
    try:
        found = discover(args.checkpoints)
        if not found:
            raise SkillformerError(f"no checkpoints named cpu_<task>[_variant] or rewind_<task> under {args.checkpoints}")
        costs: dict[str, Any] = {}
        for entry in found:
            if not open_dataset(args.data / entry.task, split=args.split):
                raise SkillformerError(f"no {args.split} episodes in {args.data / entry.task}")
            cost = entry.path / "train_cost.json"
            if cost.is_file():
                costs[str(entry.path)] = json.loads(cost.read_text())
        reports, reused, cells = _evaluate_all(found, args.data, args.split, args.workers, args.out, args.resume,
                                                args.engine)
        for (entry, mode), report, old, cell in zip(_jobs(found), reports, reused, cells):
            directory = _report_dir(args.out, entry, mode)
            if not old:
                report.write(directory, plots=args.plots if not entry.seed else 0)
                if not _save_cell(directory, entry, cell):
                    print(f"warning: {entry.path} changed while it was evaluated; its figures below may be of "
                          f"either version, and --resume evaluates it again", file=sys.stderr, flush=True)
            print(f"{'reused' if old else 'evaluated'} {entry.label} (seed {entry.seed}, {mode}) on {entry.task}",
                  flush=True)
        jobs = _jobs(found)
        seed0 = [(e, m, r) for (e, m), r in zip(jobs, reports) if e.seed == 0]
        write_combined([r for e, m, r in seed0 if m == "oracle"], args.out)
        write_combined([r for e, m, r in seed0 if m == "tracker"], args.out / "tracker")
        lines = ["", "## Training cost (this 2-core CPU machine)", "", "| task | method | seed | steps | train time |",
                 "| --- | --- | --- | --- | --- |"]
        for entry in found:
            cost = costs.get(str(entry.path))
            if cost:
                lines.append(f"| {entry.task} | {entry.label} | {entry.seed} | "
                             f"{cost['step'].removeprefix('step_').lstrip('0') or cost['step']} | "
                             f"{cost['train_seconds'] / 60:.1f} min |")
        results = args.out / "results.md"
        results.write_text(results.read_text() + "\n".join(lines) + "\n")
        (args.out / "train_cost.json").write_text(json.dumps(costs, indent=1) + "\n")
        summary = summarize(found, reports, costs)
        claims = check_claims(summary)
        summary["claims"] = claims
        (args.out / "summary.json").write_text(json.dumps(summary, indent=1) + "\n")
        (args.out / "summary.md").write_text(
            "Overall per task and method: means over seeds (± the spread over seeds where there are several), "
            "held-out episodes, every skill queried on every tick, memory filled by the model's own events; "
            "\"annot.\": the annotated active skill (the paper's protocol), \"tracker\": the node's own tracker "
            "(as deployed). Key skill change against Vision Only / w/o Events in the annotated protocol "
            "(negative = lower error). Active skill ✓: share of ticks on which the tracker's active skill agrees "
            "with the annotation (while no skill is executed, the next one to be executed also agrees: the "
            "tracker holds it). Written by `python -m skillformer_ros.results`.\n\n"
            + summary_table(summary) + "\n## Claims\n\n" + _claims_table(claims))
    except SkillformerError as exc:
        print(f"skillformer-results: error: {exc}", file=sys.stderr)
        return 2
    print((args.out / "summary.md").read_text())
    return 0


if __name__ == "__main__":
    sys.exit(main())
