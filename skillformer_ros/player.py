"""Replay a rosbag2 recording on live ROS 2 topics (the engine of ``skillformer-bag play``).

The recording's messages are published still serialized (rclpy publishers take the CDR bytes as
they are), so playback never decodes an image and passes every field through bit for bit. The
timetable, topic selection and remapping come from :mod:`skillformer_core.recordings.playback`; this module
only creates publishers, sleeps until each due time and publishes.

::

    player = BagPlayer(node, "bags/lamp_replacement_0000", PlaybackOptions(rate=2.0))
    player.start()          # in a background thread; or player.run() to block
    ...
    player.stop()
    report = player.wait()  # PlaybackReport: counts, passes, lateness p50/p99

Publishing from the player's own thread is safe while an executor spins the same node elsewhere:
rclpy publishers do not need the executor.
"""

from __future__ import annotations

import itertools
import threading
import time
from array import array
from pathlib import Path
from typing import Any

from rclpy.context import Context
from rclpy.duration import Duration
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from skillformer_core.errors import BagError
from skillformer_core.recordings.playback import (
    BagTopic,
    LatenessStats,
    PlaybackOptions,
    PlaybackReport,
    PlaybackSchedule,
    RawBagReader,
)

from .msg_types import message_class

__all__ = ["BagPlayer", "publisher_qos"]

_NS_PER_S = 1_000_000_000
#: Pause after the publishers see the wanted subscribers. The publisher side matches first; a message
#: sent before the subscriber side has matched too is dropped by it and only recovered by the reliable
#: protocol ~100-150 ms later (measured with Fast DDS on this machine), which would make the first
#: messages late and bunched. After 0.25 s every first message arrived within a millisecond.
_MATCH_SETTLE_S = 0.25


def publisher_qos(topic: BagTopic, options: PlaybackOptions) -> QoSProfile:
    """The QoS a played topic is published with: the recorded offer, unless the options override it.

    Republishing with the offered QoS keeps the graph as it was when recorded: a best-effort camera
    stays best effort, a transient-local (latched) topic stays latched.
    """
    reliability = options.qos_reliability or topic.reliability or "reliable"
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=options.qos_depth,
        reliability=ReliabilityPolicy.BEST_EFFORT if reliability == "best_effort" else ReliabilityPolicy.RELIABLE,
        durability=(DurabilityPolicy.TRANSIENT_LOCAL if topic.durability == "transient_local"
                    else DurabilityPolicy.VOLATILE),
    )


class BagPlayer:
    """Publish a recording with its original timing, scaled by ``options.rate``.

    ``node_or_context``: a Node to create the publishers on, or a Context (None = the default one,
    which must be initialised) in which the player creates its own node. The bag, its topics and
    message types are checked here, so a bad bag fails (BagError) before anything is published. One
    player plays once; :meth:`close` (or the ``with`` block) destroys what it created.
    """

    def __init__(
        self,
        node_or_context: Node | Context | None,
        bag: str | Path,
        options: PlaybackOptions | None = None,
        node_name: str = "skillformer_bag_player",
    ) -> None:
        self.bag = Path(bag)
        self.options = options if options is not None else PlaybackOptions()
        with RawBagReader(self.bag) as reader:
            self._played = self.options.select_topics(reader.topics, self.bag)
            self._topics = {t: reader.topics[t] for t in self._played}
            # Log times the range starts from; the offset counts from the first message of any topic.
            self._start_ns: int | None = None
            if self.options.start_offset_s > 0:
                self._start_ns = reader.start_ns + round(self.options.start_offset_s * _NS_PER_S)
                if self._start_ns > reader.end_ns:
                    duration_s = (reader.end_ns - reader.start_ns) / _NS_PER_S
                    raise BagError(f"{self.bag}: start offset {self.options.start_offset_s} s is past the end of "
                                   f"the recording ({duration_s:.3f} s long)")
        if sum(t.message_count for t in self._topics.values()) == 0:
            raise BagError(f"{self.bag}: the played topics {list(self._played)} hold no messages")
        self._outputs = {t: self.options.output_topic(t) for t in self._played}
        seen: dict[str, tuple[str, str]] = {}
        for source, target in self._outputs.items():
            msgtype = self._topics[source].msgtype
            if target in seen and seen[target][1] != msgtype:
                raise BagError(f"{self.bag}: topics {seen[target][0]} ({seen[target][1]}) and {source} ({msgtype}) "
                               f"would both be published on {target}")
            seen[target] = (source, msgtype)
        classes = {t: message_class(self._topics[t].msgtype, f"{self.bag}: topic {t}") for t in self._played}

        if isinstance(node_or_context, Node):
            self._node, self._own_node = node_or_context, False
        else:
            self._node, self._own_node = Node(node_name, context=node_or_context), True
        self._publishers: dict[str, Any] = {}
        try:
            for source in self._played:
                target = self._outputs[source]
                if target not in self._publishers:
                    qos = publisher_qos(self._topics[source], self.options)
                    self._publishers[target] = self._node.create_publisher(classes[source], target, qos)
            self._clock_pub = None
            if self.options.clock_hz > 0:
                from rosgraph_msgs.msg import Clock

                self._clock_pub = self._node.create_publisher(Clock, "/clock", 10)
                self._clock_cls = Clock
        except BaseException:
            self._destroy()
            raise

        self._last_clock_ns: int | None = None
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._started = False
        self._report: PlaybackReport | None = None
        self._error: BaseException | None = None

    # -- public API ---------------------------------------------------------------------------------
    @property
    def node(self) -> Node:
        return self._node

    @property
    def output_topics(self) -> dict[str, str]:
        """bag topic -> the topic it is published on."""
        return dict(self._outputs)

    def run(self) -> PlaybackReport:
        """Play in the calling thread until the end (or forever with loop) or :meth:`stop`."""
        self._claim()
        self._report = self._play()
        return self._report

    def start(self) -> None:
        """Play in a background thread; :meth:`wait` returns the report."""
        self._claim()
        self._thread = threading.Thread(target=self._run_thread, name="skillformer_bag_player", daemon=True)
        self._thread.start()

    def stop(self) -> None:
        """Ask the playback to stop; it returns within one sleep (milliseconds). Safe from any thread."""
        self._stop.set()

    def wait(self, timeout_s: float | None = None) -> PlaybackReport | None:
        """Block until a :meth:`start`-ed playback ends; its report, or None on timeout.

        Re-raises an error the playback thread died of.
        """
        if self._thread is not None:
            self._thread.join(timeout_s)
            if self._thread.is_alive():
                return None
        if self._error is not None:
            raise self._error
        return self._report

    @property
    def done(self) -> bool:
        return self._report is not None or self._error is not None

    def close(self) -> None:
        """Stop, wait for the thread, destroy the publishers (and the node if the player made it)."""
        self.stop()
        if self._thread is not None:
            self._thread.join()
        self._destroy()

    def __enter__(self) -> "BagPlayer":
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()

    # -- internals ----------------------------------------------------------------------------------
    def _claim(self) -> None:
        if self._started:
            raise BagError(f"{self.bag}: a BagPlayer plays once; create a new one to play again")
        self._started = True

    def _run_thread(self) -> None:
        try:
            self._report = self._play()
        except BaseException as exc:  # handed to wait(); a thread must not die silently
            self._error = exc

    def _destroy(self) -> None:
        for pub in self._publishers.values():
            self._node.destroy_publisher(pub)
        self._publishers.clear()
        if getattr(self, "_clock_pub", None) is not None:
            self._node.destroy_publisher(self._clock_pub)
            self._clock_pub = None
        if self._own_node:
            self._node.destroy_node()
            self._own_node = False

    def _wait_for_subscribers(self) -> None:
        wanted = self.options.wait_for_subscribers
        extra = dict(self.options.wait_for_topics)
        if wanted <= 0 and not extra:
            return
        deadline = time.monotonic() + self.options.wait_timeout_s
        while not self._stop.is_set():
            # topic -> (have, want) for every condition not met yet
            short = {t: (p.get_subscription_count(), wanted) for t, p in self._publishers.items()
                     if wanted > 0 and p.get_subscription_count() < wanted}
            for topic, count in extra.items():
                have = self._node.count_subscribers(topic)
                if have < count:
                    short[topic] = (have, count)
            if not short:
                self._stop.wait(_MATCH_SETTLE_S)
                return
            if time.monotonic() >= deadline:
                self._node.get_logger().warning(
                    f"{self.bag}: playing anyway after {self.options.wait_timeout_s} s without the subscribers "
                    f"waited for: {', '.join(f'{t} ({n} of {w})' for t, (n, w) in sorted(short.items()))}")
                return
            self._stop.wait(0.02)

    def _flush(self) -> None:
        """Wait (bounded) until reliable subscribers acknowledged every published message.

        Large messages are sent in fragments and may still be in flight when the last publish
        returns; destroying the publisher then (the process exits) would drop them. Small messages
        are acknowledged only at the middleware's next heartbeat, hence the bound.
        """
        deadline = time.monotonic() + self.options.flush_timeout_s
        for pub in self._publishers.values():
            if pub.qos_profile.reliability != ReliabilityPolicy.RELIABLE or pub.get_subscription_count() == 0:
                continue
            left = deadline - time.monotonic()
            if left <= 0 or self._stop.is_set():
                return
            pub.wait_for_all_acked(Duration(nanoseconds=int(left * _NS_PER_S)))

    def _publish_clock(self, recording_ns: int) -> None:
        # Within a pass /clock never goes back, even when a late message carries an older log time
        # than the tick published just before it.
        if self._last_clock_ns is not None and recording_ns < self._last_clock_ns:
            recording_ns = self._last_clock_ns
        self._last_clock_ns = recording_ns
        msg = self._clock_cls()
        msg.clock.sec, msg.clock.nanosec = divmod(recording_ns, _NS_PER_S)
        self._clock_pub.publish(msg)

    def _sleep_until(self, due: float, schedule: PlaybackSchedule, t0: float, next_clock: list[float]) -> bool:
        """Sleep until the monotonic time ``due``, publishing /clock on the way; False when stopped."""
        period = 1.0 / self.options.clock_hz if self._clock_pub is not None else None
        while True:
            now = time.monotonic()
            if now >= due:  # the message publishes its own /clock; ticks only fill the waits
                return not self._stop.is_set()
            if period is not None and now >= next_clock[0]:
                recording_ns = schedule.recording_time_ns(now - t0)
                if recording_ns is not None:
                    self._publish_clock(recording_ns)
                # Next tick on the fixed grid; skip ticks missed while busy instead of bursting them.
                next_clock[0] += period * max(1, int((now - next_clock[0]) / period) + 1)
            wake = due if period is None else min(due, next_clock[0])
            if self._stop.wait(max(0.0, wake - now)):
                return False

    def _play(self) -> PlaybackReport:
        schedule = PlaybackSchedule(self.options.rate, self.options.loop_gap_s)
        counts = {t: 0 for t in self._publishers}
        lateness = array("d")
        interrupted = False
        with RawBagReader(self.bag) as reader:
            # Open the bag and read the first message before the clock starts: opening an MCAP file
            # takes tens of milliseconds, which would otherwise make the first messages late.
            first_pass = reader.messages(self._played, self._start_ns)
            first = next(first_pass, None)
            self._wait_for_subscribers()
            if self.options.delay_s > 0:
                self._stop.wait(self.options.delay_s)
            interrupted = self._stop.is_set() or first is None
            t0 = time.monotonic()
            last_publish = t0
            next_clock = [t0]
            passes = itertools.chain((first,), first_pass) if first is not None else iter(())
            while not interrupted:
                for msg in passes:
                    due = t0 + schedule.due_s(msg.log_time_ns)
                    if not self._sleep_until(due, schedule, t0, next_clock):
                        interrupted = True
                        break
                    target = self._outputs[msg.topic]
                    started = time.monotonic()
                    try:
                        if self._clock_pub is not None:
                            self._publish_clock(msg.log_time_ns)
                        self._publishers[target].publish(msg.data)
                    except Exception as exc:
                        if self._stop.is_set() or not self._node.context.ok():
                            interrupted = True  # shut down under us (Ctrl-C in the owning process)
                            break
                        raise BagError(f"{self.bag}: could not publish {msg.topic} -> {target} at log time "
                                       f"{msg.log_time_ns}: {exc}") from exc
                    lateness.append(started - due)
                    last_publish = started
                    counts[target] += 1
                if interrupted:
                    break
                schedule.end_pass()
                self._last_clock_ns = None  # the recording time restarts with the next pass
                if not self.options.loop:
                    break
                passes = reader.messages(self._played, self._start_ns)
        if not interrupted:
            self._flush()
        return PlaybackReport(
            bag=str(self.bag),
            messages=sum(counts.values()),
            per_topic=counts,
            passes=schedule.passes_completed,
            duration_s=last_publish - t0,
            lateness=LatenessStats.from_seconds(lateness),
            interrupted=interrupted,
        )
