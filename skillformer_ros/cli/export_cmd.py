"""``skillformer-bag export``: turn recordings into training episodes (synchronized, resized, with targets).

::

    skillformer-bag export bags/ --out data/lamp --workers 2 --rgb-size 64x48 --slop-ms 40

BAGS are bag directories or folders searched for them (symbolic links followed). Episodes already
exported with the same settings are skipped, so an interrupted export is resumed by running the same
command again.

``--task`` is a built-in task name or a task YAML file (default: the built-in task each annotation
names). The held-out ("test") episodes are a hash of the episode id (``--test-fraction``, default 0.1),
or exactly the ones named with ``--test-episodes NAME_OR_PATTERN ...`` or a ``--split-file``; a later
export into the same root without any of these options keeps the root's split. A bad frame fails its
recording, naming every bad frame, unless ``--on-bad-frame skip`` drops them as the live nodes do.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from skillformer_core.recordings.dataset import INDEX_FILENAME, SplitRule, load_split_file, read_index, split_rule_of
from skillformer_core.errors import ConfigError
from skillformer_core.recordings.export import (BAD_FRAME_POLICIES, DECODE_THREADS, DEFAULT_EXPORT_SYNC, ExportConfig,
                                               export_bags)
from skillformer_core.sync.policy import SYNC_POLICIES, SyncConfig

from .inputs import add_input_options, input_options

__all__ = ["add_parser", "run", "config_from_args", "parse_size", "split_from_args"]


def parse_size(text: str) -> tuple[int, int]:
    """``"64x48"`` -> ``(64, 48)`` (W x H)."""
    try:
        w, h = (int(part) for part in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"size must look like 64x48 (W x H), got {text!r}") from None
    if w < 1 or h < 1:
        raise argparse.ArgumentTypeError(f"size must be positive, got {text!r}")
    return w, h


def add_parser(subparsers: Any) -> argparse.ArgumentParser:
    p = subparsers.add_parser(
        "export", help="export recordings to training episodes", description=__doc__.splitlines()[0].replace("``", "")
    )
    p.add_argument("bags", nargs="+", metavar="BAGS", help="bag directories, or folders containing bags")
    p.add_argument("--out", required=True, metavar="DIR", help="dataset root (index.json + one folder per episode)")
    p.add_argument("--workers", type=int, default=2, metavar="N", help="parallel processes (default 2)")
    p.add_argument("--decode-threads", type=int, default=DECODE_THREADS, metavar="N",
                   help=f"threads per recording that decode its frames beside the reader (default {DECODE_THREADS}; "
                        "1: none); the episodes are the same for any number")
    p.add_argument("--task", default=None, metavar="NAME_OR_YAML",
                   help="built-in task name or task YAML file (default: the built-in task each annotation names)")
    p.add_argument("--rgb-size", type=parse_size, default=(64, 48), metavar="WxH", help="default 64x48")
    p.add_argument("--tactile-size", type=parse_size, default=(64, 48), metavar="WxH", help="default 64x48")
    split = p.add_argument_group("held-out episodes (default: the root's existing split, else a hash at 0.1)")
    split.add_argument("--test-fraction", type=float, default=None, metavar="F",
                       help="fraction of episodes in the test split, chosen from a hash of the episode id (default 0.1)")
    split.add_argument("--test-episodes", nargs="+", default=None, metavar="NAME_OR_PATTERN",
                       help="exactly these episodes are the test split: ids or shell patterns, e.g. 'day3_*' ep_0007")
    split.add_argument("--split-file", default=None, metavar="FILE",
                       help="the test episodes from a file: YAML/JSON {test: [names or patterns]} or one per line")
    p.add_argument("--on-bad-frame", choices=BAD_FRAME_POLICIES, default="fail",
                   help="a recording with bad frames (truncated, undecodable, refused encoding): fail it, naming "
                        "every bad frame (default), or skip them as the live nodes do, recorded in the episode")
    p.add_argument("--ramp-frames", type=int, default=5, metavar="N", help="discrete-skill target ramp (default 5)")
    p.add_argument("--conditional-targets", choices=("terminal", "ramp"), default="terminal",
                   help="conditional skills' targets: the outcome at the terminal tick (default, the paper's "
                        "three-valued targets) or the discrete ramp to the outcome")
    p.add_argument("--slop-ms", type=float, default=DEFAULT_EXPORT_SYNC.max_interval_ns / 1e6, metavar="MS",
                   help="largest stamp spread of a synchronized set (default %(default)g, as skillformer-sync)")
    p.add_argument("--queue-size", type=int, default=DEFAULT_EXPORT_SYNC.queue_size, metavar="N",
                   help="synchronizer queue per stream (default %(default)d)")
    p.add_argument("--age-penalty", type=float, default=DEFAULT_EXPORT_SYNC.age_penalty, metavar="P",
                   help="ApproximateTime age penalty (default %(default)g)")
    p.add_argument("--sync-policy", choices=SYNC_POLICIES, default=DEFAULT_EXPORT_SYNC.policy,
                   help="approximate (ApproximateTime, default) or latest (sets in the recording's arrival "
                        "order, as the nodes' sync_policy: latest forms them)")
    p.add_argument("--tick-rate-hz", type=float, default=None, metavar="HZ",
                   help="resample the synchronized sets to this tick rate, as skillformer-infer does for a model "
                        "trained at it (default: every set is one tick)")
    add_input_options(p)
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--json", action="store_true", help="print the report as JSON on stdout")
    p.set_defaults(run=run)
    return p


def config_from_args(args: argparse.Namespace) -> ExportConfig:
    """The validated export settings the flags describe (ConfigError/SyncError naming the bad one)."""
    return ExportConfig(
        **input_options(args),
        tick_rate_hz=getattr(args, "tick_rate_hz", None),
        rgb_size=args.rgb_size,
        tactile_size=args.tactile_size,
        ramp_frames=args.ramp_frames,
        conditional_targets=args.conditional_targets,
        sync=SyncConfig(
            queue_size=args.queue_size,
            max_interval_ns=None if args.slop_ms is None else int(round(args.slop_ms * 1e6)),
            age_penalty=args.age_penalty,
            policy=args.sync_policy,
        ),
        test_fraction=0.1 if args.test_fraction is None else args.test_fraction,
        on_bad_frame=getattr(args, "on_bad_frame", "fail"),
    )


def split_from_args(args: argparse.Namespace, root: Path | None = None) -> SplitRule | None:
    """The split the flags ask for; None when they ask for none. With none and ``root`` an existing export,
    the split recorded in its index (so adding recordings keeps the held-out episodes). ConfigError for
    more than one way of choosing, DatasetError for a bad split file, names or index."""
    chosen = [flag for flag, value in (("--test-fraction", args.test_fraction), ("--test-episodes", args.test_episodes),
                                       ("--split-file", args.split_file)) if value is not None]
    if len(chosen) > 1:
        raise ConfigError(f"{' and '.join(chosen)} exclude each other: give one way to choose the test episodes")
    if args.test_episodes is not None:
        return SplitRule(test_episodes=tuple(args.test_episodes))
    if args.split_file is not None:
        return load_split_file(args.split_file)
    if args.test_fraction is not None:
        return SplitRule(args.test_fraction)
    if root is not None and (root / INDEX_FILENAME).is_file():
        return split_rule_of(read_index(root), str(root / INDEX_FILENAME))
    return None


def run(args: argparse.Namespace) -> int:
    config = config_from_args(args)
    split = split_from_args(args, Path(args.out))
    report = export_bags(args.bags, args.out, workers=args.workers, task=args.task, config=config,
                         progress=not args.no_progress and not args.json, split=split,
                         decode_threads=args.decode_threads)
    index = read_index(report.root)
    counts = {name: sum(e["split"] == name for e in index["episodes"]) for name in ("train", "test")}
    rule = split_rule_of(index)
    summary = {
        "root": str(report.root),
        "exported": len(report.exported),
        "skipped": len(report.skipped),
        "ticks": sum(r["num_ticks"] for r in report.exported),
        "recording_s": report.recording_s,
        "seconds": report.seconds,
        "x_realtime": report.realtime_factor,
        "split": {**counts, "rule": rule.to_dict()},
        "bad_frames": sum(len(r["bad_frames"]) for r in report.exported),
        "episodes": report.exported,
    }
    if args.json:
        print(json.dumps(summary, indent=1))
    else:
        for row in report.exported:
            if row["bad_frames"]:
                listed = "; ".join(f"{b['topic']} message {b['index']}: {b['reason']}" for b in row["bad_frames"])
                print(f"{row['episode']}: skipped {len(row['bad_frames'])} bad frame(s): {listed}", file=sys.stderr)
        print(
            f"exported {summary['exported']} episode(s) ({summary['ticks']} ticks, {report.recording_s:.1f} s of "
            f"recording in {report.seconds:.1f} s, {report.realtime_factor:.1f}x real time), "
            f"skipped {summary['skipped']} already complete -> {report.root}",
            file=sys.stderr,
        )
        print(f"split: {counts['train']} train, {counts['test']} test episode(s) by {rule.describe()}", file=sys.stderr)
        for name, count in counts.items():
            if count == 0 and index["episodes"]:
                print(f"note: the {name!r} split is empty; choose the held-out episodes with --test-episodes "
                      "NAME_OR_PATTERN or --split-file FILE (re-running the export only rewrites index.json)",
                      file=sys.stderr)
    return 0
