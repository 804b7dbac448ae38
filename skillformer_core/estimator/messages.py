"""The fields of ``skillformer_msgs/SkillProgress`` and ``SkillEvent``, from the estimator's results.

One definition of what the messages say, without ROS: the live inference node fills its rclpy messages
from these mappings (:mod:`skillformer_ros.conversions`), and ``skillformer-bag eval --mcap``
(:mod:`skillformer_core.evaluation.prediction_mcap`) builds its rosbags messages from the same mappings, so a
recorded evaluation and a live run publish the same fields with the same meaning.

Each mapping has the message's field names (``msg_schemas/msg/SkillProgress.msg``, ``SkillEvent.msg``);
the header is given as ``header_stamp_ns`` / ``header_frame_id`` and time fields as integer nanoseconds
(``*_ns``), for the caller to turn into its own ``Time`` type.
"""

from __future__ import annotations

from typing import Any, Sequence

from ..tasks import ProgressType, TaskSpec

__all__ = ["PROGRESS_CODES", "ACTIVE_FROM_TRACKER", "ACTIVE_FROM_PLANNER", "progress_type_codes", "progress_fields",
           "event_fields"]

#: SkillProgress.PROGRESS_* per progress type.
PROGRESS_CODES = {ProgressType.CONTINUOUS: 0, ProgressType.DISCRETE: 1, ProgressType.CONDITIONAL: 2}
#: SkillProgress.ACTIVE_FROM_TRACKER / ACTIVE_FROM_PLANNER.
ACTIVE_FROM_TRACKER, ACTIVE_FROM_PLANNER = 0, 1


def progress_type_codes(task: TaskSpec) -> list[int]:
    """SkillProgress.PROGRESS_* code per skill of ``task``."""
    return [PROGRESS_CODES[s.progress_type] for s in task.skills]


def progress_fields(task: TaskSpec, tick: int, stamp_ns: int, progress: Sequence[float], active_skill_index: int,
                    active_source: str, memory_size: int, memory_capacity: int, latency_ms: float,
                    sync_spread_ms: float, frame_id: str = "") -> dict[str, Any]:
    """One tick's SkillProgress. ``active_source``: "tracker" (the model's own events) or anything else
    ("planner", or the annotation offline): the active skill came from outside."""
    index = int(active_skill_index)
    return {
        "header_stamp_ns": int(stamp_ns), "header_frame_id": frame_id,
        "task": task.name, "tick": int(tick), "skill_names": list(task.skill_names),
        "progress": [float(p) for p in progress], "progress_types": progress_type_codes(task),
        "event_thresholds": [float(t) for t in task.thresholds()],
        "active_skill": task.skill_names[index] if index >= 0 else "", "active_skill_index": index,
        "active_source": ACTIVE_FROM_TRACKER if active_source == "tracker" else ACTIVE_FROM_PLANNER,
        "memory_size": int(memory_size), "memory_capacity": int(memory_capacity),
        "latency_ms": float(latency_ms), "sync_spread_ms": float(sync_spread_ms),
    }


def event_fields(task: TaskSpec, event: Any) -> dict[str, Any]:
    """A retained event's SkillEvent (``event``: an :class:`~skillformer_core.estimator.online.EventRecord`). The
    header stamp is the end of the retained window (the event's tick when it has none)."""
    return {
        "header_stamp_ns": int(event.window_end_ns if event.window_end_ns is not None else event.stamp_ns),
        "header_frame_id": "",
        "task": task.name, "skill": event.skill, "skill_index": int(event.skill_index),
        "outcome": int(event.outcome), "progress": float(event.progress), "threshold": float(event.threshold),
        "tick": int(event.tick),
        "window_start_ns": 0 if event.window_start_ns is None else int(event.window_start_ns),
        "window_end_ns": 0 if event.window_end_ns is None else int(event.window_end_ns),
        "memory_slot": int(event.memory_slot or 0), "memory_size": int(event.memory_size),
        "next_skill": event.next_skill or "", "trigger": event.trigger,
    }
