"""``skillformer-planner-example``: a minimal task planner's view of SkillFormer's outputs.

Subscribes to ``skillformer_msgs/SkillProgress`` (one per model tick) and ``SkillEvent`` (one per
detected skill completion) and prints a compact live line per tick and one line per event::

    tick    42  reach bulb     +0.87 [3.1 ms] |>reach bulb     ███████  +0.87 | grasp bulb     ▏    ...
    EVENT tick 57: reach bulb success  p=+0.96 (|p| >= 0.95) -> grasp bulb  (memory 1)

(``>`` marks the active skill; the bar shows ``|progress|``, the number keeps its sign, which is
negative for a conditional skill heading for failure.)

With ``--json`` it prints one JSON object per message instead (``{"type": "progress", ...}`` /
``{"type": "event", ...}``), for scripts and tests. It exits after ``--count`` progress messages or
after ``--timeout`` seconds; the exit status is 0 when anything was received, 1 otherwise.

This is the place to start from when wiring SkillFormer into a planner: the two callbacks turn the
messages into plain dicts (:func:`progress_to_dict`, :func:`event_to_dict`); everything else is
presentation.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from typing import Any, Sequence

__all__ = ["progress_to_dict", "event_to_dict", "progress_bar", "format_progress", "format_event", "main"]

_NS_PER_S = 1_000_000_000
_BLOCKS = " ▏▎▍▌▋▊▉█"  # eighths of a character cell


def _stamp_ns(stamp: Any) -> int:
    return int(stamp.sec) * _NS_PER_S + int(stamp.nanosec)


def progress_to_dict(msg: Any) -> dict[str, Any]:
    """The fields of a ``SkillProgress`` a planner uses, as plain Python values."""
    return {
        "type": "progress",
        "stamp_ns": _stamp_ns(msg.header.stamp),
        "task": msg.task,
        "tick": int(msg.tick),
        "active_skill": msg.active_skill,
        "active_skill_index": int(msg.active_skill_index),
        "active_source": "planner" if msg.active_source == msg.ACTIVE_FROM_PLANNER else "tracker",
        "skills": list(msg.skill_names),
        "progress": [round(float(p), 6) for p in msg.progress],
        "event_thresholds": [round(float(t), 6) for t in msg.event_thresholds],
        "memory_size": int(msg.memory_size),
        "memory_capacity": int(msg.memory_capacity),
        "latency_ms": round(float(msg.latency_ms), 3),
        "sync_spread_ms": round(float(msg.sync_spread_ms), 3),
    }


def event_to_dict(msg: Any) -> dict[str, Any]:
    """The fields of a ``SkillEvent`` as plain Python values."""
    return {
        "type": "event",
        "stamp_ns": _stamp_ns(msg.header.stamp),
        "task": msg.task,
        "tick": int(msg.tick),
        "skill": msg.skill,
        "skill_index": int(msg.skill_index),
        "outcome": "success" if msg.outcome > 0 else "failure",
        "progress": round(float(msg.progress), 6),
        "threshold": round(float(msg.threshold), 6),
        "window_start_ns": _stamp_ns(msg.window_start),
        "window_end_ns": _stamp_ns(msg.window_end),
        "memory_slot": int(msg.memory_slot),
        "memory_size": int(msg.memory_size),
        "next_skill": msg.next_skill,
        "trigger": msg.trigger or "threshold",
    }


def progress_bar(value: float, width: int = 10) -> str:
    """``|value|`` (clipped to [0, 1]) as a bar of ``width`` cells with eighth-cell resolution."""
    eighths = round(min(1.0, max(0.0, abs(value))) * width * 8)
    full, part = divmod(eighths, 8)
    bar = "█" * full + (_BLOCKS[part] if part else "")
    return bar.ljust(width)


def _short(name: str, width: int) -> str:
    return name if len(name) <= width else name[: width - 1] + "…"


def format_progress(d: dict[str, Any], name_width: int = 14, bar_width: int = 8) -> str:
    """One compact line per tick: the active skill and its progress, then a bar per skill."""
    active = d["active_skill"] or "(done)"
    idx = d["active_skill_index"]
    active_p = f"{d['progress'][idx]:+.2f}" if 0 <= idx < len(d["progress"]) else "  -  "
    cells = []
    for i, (name, p) in enumerate(zip(d["skills"], d["progress"])):
        mark = ">" if i == idx else " "
        cells.append(f"{mark}{_short(name, name_width):<{name_width}} {progress_bar(p, bar_width)} {p:+.2f}")
    return (f"tick {d['tick']:5d}  {_short(active, name_width):<{name_width}} {active_p} "
            f"[{d['latency_ms']:.1f} ms] |" + " |".join(cells))


def format_event(d: dict[str, Any]) -> str:
    nxt = d["next_skill"] or "(task complete)"
    trigger = d.get("trigger", "threshold")
    why = {"threshold": f"(|p| >= {d['threshold']:.2f})", "successor": f"(recovered: {nxt} under way)",
           "plateau": "(recovered: progress stalled)",
           "revision": "(revised: the outcome read the other way)"}.get(trigger, f"(trigger {trigger})")
    return (f"EVENT tick {d['tick']}: {d['skill']} {d['outcome']}  p={d['progress']:+.2f} "
            f"{why} -> {nxt}  (memory {d['memory_size']})")


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="skillformer-planner-example",
                                description=__doc__.splitlines()[0].replace("``", ""))
    p.add_argument("--progress-topic", default="/skill_progress")
    p.add_argument("--events-topic", default="/skill_events")
    p.add_argument("--count", type=int, default=0, metavar="N", help="exit after N progress messages (0 = never)")
    p.add_argument("--timeout", type=float, default=0.0, metavar="S", help="exit after S seconds (0 = never)")
    p.add_argument("--json", action="store_true", help="print one JSON object per message")
    p.add_argument("--every", type=int, default=1, metavar="N",
                   help="print only every N-th progress message (events are always printed)")
    p.add_argument("--summary", default="", metavar="FILE",
                   help="at exit, write a JSON summary (counts, events, skills seen) to FILE")
    p.add_argument("--late-join", action="store_true",
                   help="also receive the events published before this node started (needs a transient-local "
                        "publisher, as skillformer-infer's; a volatile one, e.g. a bag without QoS, then "
                        "never matches)")
    return p


def main(argv: Sequence[str] | None = None) -> int:
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node
    from rclpy.qos import DurabilityPolicy
    from rclpy.utilities import remove_ros_args

    from skillformer_msgs.msg import SkillEvent, SkillProgress

    from .node_process import run_node
    from .qos import event_qos, progress_qos

    raw_args = list(sys.argv if argv is None else ["skillformer-planner-example", *argv])
    args = build_parser().parse_args(remove_ros_args(raw_args)[1:])
    if args.count < 0 or args.timeout < 0 or args.every < 1:
        print("skillformer-planner-example: --count and --timeout must be >= 0, --every >= 1", file=sys.stderr)
        return 2

    received = {"progress": 0, "event": 0}
    events: list[dict[str, Any]] = []
    skills_seen: list[str] = []

    def emit(d: dict[str, Any], text: str) -> None:
        print(json.dumps(d) if args.json else text, flush=True)

    def on_progress(msg: SkillProgress) -> None:
        d = progress_to_dict(msg)
        received["progress"] += 1
        if not skills_seen:
            skills_seen.extend(d["skills"])
        if (received["progress"] - 1) % args.every == 0:
            emit(d, format_progress(d))

    def on_event(msg: SkillEvent) -> None:
        d = event_to_dict(msg)
        received["event"] += 1
        events.append(d)
        emit(d, format_event(d))

    def listen(node: Node) -> None:
        # Reliable, like the inference node's publishers. Events are volatile by default: a volatile
        # subscription matches volatile and transient-local publishers alike, while a transient-local
        # one (--late-join, to get the events of the episode so far) matches only the latter.
        node.create_subscription(SkillProgress, args.progress_topic, on_progress, progress_qos())
        events_qos = event_qos()
        if not args.late_join:
            events_qos.durability = DurabilityPolicy.VOLATILE
        node.create_subscription(SkillEvent, args.events_topic, on_event, events_qos)
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        deadline = time.monotonic() + args.timeout if args.timeout > 0 else None
        while rclpy.ok():
            if args.count and received["progress"] >= args.count:
                break
            if deadline is not None and time.monotonic() >= deadline:
                break
            executor.spin_once(timeout_sec=0.05)

    run_node(raw_args, lambda: Node("skillformer_planner_example"), listen)
    if not args.json:
        print(f"received {received['progress']} progress and {received['event']} event messages", file=sys.stderr)
    if args.summary:
        summary = {"progress_messages": received["progress"], "event_messages": received["event"],
                   "skills": skills_seen, "events": events}
        with open(args.summary, "w") as fh:
            json.dump(summary, fh, indent=1)
    return 0 if received["progress"] + received["event"] else 1


if __name__ == "__main__":
    sys.exit(main())
