"""Bag playback without ROS: which messages are played, in which order, and at which wall time.

``skillformer-bag play`` (the rclpy shell in :mod:`skillformer_ros.player`) republishes a recording's
serialized messages on their topics with the original inter-message timing. Everything that decides
*what* and *when* lives here, so it is tested without a middleware:

* :class:`PlaybackOptions` -- rate factor, start offset, loop, topic selection and remapping, QoS
  override, ``/clock``, start-up waits; validated on construction.
* :class:`RawBagReader` -- streams ``(topic, type, log time, CDR bytes)`` from a rosbag2 directory
  (MCAP or sqlite3) in log-time order, never decoding a message (rosbags' ``Reader``).
* :class:`PlaybackSchedule` -- the absolute timetable. Message *i* is due at
  ``(t_i - t_first) / rate`` seconds after the playback start: each due time is computed from the
  recording, never from the previous publish, so a late publish does not delay the ones after it
  (no drift accumulates over a long bag). A loop restarts the same range one "gap" after its last message.
* :class:`LatenessStats` / :class:`PlaybackReport` -- how late the publishes actually were.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Collection, Iterator, Mapping, Sequence

import numpy as np

from ..bag import BagReader
from ..errors import BagError, ConfigError

__all__ = [
    "QOS_RELIABILITIES",
    "DEFAULT_CLOCK_HZ",
    "check_topic_name",
    "parse_remap",
    "PlaybackOptions",
    "BagTopic",
    "RawMessage",
    "RawBagReader",
    "PlaybackSchedule",
    "LatenessStats",
    "PlaybackReport",
]

QOS_RELIABILITIES = ("reliable", "best_effort")
#: ``/clock`` publishing rate of ``play --clock`` without a value (ros2 bag play uses 40 Hz as well).
DEFAULT_CLOCK_HZ = 40.0
_NS_PER_S = 1_000_000_000
# Fully qualified ROS 2 topic names: '/'-separated tokens of [A-Za-z0-9_], no token starting with a digit.
_TOPIC_RE = re.compile(r"^(/[A-Za-z_][A-Za-z0-9_]*)+$")


def check_topic_name(name: Any, what: str) -> str:
    """``name`` if it is a fully qualified topic name, else ConfigError naming ``what``."""
    if not isinstance(name, str) or not _TOPIC_RE.match(name) or "__" in name:
        raise ConfigError(f"{what} must be an absolute ROS topic name like '/camera/image_raw', got {name!r}")
    return name


def parse_remap(rule: str) -> tuple[str, str]:
    """``"/from:=/to"`` -> ``("/from", "/to")`` (the syntax of ``ros2 bag play --remap``); ConfigError for
    any other form or a name that is not an absolute topic."""
    if not isinstance(rule, str) or rule.count(":=") != 1:
        raise ConfigError(f"remap rule must look like '/from:=/to', got {rule!r}")
    source, target = rule.split(":=")
    return check_topic_name(source, f"remap source in {rule!r}"), check_topic_name(target, f"remap target in {rule!r}")


def _finite(name: str, value: Any, minimum: float, inclusive: bool = True) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ConfigError(f"{name} must be a finite number, got {value!r}")
    if value < minimum or (not inclusive and value == minimum):
        raise ConfigError(f"{name} must be {'>=' if inclusive else '>'} {minimum}, got {value!r}")
    return float(value)


@dataclass(frozen=True)
class PlaybackOptions:
    """How a recording is replayed. Every field has the meaning of the ``skillformer-bag play`` flag; an
    invalid value raises ConfigError naming the field.

    ``remap`` is stored as sorted ``(source, target)`` pairs so the options stay hashable and compare
    by value; pass a mapping or pairs.
    """

    #: Speed factor: 2.0 plays twice as fast (inter-message gaps halved), 0.5 at half speed.
    rate: float = 1.0
    #: Replay the selected range again and again until stopped.
    loop: bool = False
    #: Skip this many seconds from the start of the recording (its first message, any topic).
    start_offset_s: float = 0.0
    #: Play only these topics (original names); empty = every topic of the bag.
    topics: tuple[str, ...] = ()
    #: Publish a bag topic under another name: ``{"/camera/image": "/my/cam"}``.
    remap: tuple[tuple[str, str], ...] = ()
    #: Publisher reliability for every topic; None = the QoS offered when the bag was recorded
    #: (reliable when the bag does not say).
    qos_reliability: str | None = None
    #: Publisher history depth (KEEP_LAST).
    qos_depth: int = 10
    #: Publish ``rosgraph_msgs/Clock`` on ``/clock`` at this rate (and with every message); 0 = off.
    clock_hz: float = 0.0
    #: Wait this long after the publishers exist before the first message (lets subscribers discover them).
    delay_s: float = 0.0
    #: Before starting, wait until every played topic has at least this many matched subscriptions
    #: (plus a short settle, so that the subscribers' side of the match is complete as well).
    wait_for_subscribers: int = 0
    #: Before starting, also wait until each of these topics (usually not played ones: e.g. the
    #: synchronizer's output, to know the inference node is up) has at least N subscriptions:
    #: ``{"/skillformer/synced_observation": 1}``, stored as sorted ``(topic, N)`` pairs.
    wait_for_topics: tuple[tuple[str, int], ...] = ()
    #: Give up waiting for subscribers after this long (then play anyway, with a warning).
    wait_timeout_s: float = 10.0
    #: After the last message, wait up to this long for reliable subscribers to acknowledge everything:
    #: a player process that exits at once can lose the last (still in flight) large messages.
    flush_timeout_s: float = 1.0
    #: Pause between the last message of a loop and the first of the next, in recording seconds.
    #: None = the mean inter-message interval of the range (1 s for a single message).
    loop_gap_s: float | None = None

    def __post_init__(self) -> None:
        _finite("rate", self.rate, 0.0, inclusive=False)
        if not isinstance(self.loop, bool):
            raise ConfigError(f"loop must be true or false, got {self.loop!r}")
        _finite("start_offset_s", self.start_offset_s, 0.0)
        topics = (self.topics,) if isinstance(self.topics, str) else tuple(self.topics)
        for topic in topics:
            check_topic_name(topic, "topics entry")
        if len(set(topics)) != len(topics):
            raise ConfigError(f"topics lists a topic twice: {list(topics)}")
        object.__setattr__(self, "topics", topics)
        pairs = self.remap.items() if isinstance(self.remap, Mapping) else self.remap
        remap: dict[str, str] = {}
        for pair in pairs:
            if isinstance(pair, str):
                pair = parse_remap(pair)
            if not isinstance(pair, (tuple, list)) or len(pair) != 2:
                raise ConfigError(f"remap entries must be (source, target) pairs, got {pair!r}")
            source = check_topic_name(pair[0], "remap source")
            target = check_topic_name(pair[1], f"remap target of {source}")
            if source in remap and remap[source] != target:
                raise ConfigError(f"remap maps {source} twice: to {remap[source]} and to {target}")
            remap[source] = target
        object.__setattr__(self, "remap", tuple(sorted(remap.items())))
        if self.qos_reliability is not None and self.qos_reliability not in QOS_RELIABILITIES:
            raise ConfigError(f"qos_reliability must be one of {list(QOS_RELIABILITIES)} or None, "
                              f"got {self.qos_reliability!r}")
        if isinstance(self.qos_depth, bool) or not isinstance(self.qos_depth, int) or self.qos_depth < 1:
            raise ConfigError(f"qos_depth must be an int >= 1, got {self.qos_depth!r}")
        _finite("clock_hz", self.clock_hz, 0.0)
        _finite("delay_s", self.delay_s, 0.0)
        if (isinstance(self.wait_for_subscribers, bool) or not isinstance(self.wait_for_subscribers, int)
                or self.wait_for_subscribers < 0):
            raise ConfigError(f"wait_for_subscribers must be an int >= 0, got {self.wait_for_subscribers!r}")
        waits = self.wait_for_topics.items() if isinstance(self.wait_for_topics, Mapping) else self.wait_for_topics
        wait_for: dict[str, int] = {}
        for pair in waits:
            if isinstance(pair, str):
                topic, _, count = pair.rpartition(":") if ":" in pair else (pair, "", "1")
                try:
                    pair = (topic, int(count))
                except ValueError:
                    raise ConfigError(f"wait_for_topics entry must look like '/topic[:N]', got {pair!r}") from None
            if not isinstance(pair, (tuple, list)) or len(pair) != 2:
                raise ConfigError(f"wait_for_topics entries must be (topic, count) pairs, got {pair!r}")
            topic = check_topic_name(pair[0], "wait_for_topics topic")
            count = pair[1]
            if isinstance(count, bool) or not isinstance(count, int) or count < 1:
                raise ConfigError(f"wait_for_topics count for {topic} must be an int >= 1, got {count!r}")
            wait_for[topic] = count
        object.__setattr__(self, "wait_for_topics", tuple(sorted(wait_for.items())))
        _finite("wait_timeout_s", self.wait_timeout_s, 0.0)
        _finite("flush_timeout_s", self.flush_timeout_s, 0.0)
        if self.loop_gap_s is not None:
            _finite("loop_gap_s", self.loop_gap_s, 0.0)

    def output_topic(self, topic: str) -> str:
        """The name ``topic`` of the bag is published under."""
        return dict(self.remap).get(topic, topic)

    def select_topics(self, available: Collection[str], bag: str | Path = "bag") -> tuple[str, ...]:
        """The bag topics to play, in sorted order; BagError for names the bag does not have."""
        known = sorted(available)
        chosen = list(self.topics) if self.topics else known
        missing = [t for t in chosen if t not in available]
        if missing:
            raise BagError(f"{bag}: no topic {', '.join(missing)} in the recording (topics: {known})")
        not_played = [source for source, _ in self.remap if source not in chosen]
        if not_played:
            raise BagError(f"{bag}: remap source {', '.join(not_played)} is not a played topic "
                           f"(played: {sorted(chosen)})")
        return tuple(sorted(chosen))


# ---------------------------------------------------------------------------------------------------
# Reading serialized messages
# ---------------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class BagTopic:
    """A topic of a recording, with the QoS its publisher offered when it was recorded (if known)."""

    name: str
    msgtype: str
    message_count: int
    reliability: str | None = None  # "reliable" | "best_effort" | None (not recorded)
    durability: str | None = None  # "volatile" | "transient_local" | None


@dataclass(frozen=True)
class RawMessage:
    """One recorded message, still serialized (CDR with its 4-byte encapsulation header)."""

    topic: str
    msgtype: str
    log_time_ns: int
    data: bytes


def _qos_names(connection: Any) -> tuple[str | None, str | None]:
    """(reliability, durability) of the first offered QoS profile of a rosbags connection."""
    profiles = getattr(getattr(connection, "ext", None), "offered_qos_profiles", None) or []
    if not profiles:
        return None, None
    reliability = {"RELIABLE": "reliable", "BEST_EFFORT": "best_effort"}.get(profiles[0].reliability.name)
    durability = {"VOLATILE": "volatile", "TRANSIENT_LOCAL": "transient_local"}.get(profiles[0].durability.name)
    return reliability, durability


class RawBagReader:
    """Stream serialized messages of a rosbag2 directory in log-time order; use as a context manager.

    A view of :class:`skillformer_core.bag.BagReader` (the one bag reader: opening, validation,
    corrupt-storage errors) that keeps every message serialized, so playback passes on every type byte
    for byte, including types this process cannot decode, and that adds each topic's recorded QoS.
    """

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self._bag = BagReader(self.path)
        self.topics: dict[str, BagTopic] = {}

    def __enter__(self) -> "RawBagReader":
        self.open()
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()

    def open(self) -> None:
        self._bag.open()
        by_topic: dict[str, list[Any]] = {}
        for conn in self._bag.connections:
            by_topic.setdefault(conn.topic, []).append(conn)
        topics = {}
        for topic, conns in by_topic.items():
            types = sorted({c.msgtype for c in conns})
            if len(types) != 1:
                self._bag.close()
                raise BagError(f"{self.path}: topic {topic} is recorded with several types {types}")
            reliability, durability = _qos_names(conns[0])
            topics[topic] = BagTopic(topic, types[0], sum(c.msgcount for c in conns), reliability, durability)
        self.topics = topics

    def close(self) -> None:
        self._bag.close()

    @property
    def start_ns(self) -> int:
        """Log time of the first message (any topic); 0 for an empty bag."""
        return self._bag.start_ns

    @property
    def end_ns(self) -> int:
        """Log time of the last message (any topic), inclusive; 0 for an empty bag."""
        return self._bag.end_ns

    @property
    def message_count(self) -> int:
        return self._bag.message_count

    def messages(self, topics: Collection[str] = (), start_ns: int | None = None) -> Iterator[RawMessage]:
        """Messages of ``topics`` (all when empty) with log time >= ``start_ns``, in log-time order."""
        for topic, msgtype, log_time_ns, data in self._bag.messages(list(topics) or None, start_ns=start_ns):
            yield RawMessage(topic, msgtype, log_time_ns, data if isinstance(data, bytes) else bytes(data))


# ---------------------------------------------------------------------------------------------------
# Timetable and timing report
# ---------------------------------------------------------------------------------------------------


class PlaybackSchedule:
    """Absolute timetable of a playback, in seconds after its start.

    Message *i* of pass *k* is due at ``(base_k + t_i - first_k) / rate`` where ``first_k`` is the log
    time of the first message of that pass and ``base_k`` the recording time elapsed before the pass
    began (the spans of the previous passes plus one gap each). Feed the log times of a pass in order
    with :meth:`due_s`, then call :meth:`end_pass` before the next pass.
    """

    def __init__(self, rate: float = 1.0, loop_gap_s: float | None = None) -> None:
        self.rate = _finite("rate", rate, 0.0, inclusive=False)
        self.loop_gap_ns = None if loop_gap_s is None else round(_finite("loop_gap_s", loop_gap_s, 0.0) * _NS_PER_S)
        self.passes_completed = 0
        self._base_ns = 0
        self._first_ns: int | None = None
        self._last_ns: int | None = None
        self._count = 0

    def due_s(self, log_time_ns: int) -> float:
        """Seconds after the playback start at which the message logged at ``log_time_ns`` is due; BagError
        if log times decrease within a pass."""
        log_time_ns = int(log_time_ns)
        if self._first_ns is None:
            self._first_ns = log_time_ns
        elif self._last_ns is not None and log_time_ns < self._last_ns:
            raise BagError(f"log times must not decrease within a pass: {log_time_ns} after {self._last_ns}")
        self._last_ns = log_time_ns
        self._count += 1
        return (self._base_ns + (log_time_ns - self._first_ns)) / self.rate / _NS_PER_S

    def end_pass(self) -> None:
        """The current pass is over: the next one starts one gap after its last message; BagError if the
        pass scheduled no message."""
        if self._first_ns is None or self._last_ns is None:
            raise BagError("a playback pass ended before any message was scheduled (empty range)")
        span_ns = self._last_ns - self._first_ns
        if self.loop_gap_ns is not None:
            gap_ns = self.loop_gap_ns
        elif self._count > 1:
            gap_ns = span_ns // (self._count - 1)  # the mean interval: the seam looks like the rest
        else:
            gap_ns = _NS_PER_S
        self._base_ns += span_ns + gap_ns
        self._first_ns = self._last_ns = None
        self._count = 0
        self.passes_completed += 1

    def recording_time_ns(self, elapsed_s: float) -> int | None:
        """Recording (log) time that ``elapsed_s`` seconds of playback correspond to, for ``/clock``.

        None before the first message of the current pass has been scheduled.
        """
        if self._first_ns is None:
            return None
        return self._first_ns + round(elapsed_s * self.rate * _NS_PER_S) - self._base_ns


@dataclass(frozen=True)
class LatenessStats:
    """How late publishes were against their due time, milliseconds (never negative)."""

    count: int
    p50_ms: float
    p99_ms: float
    max_ms: float

    @classmethod
    def from_seconds(cls, lateness_s: Sequence[float] | np.ndarray) -> "LatenessStats":
        samples = np.asarray(lateness_s, dtype=np.float64)
        if samples.size == 0:
            return cls(0, 0.0, 0.0, 0.0)
        # Waking up a hair early counts as on time: lateness is max(0, actual - due).
        ms = np.maximum(samples, 0.0) * 1e3
        p50, p99 = np.percentile(ms, [50.0, 99.0])
        return cls(int(samples.size), float(p50), float(p99), float(ms.max()))


@dataclass(frozen=True)
class PlaybackReport:
    """Summary of one playback run."""

    bag: str
    messages: int
    #: messages published per output topic (after remapping)
    per_topic: dict[str, int] = field(default_factory=dict)
    #: complete passes over the selected range (1 for a normal run, more with loop)
    passes: int = 0
    #: wall seconds from the playback start to the last publish
    duration_s: float = 0.0
    lateness: LatenessStats = LatenessStats(0, 0.0, 0.0, 0.0)
    #: stopped before the end (Ctrl-C / stop())
    interrupted: bool = False

    def to_dict(self) -> dict[str, Any]:
        return {
            "bag": self.bag,
            "messages": self.messages,
            "per_topic": dict(sorted(self.per_topic.items())),
            "passes": self.passes,
            "duration_s": round(self.duration_s, 6),
            "lateness_ms": {"count": self.lateness.count, "p50": round(self.lateness.p50_ms, 4),
                            "p99": round(self.lateness.p99_ms, 4), "max": round(self.lateness.max_ms, 4)},
            "interrupted": self.interrupted,
        }

    def summary(self) -> str:
        lat = self.lateness
        return (f"played {self.messages} messages on {len(self.per_topic)} topics in {self.duration_s:.2f} s "
                f"({self.passes} complete pass{'es' if self.passes != 1 else ''}"
                f"{', interrupted' if self.interrupted else ''}); "
                f"lateness p50 {lat.p50_ms:.2f} ms, p99 {lat.p99_ms:.2f} ms, max {lat.max_ms:.2f} ms")
