"""``skillformer-bag eval``: score a checkpoint on held-out episodes (report.json, report.md, plots).

::

    skillformer-bag eval --checkpoint artifacts/checkpoints/cpu_lamp_replacement \\
        --data data/lamp_replacement --out artifacts/eval/lamp --plots 4
    skillformer-bag eval --checkpoint CKPT --data bags/ --out OUT --perturb blur:7 --active-source oracle

``--data`` is an export root (``index.json``, see ``skillformer-bag export``) or a rosbag2 directory /
a folder of them; bags are exported first (to a temporary directory, or ``--export-dir``) at the
model's input sizes with the export defaults and the sensor-input options (``--drivers PRESET``, topics,
stamp sources, passthrough encodings, as the nodes take them), and resampled to the model's training tick
rate as skillformer-infer does (``--rate-adaptation``); episodes of an export root at another tick rate
are refused with the rates named. ``--split`` defaults to ``test`` for an export root and
to every given bag otherwise; ``--test-episodes NAME_OR_PATTERN ...`` or ``--split-file FILE`` name the
held-out episodes instead of the export's split (and then ``--split`` defaults to ``test``).

The task is the one the checkpoint was trained on (its stored task graph), so ``--task`` is only needed
to score another task of the checkpoint (a built-in name or a task YAML file, checked against the skills
the checkpoint embedded). ``--mcap`` writes each episode's per-tick predictions and events as
``skillformer_msgs/SkillProgress`` / ``SkillEvent`` on the sensor clock into an MCAP file beside its
recording (``<bag>.skillformer.mcap``; ``--mcap DIR``: into DIR), to scrub through both in an MCAP viewer.

Episodes are replayed tick by tick through the same online estimator the
inference node runs, so the numbers are the ones the robot would get. Its encoders and fusion run on
``--engine`` (default onnxruntime: the checkpoint's ONNX graphs, exported on first use and cached in
``<checkpoint>/onnx`` or ``--onnx-cache-dir``; ``torch``: the model's own modules). The Markdown table is printed
at the end; ``--json`` prints the aggregates as one JSON line instead.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from pathlib import Path
from typing import Any

from .inputs import add_input_options, input_options

__all__ = ["add_parser", "run", "load_episodes", "check_episode_rates", "checkpoint_task_of", "mcap_path_for",
           "engine_for", "ENGINE_CHOICES"]

_SPLITS = ("train", "test", "all")
#: skillformer_core.engine.ENGINES, named here so building the parser does not import torch.
ENGINE_CHOICES = ("torch", "onnxruntime")


def add_parser(subparsers: Any) -> argparse.ArgumentParser:
    p = subparsers.add_parser(
        "eval",
        help="score a checkpoint on exported episodes or bags (MSE, MAE, Pearson r, Delay@0.9)",
        description=__doc__.splitlines()[0].replace("``", ""),
    )
    p.add_argument("--checkpoint", required=True, metavar="DIR", help="checkpoint directory")
    p.add_argument("--data", required=True, metavar="DIR",
                   help="export root (index.json), a rosbag2 directory, or a folder of bags")
    p.add_argument("--out", required=True, metavar="DIR", help="output directory for report.json / report.md / plots")
    p.add_argument("--split", choices=_SPLITS, default=None,
                   help="episodes to score (default: test for an export root, all for bags)")
    p.add_argument("--task", default=None, metavar="NAME_OR_YAML",
                   help="built-in task name or a task YAML file (default: the task the checkpoint was trained on)")
    p.add_argument("--test-episodes", nargs="+", default=None, metavar="NAME_OR_PATTERN",
                   help="score these episodes as the test split (ids or shell patterns) instead of the export's split")
    p.add_argument("--split-file", default=None, metavar="FILE",
                   help="the test episodes from a split file (YAML/JSON {test: [...]} or one name per line)")
    p.add_argument("--on-bad-frame", choices=("fail", "skip"), default="fail",
                   help="bags with bad frames: refuse them naming every bad frame (default), or drop the frames as "
                        "the live nodes do (as skillformer-bag export --on-bad-frame)")
    p.add_argument("--mcap", nargs="?", const="", default=None, metavar="DIR",
                   help="write per-tick SkillProgress / SkillEvent messages of each episode into an MCAP file "
                        "beside its recording (<bag>.skillformer.mcap), or into DIR")
    p.add_argument("--active-source", choices=("tracker", "oracle"), default="tracker",
                   help="active skill from the model's own events (tracker, default) or the annotations")
    p.add_argument("--max-episodes", type=int, default=None, metavar="N", help="score at most N episodes")
    p.add_argument("--plots", type=int, default=4, metavar="N",
                   help="write figures of the first N episodes (default 4)")
    p.add_argument("--perturb", default=None, metavar="NAME[:LEVEL]",
                   help="robustness perturbation, e.g. blur:7, speed:0.5, hflip, memory_blackout, event_jitter:-5")
    p.add_argument("--memory-capacity", type=int, default=None, metavar="K",
                   help="event memory slots (default: the task's K; 0 for a model without memory)")
    p.add_argument("--device", default="cpu", help="torch device (default cpu)")
    p.add_argument("--dtype", choices=("float32", "bfloat16"), default=None,
                   help="compute precision (default: the checkpoint's stored precision)")
    p.add_argument("--precision", choices=("fp32", "bf16", "mixed"), default=None,
                   help="as the inference node's precision parameter (mixed: bf16 fusion, fp32 encoders); "
                        "overrides --dtype")
    p.add_argument("--engine", choices=ENGINE_CHOICES, default=None,
                   help="inference engine (skillformer_core.engine): onnxruntime (the checkpoint's ONNX graphs, CPU fp32; "
                        "the default) or torch (needed for --device cuda, --precision bf16/mixed, --dtype bfloat16, "
                        "which then select it)")
    p.add_argument("--onnx-cache-dir", default=None, metavar="DIR",
                   help="where the onnxruntime engine caches the checkpoint's ONNX graphs (default: <checkpoint>/onnx; "
                        "for a read-only checkpoint directory)")
    p.add_argument("--label", default=None, help="method name in the report (default: the checkpoint's name)")
    p.add_argument("--export-dir", default=None, metavar="DIR",
                   help="keep the episodes exported from bags here (default: a temporary directory)")
    p.add_argument("--json", action="store_true", help="print the aggregates as one JSON line on stdout")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument("--rate-adaptation", choices=("resample", "refuse", "off"), default="resample",
                   help="bags whose sets come at another rate than the model was trained at: resample them to "
                        "it (default), refuse, or score them as they are (off)")
    p.add_argument("--trained-tick-rate-hz", type=float, default=None, metavar="HZ",
                   help="the model's training tick rate where the checkpoint does not store it (default 25)")
    add_input_options(p)
    p.set_defaults(run=run)
    return p


def _resolve_task(name: str | None):
    """A built-in task name or a task YAML path; None stays None (the checkpoint's or episodes' task)."""
    from skillformer_core.tasks import resolve_task

    return None if name is None else resolve_task(name)


def load_episodes(
    data: str | Path,
    split: str | None,
    export_root: Path,
    rgb_size: tuple[int, int],
    tactile_size: tuple[int, int],
    task: Any = None,
    progress: bool = True,
    inputs: dict[str, Any] | None = None,
    tick_rate_hz: float | None = None,
    rule: Any = None,
) -> list[Any]:
    """Episodes of an export root, or of bags exported into ``export_root`` first (with the sensor-input
    options ``inputs`` and resampled to ``tick_rate_hz`` when given).

    ``split`` "train" / "test" / "all"; ``None``: "test" of an export root, every bag otherwise. ``rule``
    (a :class:`~skillformer_core.recordings.dataset.SplitRule`) replaces the export's split (``split`` then defaults
    to "test"). An empty split is a DatasetError saying how to choose one, and so is a ``data`` that does
    not exist."""
    from skillformer_core.recordings.dataset import INDEX_FILENAME, EpisodeData, SplitRule, check_split_nonempty, open_dataset
    from skillformer_core.errors import DatasetError

    data = Path(data)
    if rule is not None and split is None:
        split = "test"
    if (data / INDEX_FILENAME).is_file():
        if rule is not None:
            episodes = open_dataset(data)
            rule.check_matches([e.episode for e in episodes])
            return episodes if split == "all" else [e for e in episodes if rule.split_of(e.episode) == split]
        if split != "all":
            check_split_nonempty(data, split or "test", what="eval")
        return open_dataset(data, None if split == "all" else (split or "test"))
    if not data.exists():
        raise DatasetError(f"{data} does not exist")
    from skillformer_core.bag import find_bags
    from skillformer_core.recordings.export import ExportConfig, export_bag

    config = ExportConfig(rgb_size=rgb_size, tactile_size=tactile_size, tick_rate_hz=tick_rate_hz, **(inputs or {}))
    bags = find_bags([data])
    if split in ("train", "test"):
        # Chosen by the annotations' episode ids before anything is exported.
        from skillformer_core.recordings.annotations import load_annotation

        rule = rule if rule is not None else SplitRule(config.test_fraction)
        ids = {bag: load_annotation(bag).episode for bag in bags}
        rule.check_matches(list(ids.values()))
        chosen = [bag for bag in bags if rule.split_of(ids[bag]) == split]
        if not chosen:
            names = ", ".join(list(ids.values())[:6]) + (" ..." if len(ids) > 6 else "")
            raise DatasetError(f"eval: the {split!r} split of the {len(bags)} recording(s) in {data} ({names}) is "
                               f"empty under {rule.describe()}; name the episodes to score with --test-episodes "
                               "NAME_OR_PATTERN or --split-file FILE, or score every recording (no --split)")
        bags = chosen
    episodes = []
    for i, bag in enumerate(bags):
        if progress:
            print(f"export {i + 1}/{len(bags)}: {bag}", file=sys.stderr)
        episodes.append(EpisodeData.open(export_bag(bag, export_root, task=task, config=config, overwrite=True)))
    return episodes


def checkpoint_task_of(resolved: Any, requested: str | None, checkpoint: str) -> Any:
    """The task to score: ``requested`` checked against the checkpoint's vocabulary, or the task the
    checkpoint was trained on; None (the episodes' task) for a checkpoint that records no task at all.
    TaskError when the requested task does not resolve or does not match the checkpoint's vocabulary."""
    from collections.abc import Mapping

    from skillformer_core.tasks import checkpoint_task

    metadata = resolved.metadata or {}
    embeddings = resolved.skill_embeddings
    if not isinstance(embeddings, Mapping):
        return _resolve_task(requested)
    if requested is None and not metadata.get("task_spec") and not metadata.get("task"):
        return None
    vocabularies = {name: tuple(emb.skill_names) for name, emb in embeddings.items()}
    return checkpoint_task(metadata, vocabularies, requested, source=f"checkpoint {checkpoint}")


def mcap_path_for(episode: Any, target: str, out: Path) -> Path:
    """Where ``--mcap`` writes an episode's predictions: ``<bag>.skillformer.mcap`` beside its recording, or
    ``<target>/<episode>.skillformer.mcap``; an episode whose recording is not on this machine goes to
    ``<out>/mcap/``."""
    name = f"{episode.episode}.skillformer.mcap"
    if target:
        return Path(target) / name
    bag = Path(str(episode.meta.get("source_bag", "")))
    if bag.name and bag.is_dir():
        return bag.parent / f"{bag.name}.skillformer.mcap"
    return out / "mcap" / name


def check_episode_rates(episodes: list[Any], trained_hz: float, what: str, tolerance: float = 0.1,
                        trained_range: Any = None) -> None:
    """Refuse episodes whose tick rate is more than ``tolerance`` outside the rates the model was trained on:
    ``trained_range`` ``[lowest, highest]`` of its training episodes (checkpoint ``tick_rate_range_hz``),
    else ``trained_hz`` alone, with a DatasetError naming them. Recordings of one setup vary by a few
    percent (dropped frames)."""
    from skillformer_core.errors import DatasetError

    low = high = trained_hz
    if isinstance(trained_range, (list, tuple)) and len(trained_range) == 2:
        low, high = min(float(trained_range[0]), trained_hz), max(float(trained_range[1]), trained_hz)
    off = [(e.episode, float(e.meta.get("tick_rate_hz", 0.0))) for e in episodes]
    off = [(name, rate) for name, rate in off
           if rate > 0 and (rate < low * (1.0 - tolerance) or rate > high * (1.0 + tolerance))]
    if off:
        shown = ", ".join(f"{name} at {rate:.1f} Hz" for name, rate in off[:3]) + (" ..." if len(off) > 3 else "")
        raise DatasetError(
            f"{what}: {len(off)} episode(s) tick at another rate than the model was trained at "
            f"({trained_hz:g} Hz): {shown}; evaluate the bags themselves (they are resampled as the live node "
            f"does), export them with --tick-rate-hz {trained_hz:g}, or pass --rate-adaptation off")


def engine_for(device: str, dtype: Any, encoder_dtype: Any, command: str = "eval") -> str:
    """The engine ``command`` (eval, robustness) runs when none is named: the default engine, or torch where only torch runs
    what was asked for (a GPU device, bf16), with a note on stderr saying so."""
    import torch

    from skillformer_core.engine import DEFAULT_ENGINE

    needs_torch = [what for what, asked in (("--device " + device, torch.device(device).type != "cpu"),
                                            ("bf16", any(t not in (None, torch.float32) for t in (dtype, encoder_dtype))))
                   if asked]
    if DEFAULT_ENGINE != "torch" and needs_torch:
        print(f"skillformer-bag {command}: {' and '.join(needs_torch)} run with engine torch", file=sys.stderr)
        return "torch"
    return DEFAULT_ENGINE


def run(args: argparse.Namespace) -> int:
    import torch
    from tqdm import tqdm

    from skillformer_core.errors import ConfigError, DatasetError
    from skillformer_core.evaluation.run import evaluate
    from skillformer_core.model.resolve import resolve_model
    from skillformer_core.estimator.online import precision_dtypes
    from skillformer_core.estimator.perturbations import parse_perturbation

    if args.max_episodes is not None and args.max_episodes < 1:
        raise ConfigError(f"--max-episodes must be >= 1, got {args.max_episodes}")
    if args.plots < 0:
        raise ConfigError(f"--plots must be >= 0, got {args.plots}")
    perturbation = parse_perturbation(args.perturb) if args.perturb else None
    from skillformer_core.recordings.dataset import SplitRule, load_split_file

    if args.test_episodes is not None and args.split_file is not None:
        raise ConfigError("--test-episodes and --split-file exclude each other")
    rule = (SplitRule(test_episodes=tuple(args.test_episodes)) if args.test_episodes is not None
            else load_split_file(args.split_file) if args.split_file is not None else None)
    resolved = resolve_model(args.checkpoint, clip_models=True)  # window models and the ReWiND baseline
    task = checkpoint_task_of(resolved, args.task, args.checkpoint)
    config = resolved.model.config
    if hasattr(config, "image_encoder"):  # ReWiND: RGB clips only (its report has no active skill or memory)
        sizes = (tuple(config.image_encoder.image_size),) * 2
    else:
        sizes = (tuple(config.rgb_encoder.image_size), tuple(config.tactile_encoder.image_size))

    with tempfile.TemporaryDirectory(prefix="skillformer-eval-") as tmp:
        export_root = Path(args.export_dir) if args.export_dir else Path(tmp)
        from skillformer_core.recordings.dataset import INDEX_FILENAME
        from skillformer_core.sync.rates import trained_tick_rate

        trained = trained_tick_rate(resolved.metadata, args.trained_tick_rate_hz)
        adaptation = args.rate_adaptation
        if trained.source == "assumed" and adaptation != "off":
            # Nothing to resample to: the checkpoint predates metadata.tick_rate_hz.
            print(f"skillformer-bag eval: {args.checkpoint} does not record the tick rate it was trained at; "
                  "episodes are scored at their own rate (--trained-tick-rate-hz HZ to adapt them)", file=sys.stderr)
            adaptation = "off"
        is_root = (Path(args.data) / INDEX_FILENAME).is_file()
        episodes = load_episodes(args.data, args.split, export_root, sizes[0], sizes[1], task=task,
                                 progress=not args.quiet, inputs={**input_options(args),
                                                                  "on_bad_frame": args.on_bad_frame},
                                 tick_rate_hz=trained.rate_hz if adaptation == "resample" else None, rule=rule)
        # Resampled bags tick at the trained rate; an export root, or bags under "refuse", are checked.
        if adaptation == "refuse" or (is_root and adaptation == "resample"):
            check_episode_rates(episodes, trained.rate_hz, str(args.data),
                                trained_range=resolved.metadata.get("tick_rate_range_hz"))
        if args.max_episodes is not None:
            episodes = episodes[: args.max_episodes]
        if not episodes:
            raise DatasetError(f"{args.data}: no episodes to score (split {args.split or 'default'!r}); choose them "
                               "with --split all, --test-episodes NAME_OR_PATTERN or --split-file FILE")
        dtype = None if args.dtype is None else getattr(torch, args.dtype)
        encoder_dtype = None
        if args.precision is not None:
            dtype, encoder_dtype = precision_dtypes(args.precision)
        engine = args.engine or engine_for(args.device, dtype, encoder_dtype)
        bar = tqdm(total=len(episodes), unit="episode", desc="eval", disable=args.quiet, file=sys.stderr)
        report = evaluate(
            resolved, episodes, task, args.active_source, perturbation,
            device=args.device, dtype=dtype, encoder_dtype=encoder_dtype,
            memory_capacity=args.memory_capacity, label=args.label or Path(args.checkpoint).name,
            on_episode=lambda _result: bar.update(1), engine=engine, onnx_cache_dir=args.onnx_cache_dir,
        )
        bar.close()
        if args.mcap is not None:
            from skillformer_core.evaluation.prediction_mcap import write_prediction_mcap

            by_name = {e.episode: e for e in episodes}
            report.prediction_mcaps = [
                str(write_prediction_mcap(mcap_path_for(by_name[ep.episode], args.mcap, Path(args.out)), ep.run,
                                          report.task, by_name[ep.episode].stamps_ns,
                                          memory_capacity=report.memory_capacity,
                                          active_source=report.active_source))
                for ep in report.episodes]
        written = report.write(args.out, plots=args.plots)
    if args.json:
        summary = {
            "task": report.task.name, "episodes": len(report.episodes), "report": str(written["json"]),
            "overall": {k: v.to_dict() for k, v in report.aggregate.overall.items()},
            "latency": report.latency,
            "constant_predictions": report.constant_predictions()["pairs"],
            "mcap": report.prediction_mcaps,
        }
        print(json.dumps(summary))
    else:
        print(report.to_markdown(), end="")
        print(f"\nwrote {written['json']}, {written['markdown']} and {len(written['plots'])} plot(s)")
        for path in report.prediction_mcaps:
            print(f"wrote {path}")
    constant = report.constant_predictions()
    if constant["pairs"]:
        print(f"skillformer-bag eval: warning: {constant['message']}", file=sys.stderr)
    return 0

