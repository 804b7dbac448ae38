"""``skillformer-bag robustness``: the paper's robustness suite for one or more checkpoints on one task.

::

    skillformer-bag robustness --checkpoints-dir checkpoints --data data/export/lamp_replacement \\
        --out artifacts/robustness/lamp_replacement --threads 1
    skillformer-bag robustness --checkpoint checkpoints/cpu_lamp_replacement --data data/export/lamp_replacement \\
        --out /tmp/robust --max-episodes 1 --perturb blur:15 hflip memory_blackout

Every model is evaluated clean and under every perturbation (default: the paper's whole suite, 19
perturbation levels; ``--perturb`` picks a subset) on the held-out split, through the same causal online
estimator as ``skillformer-bag eval`` (the ReWiND clip baseline through its own causal clips, with the
perturbations that exist for it: see ``skillformer_core.evaluation.run``). Writes ``robustness.json``, ``robustness.md`` (MSE x1e-3, rows =
perturbation:level, columns = models, per-skill detail) and ``radar_<task>.png`` under ``--out``, each
atomically; finished cells are kept in ``--out/cells/`` so ``--resume`` continues an interrupted run.
``--data`` is an export root or bags, as for ``eval`` (bags are exported at the first model's input size).
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from .eval_cmd import ENGINE_CHOICES

__all__ = ["add_parser", "run", "default_label"]


def add_parser(subparsers: Any) -> argparse.ArgumentParser:
    p = subparsers.add_parser(
        "robustness",
        help="the paper's robustness suite: MSE of every checkpoint under every perturbation, table + radar plot",
        description=__doc__.splitlines()[0].replace("``", ""),
    )
    p.add_argument("--checkpoint", action="append", default=[], metavar="DIR",
                   help="checkpoint directory (repeat for several models)")
    p.add_argument("--label", action="append", default=[], metavar="NAME",
                   help="method name of each --checkpoint, in the same order (default: the paper's name for "
                        "cpu_<task>[_variant] directories, else the directory name)")
    p.add_argument("--checkpoints-dir", default=None, metavar="DIR",
                   help="also every cpu_<task>[_variant] checkpoint of the data's task under DIR")
    p.add_argument("--data", required=True, metavar="DIR",
                   help="export root (index.json), a rosbag2 directory, or a folder of bags")
    p.add_argument("--out", required=True, metavar="DIR", help="output directory")
    p.add_argument("--perturb", nargs="+", default=None, metavar="NAME[:LEVEL]",
                   help="perturbations to run after clean (default: the paper suite), e.g. blur:7 hflip speed:2")
    p.add_argument("--split", choices=("train", "test", "all"), default=None,
                   help="episodes to score (default: test for an export root, all for bags)")
    p.add_argument("--task", default=None, metavar="NAME", help="built-in task name or task YAML")
    p.add_argument("--active-source", choices=("tracker", "oracle"), default="tracker",
                   help="active skill from the model's own events (tracker, default) or the annotations")
    p.add_argument("--max-episodes", type=int, default=None, metavar="N", help="score at most N episodes")
    p.add_argument("--device", default="cpu", help="torch device (default cpu)")
    p.add_argument("--dtype", choices=("float32", "bfloat16"), default=None,
                   help="compute precision (default: the checkpoint's stored precision)")
    p.add_argument("--threads", type=int, default=None, metavar="N", help="torch intra-op threads")
    p.add_argument("--engine", choices=ENGINE_CHOICES, default=None,
                   help="inference engine, as skillformer-bag eval's (default onnxruntime, or torch where only "
                        "torch runs what was asked: a GPU --device, bfloat16)")
    p.add_argument("--resume", action="store_true",
                   help="reuse the finished cells of an earlier run in --out/cells (same checkpoints and episodes)")
    p.add_argument("--no-radar", action="store_true", help="do not draw the radar plot")
    p.add_argument("--json", action="store_true", help="print a one-line JSON summary instead of the tables")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(run=run)
    return p


def default_label(checkpoint: Path, task: str | None) -> str:
    """The paper's method name of a ``cpu_<task>[_variant]`` or baseline directory (see
    skillformer_ros.results), else its name."""
    from skillformer_ros.results import BASELINE_LABELS, VARIANT_LABELS

    name = checkpoint.name
    for prefix, label in BASELINE_LABELS.items():
        if task and name == f"{prefix}_{task}":
            return label
    if task and name.startswith(f"cpu_{task}"):
        variant = name.removeprefix(f"cpu_{task}").removeprefix("_")
        if variant in VARIANT_LABELS:
            return VARIANT_LABELS[variant]
    return name


def _models(args: argparse.Namespace, task: str) -> list[Any]:
    from skillformer_core.errors import ConfigError
    from skillformer_core.evaluation.robustness import SuiteModel
    from skillformer_ros.results import discover

    if args.label and len(args.label) != len(args.checkpoint):
        raise ConfigError(f"--label given {len(args.label)} times for {len(args.checkpoint)} --checkpoint(s); "
                          "give one per checkpoint, or none")
    entries = [(label, Path(path)) for label, path in
               zip(args.label or [default_label(Path(c), task) for c in args.checkpoint], args.checkpoint)]
    if args.checkpoints_dir is not None:
        found = [(entry.label, entry.path) for entry in discover(Path(args.checkpoints_dir))
                 if entry.task == task and entry.seed == 0]
        if not found:
            raise ConfigError(f"--checkpoints-dir {args.checkpoints_dir}: no cpu_{task}[_variant] checkpoint")
        known = {p.resolve() for _, p in entries}
        entries += [(label, path) for label, path in found if path.resolve() not in known]
    if not entries:
        raise ConfigError("give at least one --checkpoint or a --checkpoints-dir")
    return [SuiteModel(label, str(path)) for label, path in entries]


def _data_task(data: Path, task: Any) -> str | None:
    """The task of the data before any model is loaded: --task, or the export root's index."""
    from skillformer_core.recordings.dataset import INDEX_FILENAME, read_index

    if task is not None:
        return task.name
    if (data / INDEX_FILENAME).is_file():
        return str(read_index(data).get("task") or "") or None
    return None


def run(args: argparse.Namespace) -> int:
    import torch
    from tqdm import tqdm

    from skillformer_core.errors import ConfigError, DatasetError
    from skillformer_core.model.resolve import resolve_model
    from skillformer_core.evaluation.robustness import resolve_perturbations, run_suite

    from .eval_cmd import _resolve_task, engine_for, load_episodes

    if args.max_episodes is not None and args.max_episodes < 1:
        raise ConfigError(f"--max-episodes must be >= 1, got {args.max_episodes}")
    if args.threads is not None:
        if args.threads < 1:
            raise ConfigError(f"--threads must be >= 1, got {args.threads}")
        torch.set_num_threads(args.threads)
    perturbations = resolve_perturbations(args.perturb)  # bad names fail before anything is loaded
    task = _resolve_task(args.task)
    data = Path(args.data)
    task_name = _data_task(data, task)
    if task_name is None and args.checkpoints_dir is not None:
        raise ConfigError("--checkpoints-dir needs the task: pass --task, or an export root as --data")
    models = _models(args, task_name or "")
    first = resolve_model(models[0].checkpoint).model.config
    sizes = (tuple(first.rgb_encoder.image_size), tuple(first.tactile_encoder.image_size))
    out = Path(args.out)

    started = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="skillformer-robustness-") as tmp:
        episodes = load_episodes(data, args.split, Path(tmp), sizes[0], sizes[1], task=task, progress=not args.quiet)
        if args.max_episodes is not None:
            episodes = episodes[: args.max_episodes]
        if not episodes:
            raise DatasetError(f"{args.data}: no episodes to score (split {args.split or 'default'!r})")
        total = len(models) * (1 + len(perturbations)) * len(episodes)
        dtype = None if args.dtype is None else getattr(torch, args.dtype)
        bar = tqdm(total=total, unit="episode", desc="robustness", disable=args.quiet, file=sys.stderr)

        def on_episode(model: str, perturbation: str, _result: Any) -> None:
            bar.set_postfix_str(f"{model} / {perturbation}", refresh=False)
            bar.update(1)

        result = run_suite(
            models, episodes, task, perturbations, args.active_source, device=args.device,
            dtype=dtype, cache_dir=out / "cells",
            resume=args.resume, on_episode=on_episode,
            engine=args.engine or engine_for(args.device, dtype, None, "robustness"),
        )
        bar.close()
    written = result.write(out, radar=not args.no_radar)
    wall_s = time.perf_counter() - started
    if args.json:
        largest = result.largest_increase()
        print(json.dumps({
            "task": result.task, "models": list(result.models), "episodes": len(result.episodes),
            "perturbations": list(result.perturbations), "wall_s": round(wall_s, 1),
            "overall_mse": {m: {p: result.cell(m, p).overall["mse"].mean for p in result.perturbations}
                            for m in result.models},
            "largest_increase": None if largest is None else largest.to_dict(),
            "files": {k: str(v) for k, v in written.items()},
        }, allow_nan=False))
    else:
        print(result.to_markdown(), end="")
        print(f"\nwrote {', '.join(str(p) for p in written.values())} in {wall_s:.0f} s")
    return 0
