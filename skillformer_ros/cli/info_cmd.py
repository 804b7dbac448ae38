"""``skillformer-bag info``: what a recording holds (topics, types, counts, rates, duration, annotation).

::

    skillformer-bag info bags/lamp_replacement_0000 [--json]
    skillformer-bag info runs/ --task my_task.yaml      # every recording under runs/, checked against a task

Rates are measured from the log (receive) times and, for image topics, from the header stamps; zero,
frozen or out-of-order header stamps are named as such. The bag is scanned once; pixels are not decoded.

The annotation (``annotations.json``) is validated against its task exactly as ``export`` validates it
(skills of the task's vocabulary, progress types, end >= start, order, no overlap, outcomes): the task
is ``--task`` (a built-in name or a task YAML file), else the built-in task the annotation names. Every
problem is listed, and the exit status is 2 when any recording's annotation is invalid.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from skillformer_core.bag import find_bags, is_bag_dir
from skillformer_core.recordings.info import bag_info

__all__ = ["add_parser", "run", "format_info", "check_annotation", "interval_problems", "INTERVAL_TOLERANCE_S"]


def add_parser(subparsers: Any) -> argparse.ArgumentParser:
    p = subparsers.add_parser("info", help="summarise recordings and check their annotations",
                              description=__doc__.splitlines()[0].replace("``", ""))
    p.add_argument("bags", nargs="+", metavar="BAG", help="rosbag2 directories (MCAP or sqlite3), or folders of them")
    p.add_argument("--task", default=None, metavar="NAME_OR_YAML",
                   help="check annotations against this task: a built-in name or a task YAML file (default: the "
                        "built-in task each annotation names)")
    p.add_argument("--json", action="store_true", help="print the summary as JSON (a list for several bags)")
    p.set_defaults(run=run)
    return p


def check_annotation(info: dict[str, Any], bag: Path, task: Any) -> None:
    """Add ``problems`` (every inconsistency with the task, as export would refuse them) and ``valid`` to
    ``info["annotation"]``; ``task`` is a TaskSpec or None (the annotation's built-in task)."""
    from skillformer_core.recordings.annotations import annotation_problems, load_annotation
    from skillformer_core.tasks import builtin_task, builtin_task_names

    ann = info.get("annotation")
    if ann is None:
        return
    if "error" in ann:
        ann.update(problems=[ann["error"]], valid=False)
        return
    source = str(bag / "annotations.json")
    annotation = load_annotation(bag)
    if task is None and annotation.task not in builtin_task_names():
        ann.update(problems=[f"{source}: the annotation names task {annotation.task!r}, which is not a built-in task "
                             f"({', '.join(builtin_task_names())}); give its task YAML file with --task"], valid=False)
        return
    spec = task if task is not None else builtin_task(annotation.task)
    problems = annotation_problems(annotation, spec, source) + interval_problems(annotation, info, source)
    ann.update(checked_against=spec.name, problems=problems, valid=not problems)


#: How far an annotated interval may reach beyond the recording's image stamps (a skill that starts or
#: ends one frame outside is the annotator's rounding; seconds outside are another clock or a trimmed bag).
INTERVAL_TOLERANCE_S = 0.25


def interval_problems(annotation: Any, info: dict[str, Any], source: str) -> list[str]:
    """Every skill instance whose interval lies outside the image stamps of the recording (by more than
    :data:`INTERVAL_TOLERANCE_S`): targets would be derived from ticks the recording does not have."""
    ranges = [t["stamp_range_ns"] for t in info.get("topics", []) if t.get("stamp_range_ns") and not t.get("stamp_fault")]
    if not ranges:
        return []
    first, last = min(r[0] for r in ranges), max(r[1] for r in ranges)
    tolerance = int(INTERVAL_TOLERANCE_S * 1e9)
    problems = []
    for i, inst in enumerate(annotation.skills):
        before, after = first - inst.start_ns, inst.end_ns - last
        if before > tolerance or after > tolerance:
            side = (f"starts {before / 1e9:.2f} s before the first image stamp" if before > tolerance
                    else f"ends {after / 1e9:.2f} s after the last image stamp")
            problems.append(f"{source}: skills[{i}] ({inst.skill!r}): [{inst.start_ns}, {inst.end_ns}] {side} "
                            f"[{first}, {last}] (another clock than the sensor stamps, or a trimmed recording?)")
    return problems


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
    """The human-readable form of :func:`skillformer_core.recordings.info.bag_info`."""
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
        if ann.get("problems"):
            lines.append(f"annotation: invalid ({len(ann['problems'])} problem(s)):")
            lines += [f"  - {problem}" for problem in ann["problems"]]
        elif ann.get("valid"):
            lines.append(f"annotation: valid for task {ann['checked_against']}")
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    from skillformer_core.tasks import resolve_task

    task = resolve_task(args.task) if args.task is not None else None
    infos = []
    # A folder is searched for bags; anything else goes to the reader, whose error names what is wrong.
    bags = [bag for raw in args.bags for bag in (find_bags([raw]) if Path(raw).is_dir() and not is_bag_dir(raw)
                                                  else [Path(raw)])]
    for bag in bags:
        info = bag_info(bag)
        check_annotation(info, bag, task)
        infos.append(info)
    if args.json:
        print(json.dumps(infos[0] if len(infos) == 1 else infos, indent=1))
    else:
        print("\n\n".join(format_info(info) for info in infos))
    invalid = [info["path"] for info in infos if info.get("annotation") and not info["annotation"].get("valid", True)]
    if invalid:
        print(f"skillformer-bag info: error: invalid annotation in {len(invalid)} of {len(infos)} recording(s): "
              f"{', '.join(invalid)}", file=sys.stderr)
        return 2
    return 0
