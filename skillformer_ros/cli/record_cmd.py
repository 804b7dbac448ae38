"""``skillformer-bag record``: record live topics into a rosbag2 directory (like ``ros2 bag record``).

::

    skillformer-bag record /camera/camera/color/image_raw /gsmini_left/image_raw /gsmini_right/image_raw \\
        /skill_progress /skill_events -o bags/session_001
    skillformer-bag record --all -o bags/everything --storage sqlite3

Each topic is subscribed once it has a publisher (its type comes from the graph; topics that appear
later are picked up). Ctrl-C or SIGTERM ends the recording: messages already received are all
written, and the bag appears at ``-o`` only once it is complete. An existing ``-o`` is refused unless
``--overwrite``.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from skillformer_core.errors import BagError, ConfigError

from .stop_signals import stop_on_signals

__all__ = ["add_parser", "run", "options_from_args"]


#: same as skillformer_ros.recorder.STORAGES, which is not imported here (it needs rclpy)
_STORAGES = ("mcap", "sqlite3")


def add_parser(subparsers: Any) -> argparse.ArgumentParser:
    p = subparsers.add_parser(
        "record",
        help="record live topics into a rosbag2 directory",
        description=__doc__.splitlines()[0].replace("``", ""),
    )
    p.add_argument("topics", nargs="*", metavar="TOPIC", help="topics to record")
    p.add_argument("-o", "--output", required=True, type=Path, help="output bag directory (must not exist)")
    p.add_argument("--all", action="store_true",
                   help="record every published topic (except /rosout and /parameter_events)")
    p.add_argument("--exclude", nargs="+", default=[], metavar="TOPIC", help="with --all: also leave these out")
    p.add_argument("--storage", choices=_STORAGES, default="mcap", help="storage format (default mcap)")
    p.add_argument("--overwrite", action="store_true",
                   help="replace an existing output bag once the new one is complete")
    p.add_argument("--qos-depth", type=int, default=100, metavar="N", help="subscription history depth (default 100)")
    p.add_argument("--msg-dir", action="append", default=[], metavar="PACKAGE=DIR",
                   help="definitions of another custom interface package (.msg files) for the bag (repeatable)")
    p.add_argument("--max-pending-mb", type=int, default=1024, metavar="MB",
                   help="writer queue bound; messages beyond it are dropped and counted (default 1024)")
    p.add_argument("--json", action="store_true", help="print the report as one JSON line on stdout")
    p.set_defaults(run=run)
    return p


def _msg_dirs(entries: list[str]) -> tuple[tuple[str, str], ...]:
    out = []
    for entry in entries:
        package, sep, directory = entry.partition("=")
        if not sep or not package or not directory:
            raise ConfigError(f"--msg-dir must look like PACKAGE=DIR, got {entry!r}")
        out.append((package, directory))
    return tuple(out)


def options_from_args(args: argparse.Namespace) -> Any:
    """The validated :class:`~skillformer_ros.recorder.RecorderOptions` the flags describe (ConfigError
    naming the bad one)."""
    from ..recorder import ROS_INTERNAL_TOPICS, RecorderOptions

    if args.exclude and not args.all:
        raise ConfigError("--exclude only applies with --all")
    return RecorderOptions(
        topics=tuple(args.topics),
        all_topics=args.all,
        exclude=ROS_INTERNAL_TOPICS + tuple(args.exclude),
        storage=args.storage,
        overwrite=args.overwrite,
        qos_depth=args.qos_depth,
        max_pending_bytes=args.max_pending_mb << 20,
        msg_dirs=_msg_dirs(args.msg_dir),
    )


def run(args: argparse.Namespace) -> int:
    options = options_from_args(args)
    if args.output.exists() and not args.overwrite:  # before starting ROS: fail fast, touch nothing
        raise BagError(f"{args.output} exists already (pass --overwrite to replace it)")
    import rclpy
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node
    from rclpy.signals import SignalHandlerOptions

    from ..recorder import BagRecorder

    def say(text: str) -> None:
        print(text, file=sys.stderr, flush=True)

    # A context of its own: `run` also works inside a process that already uses rclpy (tests, tools).
    context = Context()
    node = recorder = None
    stop_requested: list[int] = []
    finishing = False
    # The handlers cover set-up and tear-down too: a signal at any point ends the recording in order.
    with stop_on_signals(stop_requested.append):
        rclpy.init(context=context, signal_handler_options=SignalHandlerOptions.NO)
        try:
            # No /rosout, no parameter services: the recorder should not add traffic to what it records.
            node = Node("skillformer_bag_recorder", context=context, enable_rosout=False,
                        start_parameter_services=False)
            executor = SingleThreadedExecutor(context=context)
            executor.add_node(node)
            recorder = BagRecorder(node, args.output, options, log=say)
            say(f"recording to {args.output} ({options.storage}); Ctrl-C to stop")
            while not stop_requested:
                executor.spin_once(timeout_sec=0.1)
            recorder.drain(executor)
            finishing = True
            report = recorder.stop()
        except BaseException:
            if recorder is not None and not finishing:
                # An error (not a stop signal) ended the run: keep what was received if at all possible.
                try:
                    report = recorder.stop()
                    say(f"recording ended by an error; kept: {report.summary()}")
                except Exception as exc:
                    say(f"could not finish {args.output}: {exc}")
            raise
        finally:
            if node is not None:
                node.destroy_node()
            context.try_shutdown()
    if args.json:
        print(json.dumps(report.to_dict()), flush=True)
    say(report.summary())
    return 0
