"""Finding bags on disk and summarising one: topics, counts, rates, stamp quality, annotation."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any, Iterable

from ..errors import BagError
from .cdr import IMAGE_TYPES, NS_PER_S, header_stamp
from .reader import BagReader

__all__ = ["is_bag_dir", "bag_duration_s", "find_bags", "bag_info"]


def is_bag_dir(path: str | Path) -> bool:
    """True for a rosbag2 directory (one holding ``metadata.yaml``)."""
    return (Path(path) / "metadata.yaml").is_file()


def bag_duration_s(path: str | Path) -> float:
    """Recorded duration from ``metadata.yaml`` alone (no storage file is opened)."""
    import yaml

    meta_path = Path(path) / "metadata.yaml"
    try:
        meta = yaml.safe_load(meta_path.read_text())
        return int(meta["rosbag2_bagfile_information"]["duration"]["nanoseconds"]) / NS_PER_S
    except (OSError, yaml.YAMLError, KeyError, TypeError, ValueError) as exc:
        raise BagError(f"Could not read the duration from {meta_path}: {exc}") from exc


def find_bags(paths: Iterable[str | Path]) -> list[Path]:
    """Bag directories among ``paths``: each path is a bag, or a folder searched recursively for bags.

    Hidden directories (``.name``, e.g. a writer's temporary directory) are skipped; symbolic links to
    bags or to folders of bags are followed (a folder of links is a common way to pick recordings), each
    real directory once, so a link cycle ends; the result is sorted within each given folder and free of
    duplicates (the same bag reached twice is listed once).
    """
    found: list[Path] = []
    seen: set[Path] = set()
    for raw in paths:
        path = Path(raw)
        if not path.exists():
            raise BagError(f"{path} does not exist" + (" (a broken symbolic link)" if path.is_symlink() else ""))
        if is_bag_dir(path):
            candidates = [path]
        elif path.is_dir():
            candidates = []
            visited: set[str] = set()
            for root, dirs, _files in os.walk(path, followlinks=True):
                real = os.path.realpath(root)
                if real in visited:  # a link back up the tree, or two links to one folder
                    dirs[:] = []
                    continue
                visited.add(real)
                dirs[:] = sorted(d for d in dirs if not d.startswith("."))
                here = Path(root)
                if here != path and is_bag_dir(here):
                    candidates.append(here)
                    dirs[:] = []  # a bag does not contain bags
            if not candidates:
                raise BagError(f"{path} is neither a rosbag2 directory nor contains one")
        else:
            raise BagError(f"{path} is not a rosbag2 directory (no metadata.yaml)")
        for bag in sorted(candidates):
            key = bag.resolve()
            if key not in seen:
                seen.add(key)
                found.append(bag)
    return found


def _rate_hz(times: list[int]) -> float | None:
    if len(times) < 2 or times[-1] <= times[0]:
        return None
    return (len(times) - 1) / ((times[-1] - times[0]) / NS_PER_S)


def _annotation_summary(path: Path) -> dict[str, Any] | None:
    from ..annotations import ANNOTATION_FILENAME, load_annotation
    from ..errors import AnnotationError

    if not (path / ANNOTATION_FILENAME).is_file():
        return None
    try:
        ann = load_annotation(path)
    except AnnotationError as exc:
        return {"error": str(exc)}
    return {
        "task": ann.task,
        "episode": ann.episode,
        "skills": [
            {
                "skill": s.skill,
                "progress_type": s.progress_type.value,
                "start_ns": s.start_ns,
                "end_ns": s.end_ns,
                "duration_s": (s.end_ns - s.start_ns) / NS_PER_S,
                "outcome": s.outcome,
            }
            for s in ann.skills
        ],
    }


def bag_info(path: str | Path) -> dict[str, Any]:
    """Summary of a bag: storage, size, duration, and per topic type, count and rates.

    Rates are measured over the log times (receive rate) and, for image topics, over the header stamps
    (capture rate), whose quality is named (``stamps``: zero, frozen, out of order, or ok; a stream with
    zero or frozen stamps has no stamp rate and is synchronized by log time under stamp source ``auto``);
    this scans the bag once without decoding pixels. ``annotation`` summarises
    ``annotations.json`` when present (or holds ``{"error": ...}`` if it is invalid).
    """
    path = Path(path)
    with BagReader(path) as bag:
        topics = bag.topics
        log_times: dict[str, list[int]] = {t: [] for t in topics}
        stamps: dict[str, list[int]] = {t: [] for t in topics if topics[t] in IMAGE_TYPES}
        index = dict.fromkeys(topics, 0)
        for topic, _msgtype, log_time_ns, data in bag.messages():
            log_times[topic].append(log_time_ns)
            if topic in stamps:
                stamps[topic].append(header_stamp(data, f"{path}: topic {topic} message {index[topic]}"))
            index[topic] += 1
        storage, start_ns, end_ns = bag.storage, bag.start_ns, bag.end_ns
        count = bag.message_count
    size = sum(f.stat().st_size for f in path.rglob("*") if f.is_file())
    topic_rows = []
    for topic in sorted(topics):
        row: dict[str, Any] = {
            "name": topic,
            "type": topics[topic],
            "count": len(log_times[topic]),
            "rate_hz": _rate_hz(log_times[topic]),
        }
        if topic in stamps:
            from ..stamps import stamp_quality

            ordered = stamps[topic]
            quality = stamp_quality(ordered)
            # Zero or frozen stamps have no rate: say what they are instead of a number from one interval.
            row["stamp_rate_hz"] = None if quality.fault is not None else _rate_hz(sorted(ordered))
            row["stamps_monotonic"] = all(b > a for a, b in zip(ordered, ordered[1:]))
            row["stamps"] = quality.label  # "ok", "zero stamps (all 0 ...)", "frozen stamps (...)", "out of order (...)"
            row["stamp_fault"] = None if quality.fault is None else quality.fault.value
            row["stamp_range_ns"] = [min(ordered), max(ordered)] if ordered else None
        topic_rows.append(row)
    return {
        "path": str(path),
        "storage": storage,
        "size_bytes": size,
        "message_count": count,
        "start_ns": start_ns if count else None,
        "end_ns": end_ns if count else None,
        "duration_s": (end_ns - start_ns) / NS_PER_S if count else 0.0,
        "topics": topic_rows,
        "annotation": _annotation_summary(path),
    }
