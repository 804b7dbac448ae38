"""skillformer-infer: per-skill progress and skill events for a task planner.

Input: ``skillformer_msgs/SyncedObservation`` from skillformer-sync (``input_mode: synced``), or the
three raw driver topics synchronized in this process with the same core synchronizer
(``input_mode: in_process``, a single-process deployment). Subscription callbacks only enqueue into a
bounded drop-oldest queue; one worker thread converts messages to arrays, runs the core
:class:`~skillformer_core.live.runtime.InferenceRuntime` (token cache, windows, event memory, skill tracking)
and publishes:

- ``/skill_progress`` (SkillProgress) every tick, for every skill of the task;
- ``/skill_events`` (SkillEvent) when an event is retained in memory;
- ``/diagnostics`` (DiagnosticArray): rates, sync spread, queue drops, latency, staleness, counters.

Services (under the node's namespace): ``~/reset_episode``, ``~/set_task``, ``~/set_active_skill``; and
the planner may publish the active skill on ``active_skill_topic`` (std_msgs/String).

Sets at another rate than the model was trained at are resampled to it (or refused, ``rate_adaptation``),
and /diagnostics shows the input rates against the trained rate. Fed by skillformer-sync, the node takes
the synchronizer's per-stream health from /diagnostics, so a stopped sensor is named, not all three.

Run: ``skillformer-infer --ros-args --params-file config/nodes/infer.yaml -p checkpoint:=DIR``

``skillformer-infer --lifecycle ...`` runs it as a managed (lifecycle) node: ``configure`` loads the
model and connects the topics, ``activate`` starts estimating and publishing, ``deactivate`` stops,
``cleanup`` releases the model (drive it with ``lifecycle_msgs/srv/ChangeState`` on
``~/change_state``, as any ROS 2 lifecycle manager does).
"""

from __future__ import annotations

import collections
import sys
import threading
import time
from dataclasses import dataclass
from typing import Any, Sequence

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup
from rclpy.lifecycle import LifecycleNode, LifecycleState, TransitionCallbackReturn
from rclpy.node import Node
from sensor_msgs.msg import CompressedImage, Image
from std_msgs.msg import String

from skillformer_core.errors import SkillformerError
from skillformer_core.estimator.messages import event_fields, progress_fields
from skillformer_core.live.node_config import InferNodeConfig
from skillformer_core.live.gc_pauses import GcPauses, freeze_startup_objects
from skillformer_core.estimator.online import AHEAD_PER_STREAM, EventRecord, TickResult
from skillformer_core.sync.monitor import Health, Level, SequenceGaps, stream_verdict
from skillformer_core.live.queues import DropOldestQueue
from skillformer_core.live.runtime import EpisodeOrigin, InferenceRuntime
from skillformer_core.streams import STREAMS
from skillformer_msgs.msg import SkillEvent, SkillProgress, SyncedObservation
from skillformer_msgs.srv import ResetEpisode, SetActiveSkill, SetTask

from .conversions import (
    check_image_msg,
    fill_message,
    image_msg_to_rgb,
    stamp_to_ns,
    synced_members,
)
from .node_process import run_node
from .params import ConfigParameters
from .qos import event_qos, output_qos, progress_qos, sensor_input_qos, synced_qos

__all__ = ["InferNode", "LifecycleInferNode", "main"]



@dataclass(frozen=True)
class _Observation:
    members: tuple[Any, Any, Any]  # Image | CompressedImage per stream
    stamps_ns: tuple[int, int, int]
    spread_ns: int
    received_s: float  # monotonic receive time of the set (end-to-end latency)


class _InferShell:
    """What both node kinds do: messages -> arrays -> InferenceRuntime -> messages (``self`` is the Node).

    :meth:`_setup` loads the model and creates every publisher, subscription, service and timer;
    :meth:`_teardown` destroys them. ``_active`` gates estimating and publishing (a lifecycle node's
    ``activate`` / ``deactivate``; a plain node is active from the start).
    """

    config: InferNodeConfig
    runtime: InferenceRuntime
    _active = False

    def _declare(self) -> None:
        self._params = ConfigParameters(self, InferNodeConfig)  # type: ignore[arg-type]
        self.config = self._params.config

    def _setup(self) -> None:
        cfg = self.config
        self._entities: list[Any] = []
        self.runtime = InferenceRuntime.load(cfg.checkpoint, cfg.task, device=cfg.device,
                                             num_threads=cfg.num_threads, stale_after_s=cfg.stale_after_s,
                                             precision=cfg.precision, rate_adaptation=cfg.rate_adaptation,
                                             trained_rate_hz=cfg.trained_tick_rate_hz or None,
                                             rate_tolerance=cfg.rate_tolerance, min_rate_ratio=cfg.min_rate_ratio,
                                             engine=cfg.engine, onnx_cache_dir=cfg.onnx_cache_dir or None)
        self._passthrough = cfg.passthrough_encodings
        # The side lane: in_process frames to encode ahead of their set (never ahead of a waiting set).
        self._queue: DropOldestQueue[_Observation] = DropOldestQueue(cfg.queue_size, side_size=8)
        self._encode_ahead = cfg.encode_ahead and cfg.input_mode == "in_process"
        # Per stream, (message, its frame) converted for encode_ahead, so that the set passes that array.
        self._ahead_frames: tuple[collections.deque[tuple[Any, Any]], ...] = tuple(
            collections.deque(maxlen=AHEAD_PER_STREAM) for _ in STREAMS)
        self._used_stamps = [-1, -1, -1]  # member stamps of the last set estimated
        self._progress_pub = self._keep(self.create_publisher(SkillProgress, cfg.progress_topic, progress_qos()))
        self._event_pub = self._keep(self.create_publisher(SkillEvent, cfg.events_topic, event_qos()))
        self._diag_pub = self._keep(self.create_publisher(DiagnosticArray, "/diagnostics", output_qos()))
        self._last_spread_ms = 0.0
        self._last_e2e_ms = 0.0
        self._published = 0
        self._stale_reported: tuple[str, ...] = ()
        self._episode_logged = 0
        self._forward_jumps_logged = 0
        self._synced_sequence = SequenceGaps()  # sets lost on the way from skillformer-sync

        self._rate_logged = ""
        self._stamp_logged = [False, False, False]
        inputs = MutuallyExclusiveCallbackGroup()
        if cfg.input_mode == "synced":
            self._topics = (cfg.synced_topic,) * 3
            self._keep(self.create_subscription(SyncedObservation, cfg.synced_topic, self._on_synced,
                                                synced_qos(), callback_group=inputs))
            if cfg.upstream_status:
                self._keep(self.create_subscription(DiagnosticArray, "/diagnostics", self._on_upstream, 10,
                                                    callback_group=inputs))
            self._sync = None
        else:
            sync_cfg = cfg.sync_config()
            self._topics = (sync_cfg.rgb_topic, sync_cfg.tactile_left_topic, sync_cfg.tactile_right_topic)
            self._sync = sync_cfg.make_synchronizer()
            transports = (cfg.rgb_transport, cfg.tactile_transport, cfg.tactile_transport)
            for stream, (topic, transport) in enumerate(zip(self._topics, transports)):
                qos = sensor_input_qos(sync_cfg.reliabilities[stream])
                self._keep(self.create_subscription(CompressedImage if transport == "compressed" else Image, topic,
                                                    lambda msg, s=stream: self._on_member(s, msg), qos,
                                                    callback_group=inputs))
            if self._sync.clock_release != "off":  # the clock releases held sets between arrivals too
                self._keep(self.create_timer(cfg.release_period_ms / 1e3, self._on_release_timer,
                                             callback_group=inputs))
        control = MutuallyExclusiveCallbackGroup()
        self._keep(self.create_subscription(String, cfg.active_skill_topic, self._on_active_skill, 10,
                                            callback_group=control))
        self._keep(self.create_service(ResetEpisode, "~/reset_episode", self._srv_reset, callback_group=control))
        self._keep(self.create_service(SetTask, "~/set_task", self._srv_set_task, callback_group=control))
        self._keep(self.create_service(SetActiveSkill, "~/set_active_skill", self._srv_set_active,
                                       callback_group=control))
        self._keep(self.create_timer(cfg.diagnostics_period_s, self._publish_diagnostics, callback_group=control))

        if cfg.gc_freeze:  # the model, torch and rclpy are never walked by a full collection again
            freeze_startup_objects()
        self._gc = GcPauses().start()  # the running node's collections (not the one freezing did)
        self._stop = threading.Event()
        self._worker = threading.Thread(target=self._run_worker, name="skillformer_infer", daemon=True)
        self._worker.start()
        task = self.runtime.task
        self.get_logger().info(
            f"task {task.name} ({task.num_skills} skills, K={self.runtime.estimator.memory.capacity}) from "
            f"{cfg.checkpoint} (engine {cfg.engine}), trained at {self.runtime.trained_rate.describe()}; "
            f"input {cfg.input_mode}; "
            f"publishing {cfg.progress_topic}, {cfg.events_topic}; "
            "episode 0 began at node start with empty event memory (events before this start are unknown)"
        )

    def _keep(self, entity: Any) -> Any:
        self._entities.append(entity)
        return entity

    def _teardown(self) -> None:
        """Stop the worker and destroy what :meth:`_setup` created (the model goes with the runtime)."""
        self._active = False
        stop = getattr(self, "_stop", None)
        if stop is None:
            return
        stop.set()
        self._queue.close()
        self._worker.join(timeout=5.0)
        self._gc.stop()
        for entity in reversed(self._entities):
            kind = type(entity).__name__
            destroy = {"Subscription": self.destroy_subscription, "Service": self.destroy_service,
                       "Timer": self.destroy_timer}.get(kind, self.destroy_publisher)
            try:
                destroy(entity)
            except Exception:  # noqa: BLE001 - already gone at shutdown
                pass
        self._entities.clear()
        del self._stop
        del self.runtime

    # ---------------------------------------------------------------- callbacks: enqueue only
    def _on_synced(self, msg: SyncedObservation) -> None:
        if not self._active:
            return
        now = time.monotonic()
        self._synced_sequence.observe(int(msg.sequence))
        try:
            members = synced_members(msg)
            for stream, member in enumerate(members):
                check_image_msg(member, f"{self._topics[0]}.{STREAMS[stream]}", passthrough=self._passthrough[stream])
        except SkillformerError as exc:
            self.runtime.reject("rgb", str(exc))
            self.get_logger().warning(f"dropping bad observation: {exc}", throttle_duration_sec=2.0)
            return
        for name in STREAMS:
            self.runtime.record(name, now)
        stamps = tuple(int(s) for s in msg.stamps_ns)
        self.runtime.observe_set(stamps)
        self._queue.put(_Observation(members, stamps, int(msg.spread_ns), now))  # type: ignore[arg-type]

    def _on_upstream(self, msg: DiagnosticArray) -> None:
        """skillformer-sync's per-stream health, to name the stream that stopped when the sets stop."""
        for status in msg.status:
            if status.name != self.config.upstream_status:
                continue
            values = {kv.key: kv.value for kv in status.values}
            health = {}
            for name in STREAMS:
                try:
                    health[name] = Health(values.get(f"{name}.health", ""))
                except ValueError:
                    continue
            self.runtime.set_upstream(health, time.monotonic(), status.name.split(":")[0])

    def _on_member(self, stream: int, msg: Image | CompressedImage) -> None:
        if not self._active:
            return
        now = time.monotonic()
        receipt_ns = self.get_clock().now().nanoseconds
        try:
            check_image_msg(msg, self._topics[stream], passthrough=self._passthrough[stream])
        except SkillformerError as exc:
            self.runtime.reject(STREAMS[stream], str(exc))
            self.get_logger().warning(f"dropping bad message: {exc}", throttle_duration_sec=2.0)
            return
        assert self._sync is not None
        # A backward stamp jump restarts the synchronizer here and the episode in the runtime.
        sets = self._sync.add_message(stream, stamp_to_ns(msg.header.stamp), receipt_ns, msg)
        self.runtime.record(STREAMS[stream], now, self._sync.gap_stamps()[stream])
        self._enqueue_sets(sets, now)
        if self._encode_ahead and not any(member is msg for synced in sets for member in synced.payloads):
            # It waits in the synchronizer: encode it meanwhile (stamped as the sets' members are).
            self._queue.put_side((stream, self._sync.last_stamps()[stream], msg))
        stamps = self._sync.stamps[stream]
        if not self._stamp_logged[stream] and (stamps.fallback or stamps.broken):
            self._stamp_logged[stream] = True
            self.get_logger().warning(f"{self._topics[stream]}: {stamps.note}")

    def _enqueue_sets(self, sets: Any, now: float) -> None:
        for synced in sets:
            self.runtime.observe_set(synced.stamps_ns)
            self._queue.put(_Observation(tuple(synced.payloads), tuple(synced.stamps_ns),  # type: ignore[arg-type]
                                         int(synced.spread_ns), now))

    def _on_release_timer(self) -> None:
        """in_process with a receipt delay bound: the clock proves held sets optimal between arrivals (the
        same callback group as the sensor callbacks, so the synchronizer is never entered twice)."""
        if not self._active or self._sync is None or not self._sync.waiting:
            return
        self._enqueue_sets(self._sync.advance(self.get_clock().now().nanoseconds), time.monotonic())

    def _on_active_skill(self, msg: String) -> None:
        try:
            previous = self.runtime.set_active(msg.data)
        except SkillformerError as exc:
            self.get_logger().warning(f"ignoring active skill from the planner: {exc}")
            return
        self.get_logger().info(f"planner: active skill {previous!r} -> {msg.data!r}")

    # ---------------------------------------------------------------- worker
    def _run_worker(self) -> None:
        while not self._stop.is_set():
            got = self._queue.get_any(timeout_s=0.1)
            if got is None:
                continue
            if not self._active:
                continue  # a lifecycle node deactivated meanwhile: nothing is estimated or published
            item, ahead = got
            if ahead:
                self._encode_member(*item)
                continue
            try:
                self._process(item)
            except SkillformerError as exc:
                self.runtime.reject("rgb", str(exc))
                self.get_logger().warning(f"dropping observation: {exc}", throttle_duration_sec=2.0)
            except Exception as exc:  # noqa: BLE001 - one bad tick must never kill the node
                if self._stop.is_set():
                    return
                self.runtime.reject("rgb", f"{type(exc).__name__}: {exc}")
                self.get_logger().error(f"tick failed, dropped: {type(exc).__name__}: {exc}",
                                        throttle_duration_sec=2.0)

    def _frame(self, stream: int, msg: Any) -> Any:
        """A member message as the encoder's input array (the one encoded ahead, if it was)."""
        for given, frame in self._ahead_frames[stream]:
            if given is msg:
                return frame
        est = self.runtime.estimator
        size = est.rgb_size if stream == 0 else est.tactile_size
        return image_msg_to_rgb(msg, size=size, where=f"{self._topics[stream]}", passthrough=self._passthrough[stream])

    def _encode_member(self, stream: int, stamp_ns: int | None, msg: Any) -> None:
        """Encode a frame that waits in the synchronizer (a frame of a set already estimated is skipped).
        A frame that fails here is left for its set, which reports it (or never uses it)."""
        if stamp_ns is None or stamp_ns <= self._used_stamps[stream]:
            return
        try:
            frame = self._frame(stream, msg)
            if self.runtime.encode_ahead(STREAMS[stream], frame):
                self._ahead_frames[stream].append((msg, frame))
        except Exception:  # noqa: BLE001 - only a saving; the set's own tick converts and reports
            return

    def _process(self, obs: _Observation) -> None:
        frames = [self._frame(i, member) for i, member in enumerate(obs.members)]
        self._used_stamps = list(obs.stamps_ns)
        # Freshness is judged when the set arrived: a complete set is supported even if it waited in the queue.
        results = self.runtime.process_ticks(frames[0], frames[1], frames[2], obs.stamps_ns, now_s=obs.received_s)
        self._log_clock_events()
        # None: an input is stale, the set fell between two trained-rate ticks, or the rate is refused;
        # two or more: the input is slower than the trained rate and this set is held for each tick.
        for result in results:
            self._last_spread_ms = obs.spread_ns / 1e6
            self._progress_pub.publish(self._progress_msg(result, obs))
            if result.event is not None:
                self._event_pub.publish(self._event_msg(result.event))
            self._published += 1
        if results:
            self._last_e2e_ms = (time.monotonic() - obs.received_s) * 1e3

    def _log_clock_events(self) -> None:
        """Say in the log what the runtime did about the stamps (it is counted on /diagnostics too)."""
        if self.runtime.episode != self._episode_logged:
            self._episode_logged = self.runtime.episode
            if self.runtime.episode_origin is EpisodeOrigin.CLOCK_JUMP:
                self.get_logger().warning(
                    f"stamps jumped backwards: new episode {self.runtime.episode} with empty event memory")
        rate_note = self.runtime.resampler.note
        if rate_note != self._rate_logged:
            self._rate_logged = rate_note
            if rate_note:
                self.get_logger().warning(rate_note)
        jumps = self.runtime.counters.clock_jumps_forward
        if jumps != self._forward_jumps_logged:
            self._forward_jumps_logged = jumps
            self.get_logger().warning(f"stamps jumped forward ({jumps} so far); the episode continues")

    # ---------------------------------------------------------------- core results -> messages
    def _progress_msg(self, result: TickResult, obs: _Observation) -> SkillProgress:
        return fill_message(SkillProgress(), progress_fields(
            self.runtime.task, result.tick, result.stamp_ns, result.progress, result.active_skill_index,
            result.active_source, result.memory_size, self.runtime.estimator.memory.capacity, result.latency_ms,
            obs.spread_ns / 1e6, frame_id=getattr(obs.members[0].header, "frame_id", "")))

    def _event_msg(self, event: EventRecord) -> SkillEvent:
        return fill_message(SkillEvent(), event_fields(self.runtime.task, event))

    # ---------------------------------------------------------------- services
    def _srv_reset(self, req: ResetEpisode.Request, res: ResetEpisode.Response) -> ResetEpisode.Response:
        try:
            res.cleared_events = self.runtime.reset(req.start_skill or None)
            self._queue.clear()
            res.success, res.message = True, f"new episode from {req.start_skill or self.runtime.task.start!r}"
        except SkillformerError as exc:
            res.success, res.message = False, str(exc)
        self.get_logger().info(f"reset_episode: {res.message}")
        return res

    def _srv_set_task(self, req: SetTask.Request, res: SetTask.Response) -> SetTask.Response:
        try:
            task = self.runtime.set_task(req.task)
            self._queue.clear()
            res.success, res.message, res.skill_names = True, f"task {task.name}", list(task.skill_names)
        except SkillformerError as exc:
            res.success, res.message = False, str(exc)
        self.get_logger().info(f"set_task: {res.message}")
        return res

    def _srv_set_active(self, req: SetActiveSkill.Request,
                        res: SetActiveSkill.Response) -> SetActiveSkill.Response:
        try:
            res.previous_skill = self.runtime.set_active(req.skill) or ""
            res.success, res.message = True, f"active skill {req.skill!r}"
        except SkillformerError as exc:
            res.success, res.message = False, str(exc)
        return res

    # ---------------------------------------------------------------- diagnostics
    def _publish_diagnostics(self) -> None:
        try:
            self._publish_diagnostics_unsafe()
        except Exception as exc:  # noqa: BLE001 - diagnostics must never take the node down
            self.get_logger().error(f"could not publish diagnostics: {type(exc).__name__}: {exc}",
                                    throttle_duration_sec=5.0)

    def _publish_diagnostics_unsafe(self) -> None:
        now = time.monotonic()
        status = self.runtime.status(now)
        diag = DiagnosticStatus(name=f"{self.get_name()}: inference", hardware_id="umi_tac")
        level, message = self._summary(status)
        diag.level = bytes([int(level)])
        diag.message = message
        stale = status.stale_streams
        if stale != self._stale_reported:
            # rclpy ties a severity to each call site, hence two calls rather than a chosen function.
            if stale:
                self.get_logger().warning(message)
            else:
                self.get_logger().info("all inputs fresh again, progress resumed")
            self._stale_reported = stale
        c = status.counters
        trained = status.trained_rate
        values = {
            "task": status.task,
            "active_skill": status.active_skill or "",
            "active_source": status.active_source,
            "memory": f"{status.memory_size}/{status.memory_capacity}",
            "ticks": c.ticks, "episode_ticks": c.episode_ticks, "published": self._published,
            "events": c.events, "events_recovered": c.events_recovered, "bad_inputs": c.bad_inputs,
            "clock_resets": c.clock_resets,
            "clock_jumps_forward": c.clock_jumps_forward, "resets": c.resets, "stale_skipped": c.stale_skipped,
            "episode": status.episode, "episode_origin": status.episode_origin.value,
            "observations_received": self._queue.total_put,
            "synced_missing": self._synced_sequence.missing,
            "queue_drops": self._queue.dropped, "queue_len": len(self._queue),
            "latency_ms_p50": f"{status.latency_ms_p50:.2f}", "latency_ms_p99": f"{status.latency_ms_p99:.2f}",
            "end_to_end_ms_last": f"{self._last_e2e_ms:.2f}", "sync_spread_ms_last": f"{self._last_spread_ms:.2f}",
            # input rates against the rate the model's windows were trained at
            "trained_rate_hz": f"{trained.rate_hz:.2f}" if trained else "",
            "trained_rate_source": trained.source if trained else "",
            "input_rate_hz": "" if status.input_rate_hz is None else f"{status.input_rate_hz:.2f}",
            "rate_state": status.rate_state, "rate_adaptation": self.config.rate_adaptation,
            "rate_note": status.rate_note,
            "rate_repeated": c.rate_repeated, "rate_skipped": c.rate_skipped, "rate_refused": c.rate_refused,
            "encoded_ahead": c.encoded_ahead, "encoded_ahead_used": c.encoded_ahead_used,
            **self._gc.stats().diagnostic_values(),
        }
        for s in status.streams:
            values[f"{s.name}.health"] = s.health.value
            values[f"{s.name}.rate_hz"] = f"{s.rate_hz:.2f}"
            values[f"{s.name}.rejected"] = s.rejected
            if s.judged_by:
                values[f"{s.name}.judged_by"] = s.judged_by
        if self._sync is not None:  # in_process: this node sees every sensor frame
            values["clock_release"] = self._sync.clock_release
            for s in status.streams:
                values[f"{s.name}.received"] = s.received
                values[f"{s.name}.missing_estimated"] = s.missing_estimated
            for name, dropped, stamps, delay_ns in zip(STREAMS, self._sync.dropped, self._sync.stamps,
                                                       self._sync.max_delay_seen_ns):
                values[f"{name}.sync_dropped"] = dropped
                # the longest receipt - stamp seen: what rgb_/tactile_max_delay_ms must cover
                values[f"{name}.delay_max_ms"] = "" if delay_ns is None else f"{delay_ns / 1e6:.1f}"
                values[f"{name}.stamps"] = stamps.using
                values[f"{name}.stamp_fault"] = stamps.fault.value if stamps.fault else ""
        diag.values = [KeyValue(key=k, value=str(v)) for k, v in values.items()]
        array = DiagnosticArray()
        array.header.stamp = self.get_clock().now().to_msg()
        array.status = [diag]
        self._diag_pub.publish(array)

    def _summary(self, status: Any) -> tuple[Level, str]:
        """Level and message (:meth:`RuntimeStatus.diagnostic`), the streams judged as skillformer-sync
        judges them when this node synchronizes itself."""
        if self._sync is not None:  # in_process: every stream judged as skillformer-sync judges it
            verdicts = self._sync.verdicts(list(status.streams), self.config.slop_ns)
        else:  # synced: the streams' health, where it came from skillformer-sync's own word
            verdicts = [stream_verdict(s) for s in status.streams]
        return status.diagnostic(verdicts, self._published)


class InferNode(_InferShell, Node):
    """The inference node, estimating and publishing from the start."""

    def __init__(self, node_name: str = "skillformer_infer", **kwargs: Any) -> None:
        super().__init__(node_name, **kwargs)
        self._declare()
        self._setup()
        self._active = True

    def destroy_node(self) -> None:
        self._teardown()
        super().destroy_node()


class LifecycleInferNode(_InferShell, LifecycleNode):
    """The inference node as a managed node: configure = load the model, activate = publish."""

    def __init__(self, node_name: str = "skillformer_infer", **kwargs: Any) -> None:
        super().__init__(node_name, **kwargs)
        self._declare()

    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        try:
            self._setup()
        except SkillformerError as exc:
            self.get_logger().error(f"configure failed: {exc}")
            return TransitionCallbackReturn.FAILURE
        return TransitionCallbackReturn.SUCCESS

    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._active = True
        self.get_logger().info("activated: estimating and publishing")
        return TransitionCallbackReturn.SUCCESS

    def on_deactivate(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._active = False
        self._queue.clear()
        self.get_logger().info("deactivated: no longer estimating or publishing")
        return TransitionCallbackReturn.SUCCESS

    def on_cleanup(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._teardown()
        return TransitionCallbackReturn.SUCCESS

    def on_shutdown(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._teardown()
        return TransitionCallbackReturn.SUCCESS

    def destroy_node(self) -> None:
        self._teardown()
        super().destroy_node()


def main(argv: Sequence[str] | None = None) -> int:
    args = list(sys.argv if argv is None else argv)
    # --lifecycle before --ros-args: a managed node (configure = load the model, activate = publish).
    ros_start = args.index("--ros-args") if "--ros-args" in args else len(args)
    lifecycle = "--lifecycle" in args[:ros_start]
    if lifecycle:
        args.remove("--lifecycle")
    try:
        # One executor thread (run_node's default spin). Its callbacks only enqueue (they never wait for a
        # tick: the runtime's sensor bookkeeping has a lock of its own), so one thread keeps up; rclpy's
        # MultiThreadedExecutor with two threads competed with the worker for the GIL and, with the
        # synchronizer in process, lost most sensor messages (`benchmarks/bench_pipeline.py`: blind search
        # 97 of 442 sets, compute p99 1.9 s; single-threaded: 442 of 442, p99 25 ms). The price: a set_task
        # call (which may embed a new task's skill names) holds up the sensor callbacks while it runs; the
        # switch starts a new episode anyway.
        run_node(args, LifecycleInferNode if lifecycle else InferNode)
    except SkillformerError as exc:
        print(f"skillformer-infer: error: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
