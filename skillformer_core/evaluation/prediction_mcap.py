"""An evaluated episode's per-tick outputs as an MCAP file: what the robot would have published.

``skillformer-bag eval --mcap`` writes, for each scored episode, one ``skillformer_msgs/SkillProgress``
per tick on ``/skill_progress`` and one ``skillformer_msgs/SkillEvent`` per detected event on
``/skill_events`` -- the topics, types and field values of skillformer-infer -- into an MCAP file
(ROS 2 profile, CDR messages, the ``ros2msg`` schemas embedded), so any MCAP reader or viewer decodes
it with no ROS install and a lab can open the recording and the predictions side by side and scrub
through both.

Stamps are on the sensor clock: a progress message's header stamp and log time are its tick stamp (the
newest member of the synchronized set); an event's header stamp is the end of the window it retained
(as the node stamps it) and its log time the stamp of the tick that detected it. Fields the offline
run has no value for are what the node would send without them: ``latency_ms`` is the measured compute
time of the offline tick, ``sync_spread_ms`` the set's stamp spread from the export, ``frame_id`` empty.
The serializer is the rosbags typestore (:func:`~skillformer_core.bag.make_typestore`) with the
project's message definitions, so what is written is exactly what the generated ROS code would send.
"""

from __future__ import annotations

import io
from functools import lru_cache
from pathlib import Path
from typing import Any

import numpy as np

from ..bag import load_msg_definitions, make_typestore, project_msg_dir
from ..errors import DatasetError
from ..fsutil import atomic_write_bytes
from ..estimator.messages import event_fields, progress_fields
from ..estimator.online import EpisodeRun
from ..tasks import TaskSpec

__all__ = ["PROGRESS_TOPIC", "EVENTS_TOPIC", "PROGRESS_TYPE", "EVENT_TYPE", "write_prediction_mcap"]

PROGRESS_TOPIC = "/skill_progress"
EVENTS_TOPIC = "/skill_events"
PROGRESS_TYPE = "skillformer_msgs/msg/SkillProgress"
EVENT_TYPE = "skillformer_msgs/msg/SkillEvent"
_NS_PER_S = 1_000_000_000


@lru_cache(maxsize=1)
def _store() -> Any:
    return make_typestore(load_msg_definitions(project_msg_dir(), "skillformer_msgs"))


def _time(store: Any, stamp_ns: int) -> Any:
    sec, nanosec = divmod(int(stamp_ns), _NS_PER_S)
    return store.types["builtin_interfaces/msg/Time"](sec=sec, nanosec=nanosec)


def _message(store: Any, msgtype: str, fields: dict[str, Any]) -> Any:
    """A rosbags message of ``msgtype`` from a :mod:`skillformer_core.estimator.messages` mapping."""
    values = dict(fields)
    header = store.types["std_msgs/msg/Header"](stamp=_time(store, values.pop("header_stamp_ns")),
                                                frame_id=values.pop("header_frame_id"))
    for name in [n for n in values if n.endswith("_ns")]:
        values[name[:-3]] = _time(store, values.pop(name))
    for name, dtype in (("progress", np.float32), ("progress_types", np.uint8), ("event_thresholds", np.float32)):
        if name in values:
            values[name] = np.asarray(values[name], dtype=dtype)
    return store.types[msgtype](header=header, **values)


def write_prediction_mcap(path: str | Path, run: EpisodeRun, task: TaskSpec, stamps_ns: np.ndarray | None = None,
                          memory_capacity: int = 0, active_source: str = "tracker") -> Path:
    """Write ``run`` (one evaluated episode) to the MCAP file ``path`` atomically; returns the path.

    ``stamps_ns (T, 3)``: the member stamps of the episode's sets (for ``sync_spread_ms``; zeros when
    not given). ``active_source``: "tracker" (the model's own events) or "oracle" / "planner" (the active
    skill came from outside, sent as ``ACTIVE_FROM_PLANNER``).
    """
    from mcap.writer import CompressionType, Writer

    store = _store()
    ticks = run.num_ticks
    tick_stamps = np.asarray(run.tick_stamps_ns, dtype=np.int64)
    if tick_stamps.shape != (ticks,):
        raise DatasetError(f"{run.episode}: {tick_stamps.shape[0]} tick stamps for {ticks} ticks")
    spread_ms = np.zeros(ticks)
    if stamps_ns is not None:
        members = np.asarray(stamps_ns, dtype=np.int64)
        if members.shape != (ticks, 3):
            raise DatasetError(f"{run.episode}: member stamps of shape {members.shape}, expected ({ticks}, 3)")
        spread_ms = (members.max(axis=1) - members.min(axis=1)) / 1e6
    latency = np.asarray(run.latency_ms, dtype=np.float64)
    if latency.shape != (ticks,):
        latency = np.zeros(ticks)
    buffer = io.BytesIO()
    writer = Writer(buffer, compression=CompressionType.ZSTD)
    writer.start(profile="ros2", library="skillformer prediction_mcap")
    channels = {}
    for topic, msgtype in ((PROGRESS_TOPIC, PROGRESS_TYPE), (EVENTS_TOPIC, EVENT_TYPE)):
        schema = writer.register_schema(name=msgtype, encoding="ros2msg",
                                        data=store.generate_msgdef(msgtype, ros_version=2)[0].encode())
        channels[topic] = writer.register_channel(topic=topic, message_encoding="cdr", schema_id=schema)
    events = sorted(run.events, key=lambda e: e.tick)
    next_event = 0
    for t in range(ticks):
        msg = _message(store, PROGRESS_TYPE, progress_fields(
            task, t, int(tick_stamps[t]), run.progress[t], int(run.active[t]), active_source, int(run.memory_size[t]),
            memory_capacity, float(latency[t]), float(spread_ms[t])))
        stamp = int(tick_stamps[t])
        writer.add_message(channels[PROGRESS_TOPIC], log_time=stamp, publish_time=stamp, sequence=t,
                           data=store.serialize_cdr(msg, PROGRESS_TYPE))
        while next_event < len(events) and events[next_event].tick == t:
            event = events[next_event]
            writer.add_message(channels[EVENTS_TOPIC], log_time=int(event.stamp_ns), publish_time=int(event.stamp_ns),
                               sequence=next_event, data=store.serialize_cdr(_message(store, EVENT_TYPE, event_fields(task, event)), EVENT_TYPE))
            next_event += 1
    writer.finish()
    return atomic_write_bytes(path, buffer.getvalue())
