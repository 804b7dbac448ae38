"""Record live ROS 2 topics into a rosbag2 directory (the engine of ``skillformer-bag record``).

Subscriptions take the serialized bytes (``raw=True``): nothing is decoded, so recording an image
costs one copy. The subscription callback only stamps the message and enqueues it; one writer thread
appends to the bag (:class:`skillformer_core.bag.BagWriter`), so a slow disk never stalls the
executor. The queue is bounded in bytes; a message that does not fit is dropped and counted, never
silently.

Topics are found from the ROS graph: every ``discovery_period_s`` the recorder looks for the wanted
topics that have a publisher, learns their type there, and subscribes with a QoS every current
publisher can match (best effort as soon as one offers best effort, transient local only when all
do). Topics that appear later are picked up the same way.

Stopping loses nothing that arrived: :meth:`BagRecorder.drain` spins until the middleware queues are
empty, then :meth:`BagRecorder.stop` flushes the writer queue and closes the bag, which
:class:`BagWriter` writes in a temporary directory and renames to the output path only when complete.
The bag carries the ``skillformer_msgs`` definitions (``msg_schemas/msg``), so rosbags' AnyReader and
the mcap + mcap_ros2 decoder read every topic without any registration.
"""

from __future__ import annotations

import math
import queue
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, NamedTuple, Sequence, Union

from rclpy.executors import Executor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from skillformer_core.bag import BagWriter, load_msg_definitions, project_msg_dir
from skillformer_core.errors import BagError, ConfigError
from skillformer_core.recordings.playback import check_topic_name

from .msg_types import message_class

__all__ = [
    "STORAGES",
    "ROS_INTERNAL_TOPICS",
    "RecorderOptions",
    "RecordReport",
    "subscription_qos",
    "BagRecorder",
]

STORAGES = ("mcap", "sqlite3")
#: Topics every node publishes; ``--all`` leaves them out (they are not sensor data).
ROS_INTERNAL_TOPICS = ("/rosout", "/parameter_events")
_MIB = 1 << 20


@dataclass(frozen=True)
class RecorderOptions:
    """What to record and how. ``topics`` or ``all_topics``, not both."""

    #: Topics to record (absolute names); they are subscribed as soon as they have a publisher.
    topics: tuple[str, ...] = ()
    #: Record every topic that has a publisher, except ``exclude``.
    all_topics: bool = False
    #: Left out by ``all_topics``.
    exclude: tuple[str, ...] = ROS_INTERNAL_TOPICS
    storage: str = "mcap"
    #: Replace an existing output bag (only once the new one is complete).
    overwrite: bool = False
    #: Subscription history depth: messages the middleware holds for us between executor turns.
    qos_depth: int = 100
    #: How often the graph is searched for wanted topics.
    discovery_period_s: float = 0.25
    #: Bytes waiting for the writer thread beyond which new messages are dropped (and counted).
    max_pending_bytes: int = 1024 * _MIB
    #: Extra custom interface definitions: (package, directory of .msg files); skillformer_msgs is always in.
    msg_dirs: tuple[tuple[str, str], ...] = ()

    def __post_init__(self) -> None:
        topics = tuple(self.topics)
        for topic in topics:
            check_topic_name(topic, "topics entry")
        object.__setattr__(self, "topics", tuple(dict.fromkeys(topics)))  # drop repeats, keep order
        if not isinstance(self.all_topics, bool):
            raise ConfigError(f"all_topics must be true or false, got {self.all_topics!r}")
        if bool(self.topics) == self.all_topics:
            raise ConfigError("record needs topic names or all_topics, not both and not neither "
                              f"(topics={list(self.topics)}, all_topics={self.all_topics})")
        object.__setattr__(self, "exclude", tuple(self.exclude))
        if self.storage not in STORAGES:
            raise ConfigError(f"storage must be one of {list(STORAGES)}, got {self.storage!r}")
        if isinstance(self.qos_depth, bool) or not isinstance(self.qos_depth, int) or self.qos_depth < 1:
            raise ConfigError(f"qos_depth must be an int >= 1, got {self.qos_depth!r}")
        if (isinstance(self.discovery_period_s, bool) or not isinstance(self.discovery_period_s, (int, float))
                or not math.isfinite(self.discovery_period_s) or self.discovery_period_s <= 0):
            raise ConfigError(f"discovery_period_s must be a number > 0, got {self.discovery_period_s!r}")
        if (isinstance(self.max_pending_bytes, bool) or not isinstance(self.max_pending_bytes, int)
                or self.max_pending_bytes < _MIB):
            raise ConfigError(f"max_pending_bytes must be an int >= 1 MiB, got {self.max_pending_bytes!r}")
        for entry in self.msg_dirs:
            if not (isinstance(entry, tuple) and len(entry) == 2 and all(isinstance(x, str) and x for x in entry)):
                raise ConfigError(f"msg_dirs entries must be (package, directory) pairs, got {entry!r}")

    def wants(self, topic: str) -> bool:
        """Whether ``topic`` is to be recorded."""
        return topic not in self.exclude if self.all_topics else topic in self.topics


@dataclass(frozen=True)
class RecordReport:
    """What a recording run wrote."""

    path: str
    messages: int
    per_topic: dict[str, int] = field(default_factory=dict)
    types: dict[str, str] = field(default_factory=dict)
    #: messages received but not written (writer queue full), per topic
    dropped: dict[str, int] = field(default_factory=dict)
    bytes: int = 0
    duration_s: float = 0.0

    def to_dict(self) -> dict[str, Any]:
        return {"path": self.path, "messages": self.messages, "per_topic": dict(sorted(self.per_topic.items())),
                "types": dict(sorted(self.types.items())), "dropped": dict(sorted(self.dropped.items())),
                "bytes": self.bytes, "duration_s": round(self.duration_s, 6)}

    def summary(self) -> str:
        topics = ", ".join(f"{t}: {n}" for t, n in sorted(self.per_topic.items())) or "no topics"
        dropped = sum(self.dropped.values())
        return (f"wrote {self.messages} messages ({self.bytes / _MIB:.1f} MiB, {self.duration_s:.1f} s) to "
                f"{self.path} [{topics}]" + (f"; DROPPED {dropped} (writer queue full)" if dropped else ""))


def subscription_qos(offered: Sequence[tuple[str, str]]) -> tuple[str, str]:
    """(reliability, durability) of a subscription that matches every publisher in ``offered``.

    ``offered`` holds each publisher's (reliability, durability) as lower-case policy names. A reliable
    subscription cannot match a best-effort publisher, and a transient-local one cannot match a
    volatile publisher, so the weakest offer wins.
    """
    if not offered:
        raise BagError("subscription_qos needs at least one publisher's QoS")
    reliability = "reliable" if all(r == "reliable" for r, _ in offered) else "best_effort"
    durability = "transient_local" if all(d == "transient_local" for _, d in offered) else "volatile"
    return reliability, durability


def _preset(reliability: str, durability: str) -> str:
    """The bag writer's QoS preset recorded as the topic's offered QoS (what `play` will republish with)."""
    if reliability == "best_effort":
        return "sensor_data"
    return "transient_local" if durability == "transient_local" else "reliable"


class _AddTopic(NamedTuple):
    """Writer-queue item: declare a topic (always queued before its first message)."""

    topic: str
    msgtype: str
    qos_preset: str


class _Message(NamedTuple):
    """Writer-queue item: one received message."""

    topic: str
    data: bytes
    log_time_ns: int


class _TopicTap:
    """Subscription callback of one topic. Two parameters, so rclpy passes the message info."""

    __slots__ = ("recorder", "topic")

    def __init__(self, recorder: "BagRecorder", topic: str) -> None:
        self.recorder = recorder
        self.topic = topic

    def __call__(self, data: bytes, info: dict[str, Any]) -> None:
        # The middleware's receive time is the log time (as rosbag2 records it), not the callback time.
        self.recorder._enqueue(self.topic, data, int(info.get("received_timestamp") or time.time_ns()))


class BagRecorder:
    """Subscribe to the wanted topics on ``node`` and write them to ``path``.

    The caller spins ``node`` (any executor); the recorder adds a discovery timer to it. Call
    :meth:`drain` with that executor and then :meth:`stop` to finish the bag.
    """

    def __init__(self, node: Node, path: str | Path, options: RecorderOptions,
                 log: Callable[[str], None] | None = None) -> None:
        self.path = Path(path)
        self.options = options
        self._node = node
        self._log = log if log is not None else (lambda text: node.get_logger().info(text))
        definitions = load_msg_definitions(project_msg_dir(), "skillformer_msgs")
        for package, msg_dir in options.msg_dirs:
            definitions.update(load_msg_definitions(msg_dir, package))
        self._writer = BagWriter(self.path, storage=options.storage, overwrite=options.overwrite,
                                 msg_definitions=definitions)
        self._subs: dict[str, Any] = {}
        self._types: dict[str, str] = {}
        self._rejected: dict[str, str] = {}  # topic -> reason, reported once
        self._waiting_logged = False
        self._lock = threading.Lock()
        self._queue: queue.SimpleQueue[Union[_AddTopic, _Message, None]] = queue.SimpleQueue()
        self._pending_bytes = 0
        self._received = 0
        self._dropped: dict[str, int] = {}
        self._written: dict[str, int] = {}
        self._bytes_written = 0
        self._writer_error: BaseException | None = None
        self._close_error: BaseException | None = None
        self._discard = False  # abort() instead of close() at the end
        self._opened = threading.Event()
        self._accepting = True
        self._stopped: RecordReport | None = None
        self._t0 = time.monotonic()
        # The writer thread owns the bag from open to close: sqlite3 storage refuses to be used from
        # any thread but the one that opened it.
        self._thread = threading.Thread(target=self._write_loop, name="skillformer_bag_writer", daemon=True)
        self._thread.start()
        self._opened.wait()
        if self._writer_error is not None:  # e.g. the output exists: nothing was touched at `path`
            self._thread.join()
            raise self._writer_error
        self._known_types = frozenset(self._writer.typestore.types)
        try:
            self._timer = node.create_timer(options.discovery_period_s, self.discover)
        except BaseException:
            self._discard = True
            self._queue.put(None)
            self._thread.join()
            raise

    # -- discovery ----------------------------------------------------------------------------------
    @property
    def subscribed(self) -> dict[str, str]:
        """topic -> type of everything being recorded so far."""
        return dict(self._types)

    @property
    def received(self) -> int:
        return self._received

    def discover(self) -> list[str]:
        """Subscribe to wanted topics that now have a publisher; the topics newly subscribed."""
        if not self._accepting:
            return []
        added: list[str] = []
        for topic, types in self._node.get_topic_names_and_types():
            if topic in self._subs or topic in self._rejected or not self.options.wants(topic):
                continue
            publishers = self._node.get_publishers_info_by_topic(topic)
            if not publishers:
                continue  # only subscribers so far: the type and QoS come from a publisher
            if len(types) != 1:
                self._reject(topic, f"published with several types {sorted(types)}")
                continue
            msgtype = types[0]
            if msgtype not in self._known_types:
                self._reject(topic, f"type {msgtype} has no message definition for the bag "
                                    "(pass its .msg directory with --msg-dir PACKAGE=DIR)")
                continue
            try:
                cls = message_class(msgtype, f"topic {topic}")
            except BagError as exc:
                self._reject(topic, str(exc))
                continue
            offered = [(p.qos_profile.reliability.name.lower(), p.qos_profile.durability.name.lower())
                       for p in publishers]
            reliability, durability = subscription_qos(offered)
            qos = QoSProfile(
                history=HistoryPolicy.KEEP_LAST,
                depth=self.options.qos_depth,
                reliability=ReliabilityPolicy.RELIABLE if reliability == "reliable" else ReliabilityPolicy.BEST_EFFORT,
                durability=(DurabilityPolicy.TRANSIENT_LOCAL if durability == "transient_local"
                            else DurabilityPolicy.VOLATILE),
            )
            # The topic is declared to the writer (through its queue, before any message) first.
            self._queue.put(_AddTopic(topic, msgtype, _preset(reliability, durability)))
            self._types[topic] = msgtype
            self._subs[topic] = self._node.create_subscription(cls, topic, _TopicTap(self, topic), qos, raw=True)
            self._log(f"recording {topic} [{msgtype}] ({reliability}, {durability})")
            added.append(topic)
        missing = [t for t in self.options.topics if t not in self._subs and t not in self._rejected]
        if missing and not self._waiting_logged:
            self._log(f"waiting for a publisher on {', '.join(missing)}")
            self._waiting_logged = True
        return added

    def _reject(self, topic: str, reason: str) -> None:
        self._rejected[topic] = reason
        self._node.get_logger().warning(f"not recording {topic}: {reason}")

    # -- receiving and writing ----------------------------------------------------------------------
    def _enqueue(self, topic: str, data: bytes, log_time_ns: int) -> None:
        with self._lock:
            self._received += 1
            if not self._accepting:
                return
            if self._pending_bytes + len(data) > self.options.max_pending_bytes or self._writer_error is not None:
                count = self._dropped.get(topic, 0) + 1
                self._dropped[topic] = count
                if count == 1 or count % 100 == 0:
                    self._node.get_logger().error(
                        f"{self.path}: dropped {count} message(s) on {topic}: "
                        f"{'writer failed' if self._writer_error else 'writer queue full'}")
                return
            self._pending_bytes += len(data)
        self._queue.put(_Message(topic, data, log_time_ns))

    def _write_loop(self) -> None:
        try:
            self._writer.open()  # refuses an existing path unless overwrite
        except BaseException as exc:
            self._writer_error = exc
            return
        finally:
            self._opened.set()
        while True:
            item = self._queue.get()
            if item is None:
                break
            try:
                if self._writer_error is not None:
                    continue  # keep emptying the queue; stop() reports the error
                if isinstance(item, _AddTopic):
                    self._writer.add_topic(item.topic, item.msgtype, qos=item.qos_preset)
                else:
                    self._writer.write_raw(item.topic, self._types[item.topic], item.data, item.log_time_ns)
                    self._written[item.topic] = self._written.get(item.topic, 0) + 1
                    self._bytes_written += len(item.data)
            except BaseException as exc:
                self._writer_error = exc
            finally:
                if isinstance(item, _Message):
                    with self._lock:
                        self._pending_bytes -= len(item.data)
        if self._discard:
            self._writer.abort()
            return
        try:
            self._writer.close()  # flush, finalize, rename into place
        except BaseException as exc:
            self._close_error = exc

    # -- stopping -----------------------------------------------------------------------------------
    def drain(self, executor: Executor, quiet_s: float = 0.2, max_s: float = 3.0) -> None:
        """Stop discovering, then spin ``executor`` until no message arrived for ``quiet_s``.

        Messages the middleware already received but the executor has not taken yet are still in
        the subscriptions' queues; this takes them, so that a Ctrl-C loses nothing that arrived.
        """
        self._node.destroy_timer(self._timer)
        deadline = time.monotonic() + max_s
        last_count, quiet_since = self._received, time.monotonic()
        while time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.02)
            now = time.monotonic()
            if self._received != last_count:
                last_count, quiet_since = self._received, now
            elif now - quiet_since >= quiet_s:
                return

    def stop(self) -> RecordReport:
        """Unsubscribe, write everything queued, close the bag (renamed into place). Idempotent."""
        if self._stopped is not None:
            return self._stopped
        self._shut_down_intake()  # the writer thread writes the queue, closes the bag and ends
        duration_s = time.monotonic() - self._t0
        error = self._writer_error
        if self._close_error is not None:
            raise BagError(f"{self._close_error}" + (f" (after a write error: {error})" if error else "")) \
                from self._close_error
        report = RecordReport(
            path=str(self.path),
            messages=sum(self._written.values()),
            per_topic=dict(self._written),
            types=dict(self._types),
            dropped=dict(self._dropped),
            bytes=self._bytes_written,
            duration_s=duration_s,
        )
        self._stopped = report
        if error is not None:
            raise BagError(f"{self.path}: writing failed after {report.messages} messages (those are kept in the "
                           f"bag): {error}") from error
        return report

    def abort(self) -> None:
        """Discard the recording (nothing is left at the output path)."""
        if self._stopped is None and self._thread.is_alive():
            self._discard = True
            self._shut_down_intake()

    def _shut_down_intake(self) -> None:
        """No more callbacks, no more discovery; the writer thread writes what is queued and ends."""
        with self._lock:
            self._accepting = False
        self._node.destroy_timer(self._timer)
        for sub in self._subs.values():
            self._node.destroy_subscription(sub)
        self._subs.clear()
        self._queue.put(None)
        self._thread.join()
