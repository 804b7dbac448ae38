"""A recording's summary (``skillformer-bag info``): storage, size, duration, per-topic counts, receive and
capture rates, the quality of each image topic's header stamps, and its annotation if any."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from ..bag import BagReader
from ..bag.cdr import IMAGE_TYPES, NS_PER_S, header_stamp
from ..errors import AnnotationError
from ..sync.stamps import stamp_quality
from .annotations import ANNOTATION_FILENAME, load_annotation

__all__ = ["bag_info"]


def _rate_hz(times: list[int]) -> float | None:
    if len(times) < 2 or times[-1] <= times[0]:
        return None
    return (len(times) - 1) / ((times[-1] - times[0]) / NS_PER_S)


def _annotation_summary(path: Path) -> dict[str, Any] | None:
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
