"""``skillformer-bag export``: turn recordings into training episodes (synchronized, resized, with targets).

::

    skillformer-bag export bags/ --out data/lamp --workers 2 --rgb-size 64x48 --slop-ms 40

BAGS are bag directories or folders searched for them. Episodes already exported with the same
settings are skipped, so an interrupted export is resumed by running the same command again.
"""

from __future__ import annotations

import argparse
import json
import sys
from typing import Any

from skillformer_core.export import DEFAULT_EXPORT_SYNC, ExportConfig, export_bags
from skillformer_core.sync import SYNC_POLICIES, SyncConfig

from .inputs import add_input_options, input_options

__all__ = ["add_parser", "run", "config_from_args", "parse_size"]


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
    p.add_argument("--task", default=None, help="builtin task name (default: each bag's annotation)")
    p.add_argument("--rgb-size", type=parse_size, default=(64, 48), metavar="WxH", help="default 64x48")
    p.add_argument("--tactile-size", type=parse_size, default=(64, 48), metavar="WxH", help="default 64x48")
    p.add_argument("--test-fraction", type=float, default=0.1, metavar="F",
                   help="fraction of episodes in the test split, chosen from the episode id (default 0.1)")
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
        test_fraction=args.test_fraction,
    )


def run(args: argparse.Namespace) -> int:
    config = config_from_args(args)
    report = export_bags(args.bags, args.out, workers=args.workers, task=args.task, config=config,
                         progress=not args.no_progress and not args.json)
    summary = {
        "root": str(report.root),
        "exported": len(report.exported),
        "skipped": len(report.skipped),
        "ticks": sum(r["num_ticks"] for r in report.exported),
        "recording_s": report.recording_s,
        "seconds": report.seconds,
        "x_realtime": report.realtime_factor,
        "episodes": report.exported,
    }
    if args.json:
        print(json.dumps(summary, indent=1))
    else:
        print(
            f"exported {summary['exported']} episode(s) ({summary['ticks']} ticks, {report.recording_s:.1f} s of "
            f"recording in {report.seconds:.1f} s, {report.realtime_factor:.1f}x real time), "
            f"skipped {summary['skipped']} already complete -> {report.root}",
            file=sys.stderr,
        )
    return 0
