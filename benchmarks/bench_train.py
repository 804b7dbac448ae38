"""Training speed of a shipped config: steps/s per stage, event-selection time, projected run time.

    .venv/bin/python benchmarks/bench_train.py --config config/train/cpu_lamp_replacement.yaml
    .venv/bin/python benchmarks/bench_train.py --config config/train/cpu_lamp_replacement.yaml \\
        --data /tmp/export/lamp_replacement --steps 12 --variants

Measures on the real export (the config's ``data`` unless ``--data``), in a temporary run directory
(any config: SkillFormer family or ReWiND):

- ``stage1_step_s``: median seconds of an optimizer step with zeroed event slots;
- ``stage2_step_s``: the same with a full memory (the annotated skill ends serve as events, so the cost
  is that of a trained model whose events fire as annotated);
- ``selection_s``: one event selection over every training episode;
- ``projected_total_s``: ``stage1_epochs * steps * stage1 + stage2_epochs * steps * stage2 +
  selections * selection + setup`` in wall seconds (checkpoints, ~0.1 s each, are left out);
  ``projected_idle_s`` the same from CPU seconds / threads (an otherwise idle machine).

``--variant KEY=VALUE`` (repeatable) times the config with that override too, side by side, e.g.
``--variant precision=fp32 --variant query_mode=all``. ``--variants`` adds, side by side in the same process (these machines are noisy: compare ratios),
the step time with the other thread count (1 <-> 2) and with ``memory_grad`` on. Prints one JSON
object on stdout.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from skillformer_core.training.config import deep_merge, load_train_config  # noqa: E402
from skillformer_core.estimator.batched import SelectedEvent  # noqa: E402
from skillformer_core.training.rewind_trainer import RewindTrainer  # noqa: E402
from skillformer_core.training.base_trainer import TrainerBase  # noqa: E402
from skillformer_core.training.trainer import SkillFormerTrainer  # noqa: E402
from skillformer_ros.train_cli import parse_overrides  # noqa: E402  (pure: no ROS import)


def annotated_events(trainer: SkillFormerTrainer) -> list[list[SelectedEvent]]:
    """The last tick of every annotated skill run: where a well-trained model's events fire."""
    out = []
    for ep in trainer.episodes:
        active = np.asarray(ep.active)
        ends = np.flatnonzero((active[:-1] != active[1:]) & (active[:-1] >= 0))
        out.append([SelectedEvent(int(t), int(active[t]), 1, 1.0) for t in ends])
    return out


def time_steps(trainer: TrainerBase, steps: int, warmup: int = 2) -> tuple[float, float]:
    """Median (wall, process CPU) seconds of an optimizer step."""
    samples = trainer.epoch_samples(0)
    b = trainer.config.batch_size
    wall, cpu = [], []
    for i in range(warmup + steps):
        chunk = samples.take(slice((i % trainer.steps_per_epoch) * b, (i % trainer.steps_per_epoch + 1) * b))
        started, started_cpu = time.perf_counter(), time.process_time()
        trainer._step(chunk)
        if i >= warmup:
            wall.append(time.perf_counter() - started)
            cpu.append(time.process_time() - started_cpu)
    return statistics.median(wall), statistics.median(cpu)


def timed(function) -> tuple[float, float]:
    started, started_cpu = time.perf_counter(), time.process_time()
    function()
    return time.perf_counter() - started, time.process_time() - started_cpu


def measure(config, steps: int) -> dict:
    """Wall and CPU seconds of the parts of a run, and the projected run time from each.

    ``projected_total_s`` is wall clock on this machine as loaded now. ``projected_idle_s`` divides
    CPU seconds by the threads in use, i.e. what an otherwise idle machine would take if the threads
    scaled perfectly; the shared test machines are rarely idle, so read both.
    """
    holder: dict = {}
    kind = RewindTrainer if config.model_kind == "rewind" else SkillFormerTrainer
    # Setup includes computing the features of frozen encoders (ReWiND, w/o FAF): a fresh run does it once.
    setup_s, setup_cpu = timed(lambda: holder.setdefault("t", kind(config, log=lambda _m: None)))
    trainer = holder["t"]
    stage1, stage1_cpu = time_steps(trainer, steps)
    result = {"setup_s": setup_s, "stage1_step_s": stage1, "stage1_step_cpu_s": stage1_cpu,
              "stage2_step_s": stage1, "stage2_step_cpu_s": stage1_cpu, "selection_s": 0.0, "selection_cpu_s": 0.0,
              "selections": 0, "steps_per_epoch": trainer.steps_per_epoch,
              "train_episodes": len(trainer.episodes), "train_ticks": int(sum(e.num_ticks for e in trainer.episodes)),
              "memory_capacity": getattr(trainer, "capacity", 0)}
    if getattr(trainer, "capacity", 0) > 0:
        result["selection_s"], result["selection_cpu_s"] = timed(trainer.select_events)
        trainer._set_events(annotated_events(trainer), config.stage1_epochs)
        result["stage2_step_s"], result["stage2_step_cpu_s"] = time_steps(trainer, steps)
        result["selections"] = sum(trainer.selection_due(e) for e in range(config.epochs))
    per_epoch = trainer.steps_per_epoch

    def project(suffix: str, setup: float) -> float:
        return (config.stage1_epochs * per_epoch * result[f"stage1_step{suffix}"]
                + config.stage2_epochs * per_epoch * result[f"stage2_step{suffix}"]
                + result["selections"] * result[f"selection{suffix}"] + setup)

    threads = max(1, min(config.num_threads, os.cpu_count() or 1))
    result["projected_total_s"] = project("_s", setup_s)
    result["projected_idle_s"] = project("_cpu_s", setup_cpu) / threads
    result["stage1_steps_per_s"] = 1.0 / result["stage1_step_s"]
    result["stage2_steps_per_s"] = 1.0 / result["stage2_step_s"]
    result["samples_per_s"] = config.batch_size / result["stage2_step_s"]
    result["load_average_1min"] = os.getloadavg()[0]
    return result


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--config", default=str(ROOT / "config/train/cpu_lamp_replacement.yaml"))
    parser.add_argument("--data", default=None, help="export root (default: the config's data)")
    parser.add_argument("--steps", type=int, default=8, help="timed steps per measurement")
    parser.add_argument("--variants", action="store_true", help="also time 1 thread and memory_grad=True")
    parser.add_argument("--variant", dest="variants_set", action="append", default=[], metavar="KEY=VALUE",
                        help="also time the config with this override, side by side (e.g. precision=fp32, "
                             "query_mode=all); repeatable, one variant each")
    parser.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                        help="override a config value, as skillformer-train --set; repeatable")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory(prefix="bench_train_") as tmp:
        overrides = parse_overrides(args.overrides)
        overrides.update({"out": tmp, "progress_bar": False})
        if args.data:
            overrides["data"] = args.data
        config = load_train_config(args.config, overrides)
        report = {"config": args.config, "data": str(config.data), "batch_size": config.batch_size,
                  "epochs": [config.stage1_epochs, config.stage2_epochs], "samples_per_epoch": config.samples_per_epoch,
                  "num_threads": config.num_threads, "torch": torch.__version__}
        report["precision"] = config.precision
        report["default"] = measure(config, args.steps)
        for variant in args.variants_set:
            changed = load_train_config(args.config, deep_merge(overrides, parse_overrides([variant])))
            report[variant] = measure(changed, args.steps)
            report.setdefault("ratios", {})[f"{variant} over default"] = (
                report[variant]["stage2_step_s"] / report["default"]["stage2_step_s"])
        if args.variants:
            other = 2 if config.num_threads == 1 else 1
            report[f"threads_{other}"] = measure(dataclasses.replace(config, num_threads=other), args.steps)
            report["memory_grad"] = measure(dataclasses.replace(config, memory_grad=True), args.steps)
            base = report["default"]["stage2_step_s"]
            report.setdefault("ratios", {}).update({
                f"threads_{other}_over_default": report[f"threads_{other}"]["stage2_step_s"] / base,
                "memory_grad_over_default": report["memory_grad"]["stage2_step_s"] / base,
                "memory_grad_over_default_cpu": report["memory_grad"]["stage2_step_cpu_s"]
                / report["default"]["stage2_step_cpu_s"],
            })
    print(json.dumps(report, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
