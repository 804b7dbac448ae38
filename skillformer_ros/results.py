"""``python -m skillformer_ros.results``: the results table of every trained checkpoint.

Evaluates each checkpoint under ``--checkpoints`` (directories named ``cpu_<task>[_<variant>]`` and
``rewind_<task>``, as ``scripts/train_and_ship.sh`` writes them) on the held-out split of ``--data/<task>`` with the causal,
online-style protocol of ``skillformer-bag eval``, and writes ``results.md`` / ``results.json`` (per task:
every method x every skill, Delay@0.9 / MSE x1e-3 / Pearson r as mean +- std over episodes) plus the
training cost of each checkpoint (``train_cost.json``) under ``--out``.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Sequence

from skillformer_core.dataset import open_dataset
from skillformer_core.errors import SkillformerError
from skillformer_core.evaluation import EvalReport, EvalSpec, _safe_name, evaluate, evaluate_many, write_combined
from skillformer_core.tasks import builtin_task_names

__all__ = ["VARIANT_LABELS", "KEY_SKILLS", "discover", "summary_table", "main"]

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


def discover(checkpoints: Path) -> list[tuple[str, str, Path]]:
    """(task, label, checkpoint dir) for every ``cpu_<task>[_variant]`` and ``rewind_<task>`` directory
    with a config.json."""
    found = []
    for task in builtin_task_names():
        candidates = [(f"cpu_{task}" + (f"_{variant}" if variant else ""), label)
                      for variant, label in VARIANT_LABELS.items()]
        candidates += [(f"{prefix}_{task}", label) for prefix, label in BASELINE_LABELS.items()]
        for name, label in candidates:
            path = checkpoints / name
            if (path / "config.json").is_file():
                found.append((task, label, path))
    return found


def _cell(summary: dict, scale: float = 1.0, digits: int = 1) -> str:
    if not summary or summary.get("mean") is None:
        return "–"
    return f"{summary['mean'] * scale:.{digits}f} ± {summary['std'] * scale:.{digits}f}"


def summary_table(results: dict, costs: dict) -> str:
    """One row per (task, method), the paper's Tables 1-3 and 5 in short: overall Delay@0.9 (ticks),
    MSE x1e-3, Pearson r, the task's key skill MSE, the reduction against Vision Only / w/o Events on
    it, the fraction of ticks whose tracked active skill is the annotated one (what a planner reading
    ``active_skill`` gets), and the training cost."""
    lines = ["| task | method | Delay@0.9 (ticks) ↓ | MSE ×10⁻³ ↓ | Pearson r ↑ | key skill MSE ×10⁻³ | "
             "vs Vision Only | vs w/o Events | active skill ✓ ↑ | training |",
             "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    for task, methods in results["tasks"].items():
        key = KEY_SKILLS.get(task)

        def key_mse(label: str) -> float | None:
            agg = methods.get(label, {}).get("aggregate", {})
            value = agg.get("per_skill", {}).get(key, {}).get("mse") if key else agg.get("overall", {}).get("mse")
            return None if not value or value.get("mean") is None else value["mean"]

        for label, row in methods.items():
            agg = row["aggregate"]
            overall = agg["overall"]
            mine = key_mse(label)
            refs = []
            for ref in ("Vision Only", "w/o Events"):
                other = key_mse(ref)
                refs.append("–" if mine is None or other is None or ref == label or other == 0
                            else f"{(mine - other) / other * 100:+.0f}%")
            key_cell = (_cell(agg["per_skill"][key]["mse"], 1e3) + f" ({key})") if key else "(overall)"
            cost = costs.get(f"{task}/{label}")
            cost_cell = "–" if not cost else (f"{int(cost['step'].removeprefix('step_'))} steps, "
                                              f"{cost['train_seconds'] / 60:.1f} min")
            agreement = (row.get("tracking") or {}).get("agreement")
            agree_cell = "–" if agreement is None else f"{agreement:.2f}"
            lines.append(f"| {task.replace('_', ' ')} | {label} | {_cell(overall['delay_ticks'], digits=2)} | "
                         f"{_cell(overall['mse'], 1e3)} | {_cell(overall['pearson_r'], digits=3)} | {key_cell} | "
                         f"{refs[0]} | {refs[1]} | {agree_cell} | {cost_cell} |")
    return "\n".join(lines) + "\n"


def _evaluate_one(job: tuple[str, str, str, str, str]) -> EvalReport:
    """One (task, label, checkpoint) on ``data/task``'s split, in a worker process (one torch thread)."""
    import torch

    torch.set_num_threads(1)
    task, label, checkpoint, data, split = job
    return evaluate(checkpoint, open_dataset(Path(data) / task, split=split), task, label=label)


def _evaluate_parallel(found: list[tuple[str, str, Path]], data: Path, split: str, out: Path, plots: int,
                       workers: int) -> list[EvalReport]:
    """Evaluate in ``workers`` spawned processes; write each report and the combined table here, in order."""
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor

    jobs = [(task, label, str(path), str(data), split) for task, label, path in found]
    with ProcessPoolExecutor(max_workers=workers, mp_context=multiprocessing.get_context("spawn")) as pool:
        reports = []
        for (task, label, _), report in zip(found, pool.map(_evaluate_one, jobs)):
            report.write(out / report.task.name / _safe_name(label), plots=plots)
            print(f"evaluated {label} on {task}", flush=True)
            reports.append(report)
    write_combined(reports, out)
    return reports


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="skillformer-results", description=__doc__.splitlines()[0])
    parser.add_argument("--checkpoints", default="checkpoints", type=Path)
    parser.add_argument("--data", default="data/export", type=Path, help="export roots, one per task")
    parser.add_argument("--out", default="artifacts/results", type=Path)
    parser.add_argument("--split", default="test")
    parser.add_argument("--plots", type=int, default=2)
    parser.add_argument("--workers", type=int, default=1,
                        help="evaluate in N processes of one torch thread each (default 1: in this process)")
    args = parser.parse_args(argv)
    try:
        found = discover(args.checkpoints)
        if not found:
            raise SkillformerError(f"no checkpoints named cpu_<task>[_variant] under {args.checkpoints}")
        specs, costs = [], {}
        for task, label, path in found:
            episodes = open_dataset(args.data / task, split=args.split)
            if not episodes:
                raise SkillformerError(f"no {args.split} episodes in {args.data / task}")
            specs.append(EvalSpec(label=label, checkpoint=str(path), task=task, episodes=episodes))
            cost = path / "train_cost.json"
            if cost.is_file():
                costs[f"{task}/{label}"] = json.loads(cost.read_text())
        if args.workers > 1:
            _evaluate_parallel(found, args.data, args.split, args.out, args.plots, args.workers)
        else:
            evaluate_many(specs, out_dir=args.out, plots=args.plots,
                          on_report=lambda spec, rep: print(f"evaluated {spec.label} on {rep.task.name}", flush=True))
        lines = ["", "## Training cost (this 2-core CPU machine)", "", "| task | method | steps | train time |",
                 "| --- | --- | --- | --- |"]
        for key, cost in sorted(costs.items()):
            task, label = key.split("/", 1)
            lines.append(f"| {task} | {label} | {cost['step'].removeprefix('step_').lstrip('0')} | "
                         f"{cost['train_seconds'] / 60:.1f} min |")
        results = args.out / "results.md"
        results.write_text(results.read_text() + "\n".join(lines) + "\n")
        (args.out / "train_cost.json").write_text(json.dumps(costs, indent=1) + "\n")
        summary = summary_table(json.loads((args.out / "results.json").read_text()), costs)
        (args.out / "summary.md").write_text(
            "Overall per task and method (mean ± std over held-out episodes); the key skill's change against "
            "Vision Only / w/o Events (negative = lower error). Written by `python -m skillformer_ros.results`.\n\n"
            + summary)
    except SkillformerError as exc:
        print(f"skillformer-results: error: {exc}", file=sys.stderr)
        return 2
    print((args.out / "results.md").read_text())
    return 0


if __name__ == "__main__":
    sys.exit(main())
