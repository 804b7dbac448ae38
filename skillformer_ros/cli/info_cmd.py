"""``skillformer-bag info``: what a recording holds (topics, types, counts, rates, duration, annotation).

::

    skillformer-bag info bags/lamp_replacement_0000 [--json]

Rates are measured from the log (receive) times and, for image topics, from the header stamps; zero,
frozen or out-of-order header stamps are named as such. The bag is scanned once; pixels are not decoded.
"""

from __future__ import annotations

import argparse
import json
from typing import Any

from skillformer_core.bagio import bag_info

__all__ = ["add_parser", "run", "format_info"]


def add_parser(subparsers: Any) -> argparse.ArgumentParser:
    p = subparsers.add_parser("info", help="summarise a recording", description=__doc__.splitlines()[0].replace("``", ""))
    p.add_argument("bag", help="rosbag2 directory (MCAP or sqlite3)")
    p.add_argument("--json", action="store_true", help="print the summary as JSON")
    p.set_defaults(run=run)
    return p


def _rate(value: float | None) -> str:
    return "-" if value is None else f"{value:.2f}"


def _size(num_bytes: int) -> str:
    size = float(num_bytes)
    for unit in ("B", "KiB", "MiB", "GiB"):
        if size < 1024 or unit == "GiB":
            return f"{size:.1f} {unit}" if unit != "B" else f"{int(size)} B"
        size /= 1024
    raise AssertionError("unreachable")


def format_info(info: dict[str, Any]) -> str:
    """The human-readable form of :func:`skillformer_core.bagio.bag_info`."""
    lines = [
        f"bag:       {info['path']}",
        f"storage:   {info['storage']}",
        f"size:      {_size(info['size_bytes'])}",
        f"duration:  {info['duration_s']:.3f} s",
        f"messages:  {info['message_count']}",
        "topics:",
    ]
    rows = [("topic", "type", "count", "Hz (log)", "Hz (stamp)")]
    for t in info["topics"]:
        stamp_rate = _rate(t.get("stamp_rate_hz")) if "stamp_rate_hz" in t else ""
        if t.get("stamp_fault"):  # no rate to give: say what the stamps are and what export does with them
            stamp_rate = f"{t['stamps']}: synchronized by log time (stamp source auto)"
        elif t.get("stamps", "ok") != "ok":
            stamp_rate += f" ({t['stamps']})"
        rows.append((t["name"], t["type"], str(t["count"]), _rate(t["rate_hz"]), stamp_rate))
    widths = [max(len(r[i]) for r in rows) for i in range(5)]
    for r in rows:
        lines.append("  " + "  ".join(cell.ljust(widths[i]) for i, cell in enumerate(r)).rstrip())
    ann = info.get("annotation")
    if ann is None:
        lines.append("annotation: none")
    elif "error" in ann:
        lines.append(f"annotation: invalid: {ann['error']}")
    else:
        lines.append(f"annotation: task {ann['task']}, episode {ann['episode']}, {len(ann['skills'])} skills")
        width = max((len(s["skill"]) for s in ann["skills"]), default=0)
        for s in ann["skills"]:
            outcome = "success" if s["outcome"] == 1 else "failure"
            lines.append(f"  {s['skill'].ljust(width)}  {s['progress_type']:<11}  {s['duration_s']:7.3f} s  {outcome}")
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    info = bag_info(args.bag)
    print(json.dumps(info, indent=1) if args.json else format_info(info))
    return 0
