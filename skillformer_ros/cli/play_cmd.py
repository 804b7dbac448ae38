"""``skillformer-bag play``: publish a recording on its topics with the original timing (like ``ros2 bag play``).

::

    skillformer-bag play bags/lamp_replacement_0000 --rate 2 --loop \\
        --remap /camera/camera/color/image_raw:=/my/cam --wait-for-subscribers 1

Messages are published serialized, in log-time order, each at ``start + (log_time - first) / rate``.
Ctrl-C (or SIGTERM) stops after the current message; the report (counts, passes, publish lateness
p50/p99) goes to stderr, or to stdout as one JSON line with ``--json``.
"""

from __future__ import annotations

import argparse
import json
import sys
from typing import Any

from skillformer_core.recordings.playback import DEFAULT_CLOCK_HZ, QOS_RELIABILITIES, PlaybackOptions

from .stop_signals import stop_on_signals

__all__ = ["add_parser", "run", "options_from_args", "play_args"]


def add_parser(subparsers: Any) -> argparse.ArgumentParser:
    p = subparsers.add_parser(
        "play",
        help="publish a recording on its topics with the original timing",
        description=__doc__.splitlines()[0].replace("``", ""),
    )
    p.add_argument("bag", help="rosbag2 directory (MCAP or sqlite3)")
    p.add_argument("--rate", type=float, default=1.0, help="speed factor (2 = twice as fast; default 1)")
    p.add_argument("--loop", action="store_true", help="replay the range until stopped")
    p.add_argument("--start-offset", type=float, default=0.0, metavar="S",
                   help="skip the first S seconds of the recording")
    p.add_argument("--topics", nargs="+", default=[], metavar="TOPIC", help="play only these topics")
    p.add_argument("--remap", nargs="+", action="extend", default=[], metavar="FROM:=TO",
                   help="publish topic FROM under the name TO (repeatable)")
    p.add_argument("--qos-reliability", choices=QOS_RELIABILITIES, default=None,
                   help="publisher reliability for all topics (default: as recorded, else reliable)")
    p.add_argument("--qos-depth", type=int, default=10, metavar="N", help="publisher history depth (default 10)")
    p.add_argument("--clock", nargs="?", type=float, const=DEFAULT_CLOCK_HZ, default=0.0, metavar="HZ",
                   help=f"publish the recording time on /clock (default {DEFAULT_CLOCK_HZ:g} Hz when given)")
    p.add_argument("--delay", type=float, default=0.0, metavar="S", help="wait S seconds before the first message")
    p.add_argument("--wait-for-subscribers", type=int, default=0, metavar="N",
                   help="first wait until every played topic has N subscribers")
    p.add_argument("--wait-for-topic", action="append", default=[], metavar="TOPIC[:N]", dest="wait_for_topics",
                   help="first wait until TOPIC (any topic, e.g. /skillformer/synced_observation) has N "
                        "subscribers (default 1; repeatable)")
    p.add_argument("--wait-timeout", type=float, default=10.0, metavar="S",
                   help="give up waiting for subscribers after S seconds (default 10)")
    p.add_argument("--flush-timeout", type=float, default=1.0, metavar="S",
                   help="after the last message, wait up to S seconds for reliable subscribers to "
                        "acknowledge it (default 1)")
    p.add_argument("--loop-gap", type=float, default=None, metavar="S",
                   help="pause between loops in recording seconds (default: the mean message interval)")
    p.add_argument("--json", action="store_true", help="print the report as one JSON line on stdout")
    p.set_defaults(run=run)
    return p


def options_from_args(args: argparse.Namespace) -> PlaybackOptions:
    """The validated options the flags describe (ConfigError naming the bad one)."""
    return PlaybackOptions(
        rate=args.rate,
        loop=args.loop,
        start_offset_s=args.start_offset,
        topics=tuple(args.topics),
        remap=tuple(args.remap),
        qos_reliability=args.qos_reliability,
        qos_depth=args.qos_depth,
        clock_hz=args.clock,
        delay_s=args.delay,
        wait_for_subscribers=args.wait_for_subscribers,
        wait_for_topics=tuple(args.wait_for_topics),
        wait_timeout_s=args.wait_timeout,
        flush_timeout_s=args.flush_timeout,
        loop_gap_s=args.loop_gap,
    )


def play_args(options: PlaybackOptions) -> list[str]:
    """Flags that reproduce ``options`` (the inverse of :func:`options_from_args`), for launch files."""
    defaults = PlaybackOptions()
    out: list[str] = []
    if options.rate != defaults.rate:
        out += ["--rate", repr(options.rate)]
    if options.loop:
        out.append("--loop")
    if options.start_offset_s != defaults.start_offset_s:
        out += ["--start-offset", repr(options.start_offset_s)]
    if options.topics:
        out += ["--topics", *options.topics]
    if options.remap:
        out += ["--remap", *(f"{source}:={target}" for source, target in options.remap)]
    if options.qos_reliability is not None:
        out += ["--qos-reliability", options.qos_reliability]
    if options.qos_depth != defaults.qos_depth:
        out += ["--qos-depth", str(options.qos_depth)]
    if options.clock_hz > 0:
        out += ["--clock", repr(options.clock_hz)]
    if options.delay_s != defaults.delay_s:
        out += ["--delay", repr(options.delay_s)]
    if options.wait_for_subscribers != defaults.wait_for_subscribers:
        out += ["--wait-for-subscribers", str(options.wait_for_subscribers)]
    for topic, count in options.wait_for_topics:
        out += ["--wait-for-topic", f"{topic}:{count}"]
    if options.wait_timeout_s != defaults.wait_timeout_s:
        out += ["--wait-timeout", repr(options.wait_timeout_s)]
    if options.flush_timeout_s != defaults.flush_timeout_s:
        out += ["--flush-timeout", repr(options.flush_timeout_s)]
    if options.loop_gap_s is not None:
        out += ["--loop-gap", repr(options.loop_gap_s)]
    return out


def run(args: argparse.Namespace) -> int:
    options = options_from_args(args)
    # rclpy is imported here, not at module level: `skillformer-bag info` etc. must not need it.
    import rclpy
    from rclpy.context import Context
    from rclpy.signals import SignalHandlerOptions

    from ..player import BagPlayer

    # A context of its own: `run` also works inside a process that already uses rclpy (tests, tools).
    context = Context()
    player: BagPlayer | None = None
    stop_signals: list[int] = []

    def on_signal(signum: int) -> None:
        stop_signals.append(signum)
        if player is not None:
            player.stop()

    # The handlers cover set-up and tear-down too: a signal at any point stops, never aborts half-way.
    with stop_on_signals(on_signal):
        rclpy.init(context=context, signal_handler_options=SignalHandlerOptions.NO)
        try:
            player = BagPlayer(context, args.bag, options)
            topics = ", ".join(f"{s} -> {t}" if s != t else s for s, t in player.output_topics.items())
            print(f"playing {args.bag} at rate {options.rate:g}{' (loop)' if options.loop else ''}: {topics}",
                  file=sys.stderr, flush=True)
            if stop_signals:
                player.stop()
            player.start()
            report = None
            while report is None:  # short joins keep the main thread responsive to signals
                report = player.wait(0.2)
        finally:
            if player is not None:
                player.close()
            context.try_shutdown()
    if args.json:
        print(json.dumps(report.to_dict()), flush=True)
    print(report.summary(), file=sys.stderr, flush=True)
    return 0
