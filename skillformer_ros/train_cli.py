"""``skillformer-train``: train SkillFormer, an ablation, FiLM or ReWiND from a YAML config.

    skillformer-train --config config/train/cpu_lamp_replacement.yaml
    skillformer-train --config config/train/cpu_lamp_replacement.yaml --resume
    skillformer-train --config config/train/cpu_bottle_capping_h2.yaml --set batch_size=16 --set model.dropout=0.0
    torchrun --nproc_per_node 4 -m skillformer_ros.train_cli --config config/train/paper_lamp_replacement.yaml

A new task and data folder (no file of this repository to copy):

    skillformer-train --init-config my_task_train.yaml --task my_task.yaml --data data/export/my_task
    skillformer-train --config my_task_train.yaml

``--init-config`` writes a self-contained config (no ``base``) from ``--template`` (default: the CPU
default model of ``config/train/_base_cpu.yaml``) with the task (a built-in name or a task YAML path),
the export root and the run directory (default ``artifacts/runs/<config stem>``), validated, and says
what the export holds. Paths in it are relative to the working directory, as in every training config.
Before training, an empty train split (or an empty evaluation split) is refused, naming the split and
how to choose the held-out episodes.

The run directory (``out``, default ``artifacts/runs/<config stem>``) receives the resolved config, a
JSON-lines log, atomic checkpoints with the resumable training state and, at the end, the final model
in ``<out>/model`` (what ``skillformer-bag eval`` and the inference node load). Errors of the core
are printed as one line naming what was wrong, with exit status 2. The tool needs no ROS: it lives
here because it is one of the package's console scripts.
"""

from __future__ import annotations

import argparse
import json
import sys
from typing import Any, Sequence

import yaml

from skillformer_core.errors import ConfigError, SkillformerError

__all__ = ["main", "build_parser", "parse_overrides", "init_config", "check_splits"]


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="skillformer-train", description=__doc__.splitlines()[0])
    parser.add_argument("--config", default=None,
                        help="training YAML, or the name of a shipped one (config/train/<name>.yaml)")
    parser.add_argument("--init-config", default=None, metavar="PATH",
                        help="write a self-contained training config for --task and --data to PATH, then exit")
    parser.add_argument("--template", default=None, metavar="CONFIG",
                        help="what --init-config starts from: a training YAML or a shipped config name "
                             "(default _base_cpu, the CPU default model)")
    parser.add_argument("--task", default=None, metavar="NAME_OR_YAML",
                        help="the task: a built-in name or a task YAML file (required with --init-config; "
                             "otherwise overrides the config's)")
    parser.add_argument("--force", action="store_true", help="--init-config: replace an existing file")
    parser.add_argument("--resume", action="store_true",
                        help="continue from <out>/checkpoints/LATEST (bit-identical to an uninterrupted run)")
    parser.add_argument("--overwrite", action="store_true",
                        help="delete the run's existing checkpoints and start over")
    parser.add_argument("--max-steps", type=int, default=None,
                        help="stop (with a checkpoint) after this many optimizer steps in total")
    parser.add_argument("--data", default=None, help="override the export root")
    parser.add_argument("--out", default=None, help="override the run directory")
    parser.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                        help="override a config value (dotted key, YAML value), e.g. model.d_model=64; repeatable")
    return parser


def parse_overrides(items: Sequence[str]) -> dict[str, Any]:
    """``["a.b=1", "c=x"]`` -> ``{"a": {"b": 1}, "c": "x"}`` (values parsed as YAML scalars/lists);
    ConfigError for an item that is not ``KEY=VALUE`` with a dotted key and a YAML value."""
    out: dict[str, Any] = {}
    for item in items:
        key, sep, raw = item.partition("=")
        if not sep or not key or any(not part for part in key.split(".")):
            raise ConfigError(f"--set {item!r}: expected KEY=VALUE with a dotted key, e.g. model.d_model=64")
        try:
            value = yaml.safe_load(raw)
        except yaml.YAMLError as exc:
            raise ConfigError(f"--set {item!r}: value is not valid YAML: {exc}") from exc
        node = out
        parts = key.split(".")
        for part in parts[:-1]:
            node = node.setdefault(part, {})
            if not isinstance(node, dict):
                raise ConfigError(f"--set {item!r}: {part!r} was already set to a value")
        node[parts[-1]] = value
    return out


def init_config(args: argparse.Namespace) -> dict[str, Any]:
    """``--init-config``: write the config and return what was written (path, task, data, out, episodes)."""
    from pathlib import Path

    from skillformer_core.recordings.dataset import INDEX_FILENAME, read_index
    from skillformer_core.fsutil import atomic_write_text
    from skillformer_core.training.config import DEFAULT_INIT_TEMPLATE, init_config_dict

    if args.config is not None:
        raise ConfigError("--init-config writes a new config; it takes no --config (use --template to start from one)")
    missing = [flag for flag, value in (("--task", args.task), ("--data", args.data)) if value is None]
    if missing:
        raise ConfigError(f"--init-config needs {' and '.join(missing)} (the task YAML or built-in name, and the export "
                          "root skillformer-bag export writes)")
    path = Path(args.init_config)
    if path.suffix not in (".yaml", ".yml"):
        raise ConfigError(f"--init-config {path}: the file name must end in .yaml or .yml")
    if path.exists() and not args.force:
        raise ConfigError(f"--init-config {path} exists already; --force replaces it")
    template = args.template or DEFAULT_INIT_TEMPLATE
    out = args.out or f"artifacts/runs/{path.stem}"
    values = init_config_dict(args.task, args.data, out, template, parse_overrides(args.overrides))
    header = (f"# Training config for task {args.task} on {args.data}, written by skillformer-train --init-config\n"
              f"# from {template} (self-contained: no base). Train with:\n"
              f"#   skillformer-train --config {path}\n"
              "# Paths are relative to the directory skillformer-train runs in.\n")
    atomic_write_text(path, header + yaml.safe_dump(values, sort_keys=False))
    summary: dict[str, Any] = {"config": str(path), "task": args.task, "data": args.data, "out": out}
    index_path = Path(args.data) / INDEX_FILENAME
    if index_path.is_file():
        entries = read_index(args.data)["episodes"]
        summary["episodes"] = {name: sum(e.get("split") == name for e in entries) for name in ("train", "test")}
    else:
        summary["episodes"] = None
        print(f"skillformer-train: note: {index_path} does not exist yet; export the recordings first "
              f"(skillformer-bag export RECORDINGS --task {args.task} --out {args.data})", file=sys.stderr)
    return summary


def check_splits(config: Any) -> None:
    """Refuse to start on an empty train split (or evaluation split), saying how to choose one."""
    from skillformer_core.recordings.dataset import INDEX_FILENAME, check_split_nonempty

    if not (config.data / INDEX_FILENAME).is_file():
        return  # the trainer names the missing index.json
    what = f"training {config.source or 'config'}"
    check_split_nonempty(config.data, "train", what=what)
    if config.eval.every_epochs > 0:
        check_split_nonempty(config.data, config.eval.split, what=f"{what} (eval.every_epochs > 0)")


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        if args.init_config is not None:
            print(json.dumps(init_config(args)))
            return 0
        if args.config is None:
            raise ConfigError("give --config CONFIG (a training YAML or a shipped config name), or --init-config PATH "
                              "--task TASK --data EXPORT to write one for a new task")
        from skillformer_core.training.config import load_train_config
        from skillformer_core.training.run_dir import RunDir

        overrides = parse_overrides(args.overrides)
        if args.task is not None:
            overrides["task"] = args.task
        if args.data is not None:
            overrides["data"] = args.data
        if args.out is not None:
            overrides["out"] = args.out
        if args.max_steps is not None and args.max_steps < 1:
            raise ConfigError(f"--max-steps must be >= 1, got {args.max_steps}")
        if args.resume and args.overwrite:
            raise ConfigError("--resume and --overwrite exclude each other")
        config = load_train_config(args.config, overrides)
        check_splits(config)
        if args.overwrite:
            import shutil

            run = RunDir(config.out)
            # Everything of the previous run except the frozen-feature cache (validated, and costly).
            shutil.rmtree(run.checkpoints, ignore_errors=True)
            shutil.rmtree(run.model_dir, ignore_errors=True)
            for path in (run.log_path, run.events_path):
                path.unlink(missing_ok=True)
        from skillformer_core.training.trainer import train

        result = train(config, resume=args.resume, max_steps=args.max_steps)
    except SkillformerError as exc:
        print(f"skillformer-train: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("skillformer-train: interrupted (resume with --resume from the last checkpoint)", file=sys.stderr)
        return 130
    summary = {
        "run_dir": str(result.run_dir),
        "model": None if result.model_dir is None else str(result.model_dir),
        "steps": result.global_step,
        "epochs": result.epoch,
        "finished": result.finished,
        "last_loss": result.last_loss,
        "seconds": round(result.seconds, 1),
    }
    print(json.dumps(summary))
    return 0


if __name__ == "__main__":
    sys.exit(main())
