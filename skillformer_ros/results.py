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
from skillformer_core.evaluation import EvalSpec, evaluate_many
from skillformer_core.tasks import builtin_task_names

__all__ = ["VARIANT_LABELS", "discover", "main"]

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


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="skillformer-results", description=__doc__.splitlines()[0])
    parser.add_argument("--checkpoints", default="checkpoints", type=Path)
    parser.add_argument("--data", default="data/export", type=Path, help="export roots, one per task")
    parser.add_argument("--out", default="artifacts/results", type=Path)
    parser.add_argument("--split", default="test")
    parser.add_argument("--plots", type=int, default=2)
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
    except SkillformerError as exc:
        print(f"skillformer-results: error: {exc}", file=sys.stderr)
        return 2
    print((args.out / "results.md").read_text())
    return 0


if __name__ == "__main__":
    sys.exit(main())
