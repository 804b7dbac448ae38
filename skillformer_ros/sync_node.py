"""skillformer-sync: align the wrist camera with the two GelSight Mini streams.

Subscribes to the D455 colour topic and the two tactile topics, feeds their stamps into the
core's :class:`~skillformer_core.sync.policy.ApproximateTimeSynchronizer` (the same class offline export uses,
so both see the same triples) and publishes ``skillformer_msgs/SyncedObservation``. Each stream's stamp
is its header stamp or its receipt time, per its stamp source (``auto``: receipt time for a driver that
never stamps; :mod:`skillformer_core.sync.stamps`); a ``passthrough`` member is relabelled with its declared
channel order, so the set says how to decode it. Subscription
callbacks only check the message and run the O(1) synchronizer step; publishing a set happens on a
worker thread behind a bounded drop-oldest queue. Members are passed through as received (raw or
compressed), never re-encoded, so the consumer decodes exactly as the offline exporter does. With a
receipt delay bound (``rgb_max_delay_ms`` / ``tactile_max_delay_ms``) a timer gives the node's clock to the
synchronizer every ``release_period_ms`` while a set waits, so the clock releases it
(:class:`~skillformer_core.sync.live.LiveSynchronizer`).

Run: ``skillformer-sync --ros-args --params-file config/nodes/sync.yaml -p slop_ms:=30``
"""

from __future__ import annotations

import sys
import threading
import time
from typing import Any, Sequence

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.node import Node
from sensor_msgs.msg import CompressedImage, Image

from skillformer_core.errors import ImageError
from skillformer_core.sync.live import LiveSynchronizer
from skillformer_core.sync.monitor import StreamMonitor, summarize
from skillformer_core.live.node_config import SyncNodeConfig
from skillformer_core.live.queues import DropOldestQueue
from skillformer_core.sync.policy import SyncedSet
from skillformer_msgs.msg import SyncedObservation

from .conversions import check_image_msg, declare_passthrough, fill_synced_members, stamp_to_ns
from .node_process import run_node
from .params import ConfigParameters
from .qos import output_qos, sensor_input_qos, synced_qos
from skillformer_core.streams import STREAMS

__all__ = ["SyncNode", "main"]



class SyncNode(Node):
    """Thin rclpy shell around the core synchronizer."""

    def __init__(self, node_name: str = "skillformer_sync", **kwargs: Any) -> None:
        super().__init__(node_name, **kwargs)
        self._params = ConfigParameters(self, SyncNodeConfig)  # every field fixed at start
        cfg = self._params.config
        self._sync = self._make_synchronizer(cfg)
        self._monitors = [StreamMonitor(name, stale_after_s=cfg.stale_after_s) for name in STREAMS]
        self._sequence = 0
        self._out: DropOldestQueue[SyncedSet] = DropOldestQueue(cfg.output_queue_size)
        self._publisher = self.create_publisher(SyncedObservation, cfg.output_topic, synced_qos())
        self._diag_pub = self.create_publisher(DiagnosticArray, "/diagnostics", output_qos())
        topics = (cfg.rgb_topic, cfg.tactile_left_topic, cfg.tactile_right_topic)
        transports = (cfg.rgb_transport, cfg.tactile_transport, cfg.tactile_transport)
        qos = [sensor_input_qos(r, cfg.input_depth) for r in cfg.reliabilities]
        self._subs = [
            self.create_subscription(CompressedImage if transport == "compressed" else Image, topic,
                                     lambda msg, s=stream: self._on_image(s, msg), qos[stream])
            for stream, (topic, transport) in enumerate(zip(topics, transports))
        ]
        self._topics = topics
        self._passthrough = cfg.passthrough_encodings
        self._slop_ns = cfg.slop_ns
        self._stamp_logged = [False, False, False]
        self.create_timer(cfg.diagnostics_period_s, self._publish_diagnostics)
        if self._sync.clock_release != "off":
            self.create_timer(cfg.release_period_ms / 1e3, self._on_release_timer)
        self._stop = threading.Event()
        self._worker = threading.Thread(target=self._run_worker, name="sync_publisher", daemon=True)
        self._worker.start()
        self.get_logger().info(
            f"synchronizing {topics[0]} + {topics[1]} + {topics[2]} -> {cfg.output_topic} (slop {cfg.slop_ms} ms)"
        )

    # -- callbacks: check, synchronize, enqueue; never decode or block -------------------------------
    def _make_synchronizer(self, cfg: SyncNodeConfig) -> LiveSynchronizer:
        return cfg.make_synchronizer()

    def _on_image(self, stream: int, msg: Image | CompressedImage) -> None:
        where = self._topics[stream]
        receipt_ns = self.get_clock().now().nanoseconds
        try:
            check_image_msg(msg, where, passthrough=self._passthrough[stream])
        except ImageError as exc:
            self._monitors[stream].reject(str(exc))
            self.get_logger().warning(f"dropping bad message: {exc}", throttle_duration_sec=2.0)
            return
        declare_passthrough(msg, self._passthrough[stream])
        stamps = self._sync.stamps[stream]
        resets = self._sync.clock_resets
        sets = self._sync.add_message(stream, stamp_to_ns(msg.header.stamp), receipt_ns, msg)
        self._monitors[stream].record(time.monotonic(), self._sync.gap_stamps()[stream])
        for synced in sets:
            self._out.put(synced)
        if self._sync.clock_resets != resets:
            self.get_logger().warning(f"{where}: stamp jumped backwards; synchronizer restarted")
        if stamps.note and not self._stamp_logged[stream] and (stamps.fallback or stamps.broken):
            self._stamp_logged[stream] = True
            self.get_logger().warning(f"{where}: {stamps.note}")

    def _on_release_timer(self) -> None:
        if not self._sync.waiting:
            return
        for synced in self._sync.advance(self.get_clock().now().nanoseconds):
            self._out.put(synced)

    # -- worker: convert and publish ------------------------------------------------------------------
    def _run_worker(self) -> None:
        while not self._stop.is_set():
            synced = self._out.get(timeout_s=0.1)
            if synced is None:
                continue
            try:
                self._publisher.publish(self._to_message(synced))
            except Exception as exc:  # noqa: BLE001 - a publisher error must not kill the worker
                if self._stop.is_set():
                    return
                self.get_logger().error(f"could not publish a synchronized set: {exc}")

    def _to_message(self, synced: SyncedSet) -> SyncedObservation:
        out = SyncedObservation()
        newest = max(range(3), key=lambda i: synced.stamps_ns[i])
        out.header.stamp = synced.payloads[newest].header.stamp
        out.header.frame_id = synced.payloads[0].header.frame_id
        fill_synced_members(out, synced.payloads)
        out.stamps_ns = [int(s) for s in synced.stamps_ns]
        out.spread_ns = int(synced.spread_ns)
        out.sequence = self._sequence
        out.dropped = [int(d) for d in self._sync.dropped]
        self._sequence += 1
        return out

    def _publish_diagnostics(self) -> None:
        now = time.monotonic()
        array = DiagnosticArray()
        array.header.stamp = self.get_clock().now().to_msg()
        status = DiagnosticStatus(name=f"{self.get_name()}: synchronizer", hardware_id="umi_tac")
        values = [KeyValue(key="sets_published", value=str(self._sequence)),
                  KeyValue(key="output_queue_drops", value=str(self._out.dropped)),
                  KeyValue(key="clock_resets", value=str(self._sync.clock_resets)),
                  KeyValue(key="clock_release", value=self._sync.clock_release)]
        statuses = [monitor.status(now) for monitor in self._monitors]
        verdicts = self._sync.verdicts(statuses, self._slop_ns)
        for stream, (st, verdict) in enumerate(zip(statuses, verdicts)):
            stamps = self._sync.stamps[stream]
            values += [KeyValue(key=f"{st.name}.health", value=st.health.value),
                       KeyValue(key=f"{st.name}.level", value=verdict.level.name),
                       KeyValue(key=f"{st.name}.reason", value=verdict.reason),
                       KeyValue(key=f"{st.name}.stamp_source", value=stamps.source),
                       KeyValue(key=f"{st.name}.stamps", value=stamps.using),
                       KeyValue(key=f"{st.name}.stamp_fault", value=stamps.fault.value if stamps.fault else ""),
                       KeyValue(key=f"{st.name}.rate_hz", value=f"{st.rate_hz:.2f}"),
                       KeyValue(key=f"{st.name}.received", value=str(st.received)),
                       KeyValue(key=f"{st.name}.rejected", value=str(st.rejected)),
                       # frames lost before this node (stamp gaps of the periodic stream; an estimate)
                       KeyValue(key=f"{st.name}.missing_estimated", value=str(st.missing_estimated)),
                       KeyValue(key=f"{st.name}.sync_dropped", value=str(self._sync.dropped[stream])),
                       KeyValue(key=f"{st.name}.min_interval_violations",
                                value=str(self._sync.bound_violations[stream])),
                       KeyValue(key=f"{st.name}.max_lag_violations",
                                value=str(self._sync.lag_violations[stream])),
                       KeyValue(key=f"{st.name}.max_delay_violations",
                                value=str(self._sync.delay_violations[stream])),
                       # the longest receipt - stamp seen: what rgb_/tactile_max_delay_ms must cover
                       KeyValue(key=f"{st.name}.delay_max_ms", value=_ms(self._sync.max_delay_seen_ns[stream]))]
        level, message = summarize(verdicts)
        status.level = bytes([int(level)])
        status.message = message
        status.values = values
        array.status = [status]
        self._diag_pub.publish(array)

    def destroy_node(self) -> None:
        self._stop.set()
        self._out.close()
        self._worker.join(timeout=2.0)
        super().destroy_node()


def _ms(value_ns: int | None) -> str:
    return "" if value_ns is None else f"{value_ns / 1e6:.1f}"


def main(argv: Sequence[str] | None = None) -> int:
    run_node(list(sys.argv if argv is None else argv), SyncNode)
    return 0


if __name__ == "__main__":
    sys.exit(main())
