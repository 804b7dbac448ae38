"""What the inference node does, without ROS: load, estimate, watch the sensors, recover.

:class:`InferenceRuntime` owns the :class:`~skillformer_core.estimator.online.OnlineEstimator` (token cache,
windows, event memory, skill tracking) plus the deployment concerns the paper does not have:

- no annotations online: the active skill comes from the tracker, or from the planner's word;
- sensors stall: per-stream monitors say which input is stale; the node stops publishing progress it
  cannot support and resumes when data returns (it never invents frames);
- clocks jump: a stamp far behind the previous one (a bag played in a loop, a restarted driver) starts
  a new episode, because windows and memory from the old timeline would be meaningless; stamps that
  leap ahead of their arrival times (a host clock stepped forward) are counted and reported, and the
  episode goes on (the robot is still mid-task);
- restarts: every episode records why it began (:class:`EpisodeOrigin`); the first one began when the
  node started, so its event memory lacks anything that happened before, and the status says so;
- bad input: a malformed frame raises a typed error *before* any state changes, so the caller can
  log, count and drop it and the estimator is exactly as if the message never arrived;
- sensor rates: the windows count ticks, so sets arriving at another rate than the model was trained at
  are resampled to it (or refused) by :class:`~skillformer_core.sync.rates.TickResampler`, and the status says
  so (:meth:`InferenceRuntime.process_ticks`);
- culprits: fed synchronized sets, this runtime sees all three streams stop together when one stops; the
  synchronizer's own per-stream health (:meth:`InferenceRuntime.set_upstream`) then names the one.

The ROS node only converts messages to arrays, calls :meth:`InferenceRuntime.process`, and converts
the result back.
"""

from __future__ import annotations

import enum
import numbers
import threading
from dataclasses import dataclass, field
from pathlib import Path
from typing import Sequence

import numpy as np
import torch

from ..engine import check_engine, make_engine
from ..errors import ConfigError, ModelError
from ..images import as_rgb_uint8
from ..model import load_checkpoint
from ..model.checkpoint import LoadedCheckpoint
from ..sync.monitor import Health, Level, StreamMonitor, StreamStatus, StreamVerdict, is_backward_jump, summarize, with_upstream
from ..estimator.online import OnlineEstimator, TickResult, precision_dtypes
from ..sync.rates import TickResampler, TrainedRate, held_stamps, trained_tick_rate
from ..streams import STREAMS
from ..tasks import TaskSpec, checkpoint_task, resolve_task

__all__ = ["EpisodeOrigin", "RuntimeCounters", "RuntimeStatus", "InferenceRuntime", "resolve_task", "task_for"]


def task_for(checkpoint: LoadedCheckpoint, task: str | TaskSpec | None = None) -> TaskSpec:
    """``task`` (a built-in name or a task YAML path) checked against what ``checkpoint`` was trained on,
    or, when ``task`` is empty, the task graph stored in the checkpoint (:func:`~.tasks.checkpoint_task`);
    TaskError when they do not match."""
    vocabularies = {name: emb.skill_names for name, emb in checkpoint.skill_embeddings.items()}
    return checkpoint_task(checkpoint.metadata, vocabularies, task or None, source=f"checkpoint {checkpoint.path}")


class EpisodeOrigin(str, enum.Enum):
    """Why the current episode (windows, event memory, tracker) began empty."""

    NODE_START = "node_start"  # the runtime was created: a restarted node remembers no earlier event
    RESET = "reset"  # the planner asked for a new episode
    CLOCK_JUMP = "clock_jump"  # stamps jumped backwards: a new timeline
    TASK_SWITCH = "task_switch"  # the planner switched the task


@dataclass
class RuntimeCounters:
    ticks: int = 0  # ticks estimated since start
    episode_ticks: int = 0  # ticks since the current episode started
    bad_inputs: int = 0  # observations refused (malformed frame, bad stamps)
    clock_resets: int = 0  # episodes restarted because stamps jumped backwards
    clock_jumps_forward: int = 0  # stamps ran ahead of the receive clock by more than the tolerance
    resets: int = 0  # episodes restarted on request
    events: int = 0  # events retained since start
    events_recovered: int = 0  # of which not fired by the skill's own threshold (a successor's evidence, a plateau,
    #                            a revised conditional outcome)
    stale_skipped: int = 0  # observations not estimated because an input was stale
    rate_skipped: int = 0  # sets that became no tick: the input is faster than the trained rate
    rate_repeated: int = 0  # ticks that repeat a held set: the input is slower than the trained rate
    rate_refused: int = 0  # sets not estimated: the input rate is refused (rate_adaptation / too slow)
    encoded_ahead: int = 0  # member frames encoded as they arrived, before their set was complete
    encoded_ahead_used: int = 0  # member frames whose tick used the token encoded ahead


@dataclass(frozen=True)
class RuntimeStatus:
    task: str
    healthy: bool
    streams: tuple[StreamStatus, ...]
    active_skill: str | None
    active_source: str
    memory_size: int
    memory_capacity: int
    counters: RuntimeCounters
    latency_ms_p50: float
    latency_ms_p99: float
    #: Episodes begun since the runtime was created (0 = the one begun at node start) and why this one began.
    episode: int = 0
    episode_origin: EpisodeOrigin = EpisodeOrigin.NODE_START
    #: :meth:`InferenceRuntime.episode_note` at the time of the status ("" when nothing to say).
    episode_note: str = ""
    #: Human-readable state worth reporting: stale inputs, the rate note, then the episode note.
    messages: tuple[str, ...] = field(default_factory=tuple)
    #: The model's training tick rate (and its source), the measured set rate and the resampler's state.
    trained_rate: TrainedRate | None = None
    input_rate_hz: float | None = None
    rate_state: str = "measuring"
    #: TickResampler.note ("" while the input runs at the trained rate).
    rate_note: str = ""

    @property
    def stale_streams(self) -> tuple[str, ...]:
        """The inputs that are not fresh (stale, or never received), in stream order."""
        return tuple(s.name for s in self.streams if s.health is not Health.OK)

    def diagnostic(self, verdicts: Sequence[StreamVerdict], published: int) -> tuple[Level, str]:
        """The node's /diagnostics level and message: each culprit stream and why (``verdicts``, one per
        stream), then the rate note and the episode note.

        Stale input pauses progress: WARN while nothing has been published yet (start-up), ERROR once
        progress was published (a planner relied on it). A refused input rate is an ERROR, one running
        unadapted a WARN.
        """
        level, text = summarize(verdicts)
        parts: list[str] = []
        if self.stale_streams:
            level = max(level, Level.WARN if published == 0 else Level.ERROR)
            parts.append(f"stale input, progress paused: {text}")
        elif level is not Level.OK:
            parts.append(text)
        if self.rate_note:
            parts.append(self.rate_note)
            if self.rate_state == "refused":
                level = Level.ERROR
            elif self.rate_state == "unadapted":
                level = max(level, Level.WARN)
        if self.episode_note:
            parts.append(self.episode_note)
        return level, "; ".join(parts) if parts else "ok"


def _stamp(value: object) -> int:
    """One member stamp as an int; TypeError for a bool or a non-integral number."""
    if isinstance(value, bool) or not isinstance(value, numbers.Integral):
        raise TypeError(f"not an integer stamp: {value!r}")
    return int(value)


class InferenceRuntime:
    """Thread-safe facade over the online estimator for a live node (one worker calls :meth:`process`)."""

    def __init__(
        self,
        checkpoint: LoadedCheckpoint,
        task: TaskSpec,
        stream_names: Sequence[str] = STREAMS,
        device: str = "cpu",
        stale_after_s: float = 0.5,
        clock_jump_tolerance_s: float = 0.5,
        precision: str = "fp32",
        rate_adaptation: str = "resample",
        trained_rate_hz: float | None = None,
        rate_tolerance: float = 0.1,
        min_rate_ratio: float = 0.5,
        engine: str = "torch",
        onnx_cache_dir: str | Path | None = None,
    ) -> None:
        self.checkpoint = checkpoint
        self.device = device
        self.precision = precision
        self._dtypes = precision_dtypes(precision)
        check_engine(engine, device, precision)
        # One engine for the runtime's life: a task switch only adds the fusion graph of its skill count.
        self.engine_name = engine
        self.engine = make_engine(engine, checkpoint.model, checkpoint.path, onnx_cache_dir or None)
        # Two locks: ``_lock`` guards the estimator and episode state and is held for a whole tick's
        # compute; ``_health_lock`` guards only the stream monitors (and the bad-input count), so that
        # the subscription callbacks' record()/reject() never wait for a tick in progress (they used to
        # share ``_lock``: in-process synchronization then starved the sensor callbacks). Order: _lock may
        # take _health_lock, never the reverse.
        self._lock = threading.RLock()
        self._health_lock = threading.Lock()
        self._jump_ns = int(clock_jump_tolerance_s * 1e9)
        self.monitors = {name: StreamMonitor(name, stale_after_s=stale_after_s) for name in stream_names}
        self.counters = RuntimeCounters()
        self._latencies: list[float] = []
        self._last_stamp_ns: int | None = None
        self._last_received_s: float | None = None
        self.estimator = self._make_estimator(task)
        self.episode = 0
        self.episode_origin = EpisodeOrigin.NODE_START
        self.trained_rate = trained_tick_rate(checkpoint.metadata, trained_rate_hz)
        # A checkpoint that does not record its rate gives no grounds to resample: its sets are used as
        # they come (the diagnostics still show the input rate against the assumed one).
        adaptation = "off" if self.trained_rate.source == "assumed" else rate_adaptation
        self.resampler = TickResampler(self.trained_rate.rate_hz, mode=adaptation, tolerance=rate_tolerance,
                                       min_ratio=min_rate_ratio)
        self._upstream: dict[str, Health] = {}
        self._upstream_at: float | None = None
        self._upstream_name = ""

    @classmethod
    def load(cls, checkpoint_dir: str | Path, task: str | None = None, device: str = "cpu",
             num_threads: int | None = None,
             stream_names: Sequence[str] = STREAMS,
             stale_after_s: float = 0.5, precision: str = "fp32", rate_adaptation: str = "resample",
             trained_rate_hz: float | None = None, rate_tolerance: float = 0.1,
             min_rate_ratio: float = 0.5, engine: str = "torch",
             onnx_cache_dir: str | Path | None = None) -> "InferenceRuntime":
        """Load ``checkpoint_dir`` and run it with ``engine`` ("torch" or "onnxruntime", whose ONNX graphs
        are cached next to the checkpoint or in ``onnx_cache_dir``) on ``num_threads`` threads.

        ConfigError for an empty ``checkpoint_dir`` or invalid settings, EngineError where the engine cannot
        run the model, CheckpointError for a checkpoint that does not load, TaskError for a task it was not
        trained on."""
        if not str(checkpoint_dir):
            raise ConfigError("checkpoint must be set to a checkpoint directory")
        if num_threads is not None:
            torch.set_num_threads(num_threads)
        loaded = load_checkpoint(checkpoint_dir)
        # No task given: the one the checkpoint was trained on (its stored graph).
        return cls(loaded, task_for(loaded, task), stream_names=stream_names, device=device,
                   stale_after_s=stale_after_s, precision=precision, rate_adaptation=rate_adaptation,
                   trained_rate_hz=trained_rate_hz, rate_tolerance=rate_tolerance, min_rate_ratio=min_rate_ratio,
                   engine=engine, onnx_cache_dir=onnx_cache_dir)

    def _make_estimator(self, task: TaskSpec) -> OnlineEstimator:
        embeddings = self.checkpoint.embeddings_for(task)  # CheckpointError names the checkpoint and task
        fusion, encoders = self._dtypes
        if self.engine is not None:  # onnxruntime: float32 on the CPU (check_engine refused anything else)
            return OnlineEstimator(self.checkpoint.model, task, embeddings, engine=self.engine)
        return OnlineEstimator(self.checkpoint.model, task, embeddings, device=self.device, dtype=fusion,
                               encoder_dtype=encoders)

    # ------------------------------------------------------------------------------ properties
    @property
    def task(self) -> TaskSpec:
        return self.estimator.task

    # ------------------------------------------------------------------------------ sensor health
    def record(self, stream: str, now_s: float, stamp_ns: int | None = None) -> None:
        """A valid ``stream`` message arrived at ``now_s``; with its ``stamp_ns``, stamp gaps are counted.

        Never waits for a tick being estimated (safe to call from a subscription callback)."""
        with self._health_lock:
            self.monitors[stream].record(now_s, stamp_ns)

    def observe_set(self, stamps_ns: Sequence[int]) -> None:
        """A synchronized set arrived (before any queue that may drop it): the input rate is measured from
        arrivals, so sets dropped while the model is busy do not look like slow sensors. Never waits for a
        tick being estimated."""
        self.resampler.observe(max(int(s) for s in stamps_ns))

    def reject(self, stream: str, reason: str = "") -> None:
        """A bad ``stream`` message was dropped (``reason``: the error). Never waits for a tick being estimated."""
        with self._health_lock:
            self.monitors[stream].reject(reason)
            self.counters.bad_inputs += 1

    def set_upstream(self, health: dict[str, Health], now_s: float, judged_by: str) -> None:
        """The synchronizer's latest per-stream health (``judged_by``: its name), used by :meth:`status`
        to name the stream that stopped when the synchronized sets stop (for ``upstream_fresh_s``)."""
        with self._health_lock:
            self._upstream = {k: v for k, v in health.items() if k in self.monitors}
            self._upstream_at = now_s
            self._upstream_name = judged_by

    #: How long the upstream word counts (two of skillformer-sync's 1 s diagnostics periods, and a margin).
    upstream_fresh_s = 3.0

    def stale_streams(self, now_s: float) -> list[str]:
        with self._health_lock:
            return [name for name, mon in self.monitors.items() if mon.health(now_s) is not Health.OK]

    # ------------------------------------------------------------------------------ estimation
    def process(self, rgb: np.ndarray, tactile_left: np.ndarray, tactile_right: np.ndarray,
                stamps_ns: Sequence[int], now_s: float | None = None) -> TickResult | None:
        """:meth:`process_ticks`, returning the last tick's result (``None`` when no tick was estimated).

        With input at the trained rate a set is exactly one tick; where sets are resampled, a set that
        becomes two ticks returns only the second (a node wanting every tick calls :meth:`process_ticks`).
        """
        results = self.process_ticks(rgb, tactile_left, tactile_right, stamps_ns, now_s)
        return results[-1] if results else None

    def process_ticks(self, rgb: np.ndarray, tactile_left: np.ndarray, tactile_right: np.ndarray,
                      stamps_ns: Sequence[int], now_s: float | None = None) -> list[TickResult]:
        """Estimate the ticks one synchronized set becomes: usually one; none when an input is stale at
        ``now_s``, the set falls between two ticks of the trained rate, or the input rate is refused;
        two or more when the input is slower than the trained rate (the set is held, see :mod:`.rates`).

        ``now_s`` is the monotonic time the tick's data arrived; besides staleness it lets a forward
        clock jump be told from a pause (after a pause, stamps and arrival times advance together).
        Malformed frames (ImageError) or stamps that are not three non-negative integer stamps (ModelError,
        as :meth:`OnlineEstimator.step` for its own stamps) raise before any state changes; the estimator
        raises ModelError for non-finite progress.
        """
        frames = (as_rgb_uint8(rgb, "rgb"), as_rgb_uint8(tactile_left, "tactile_left"),
                  as_rgb_uint8(tactile_right, "tactile_right"))
        try:
            stamps = tuple(_stamp(s) for s in stamps_ns)
        except (TypeError, ValueError):
            stamps = ()
        if len(stamps) != 3 or min(stamps) < 0:
            raise ModelError(f"stamps_ns must be three non-negative integer stamps (ns), got {stamps_ns!r}")
        with self._lock:
            if now_s is not None and self.stale_streams(now_s):
                self.counters.stale_skipped += 1
                return []
            newest = max(stamps)
            backward = is_backward_jump(self._last_stamp_ns, newest, self._jump_ns)
            if backward:
                self.resampler.reset()
            refused_before = self.resampler.refused
            count = self.resampler.ticks_for(newest)
            if count == 0:
                if self.resampler.refused != refused_before:
                    self.counters.rate_refused += 1
                else:
                    self.counters.rate_skipped += 1
                return []
            self.counters.rate_repeated += count - 1
            if backward:
                self.counters.clock_resets += 1
                self._reset_locked(None, EpisodeOrigin.CLOCK_JUMP)
            elif now_s is not None and self._last_stamp_ns is not None and self._last_received_s is not None:
                # Stamps ran ahead of arrival by more than the tolerance and by more than the arrival gap
                # itself. The second condition keeps delivery jitter (a late set followed by a prompt
                # one after a gap) and faster-than-real-time playback from counting as a jump.
                ahead_ns = (newest - self._last_stamp_ns) - (now_s - self._last_received_s) * 1e9
                if ahead_ns > max(self._jump_ns, (now_s - self._last_received_s) * 1e9):
                    self.counters.clock_jumps_forward += 1
            results = []
            for k in range(count):  # a held set repeated: the same frames, its stamps + k ns (rates.held_stamps)
                result = self.estimator.step(*frames, held_stamps(stamps, k))
                self.counters.encoded_ahead_used += result.encoded_ahead
                self.counters.ticks += 1
                self.counters.episode_ticks += 1
                if result.event is not None:
                    self.counters.events += 1
                    self.counters.events_recovered += result.event.trigger != "threshold"
                self._latencies.append(result.latency_ms)
                results.append(result)
            self._last_stamp_ns = newest + count - 1
            self._last_received_s = now_s
            if len(self._latencies) > 2000:
                del self._latencies[:1000]
            return results

    def encode_ahead(self, stream: str, frame: np.ndarray) -> bool:
        """Encode one member frame as it arrives, before its set is complete
        (:meth:`OnlineEstimator.encode_ahead`): a later :meth:`process_ticks` given this very array
        does not encode it again, so a tick computes after its set completes only the last frame's
        encoding and the fusion. Returns whether it was encoded. ConfigError for an unknown ``stream``,
        ImageError for a frame that is not an RGB image."""
        with self._lock:
            done = self.estimator.encode_ahead(stream, frame)
            self.counters.encoded_ahead += done
            return done

    # ------------------------------------------------------------------------------ planner commands
    def _new_episode_locked(self, origin: EpisodeOrigin) -> None:
        self._last_stamp_ns = None
        self._last_received_s = None
        self.resampler.reset()
        self.counters.episode_ticks = 0
        self.episode += 1
        self.episode_origin = origin

    def _reset_locked(self, start_skill: str | None, origin: EpisodeOrigin) -> int:
        cleared = len(self.estimator.memory)
        self.estimator.reset(start_skill=start_skill)
        self._new_episode_locked(origin)
        return cleared

    def reset(self, start_skill: str | None = None) -> int:
        """New episode: clear windows, memory and tracker. Returns the number of discarded events.

        TaskError, with nothing changed, for a ``start_skill`` the task does not have."""
        with self._lock:
            if start_skill:
                self.task.index(start_skill)  # TaskError naming the task if unknown
            self.counters.resets += 1
            return self._reset_locked(start_skill or None, EpisodeOrigin.RESET)

    def set_task(self, name_or_path: str) -> TaskSpec:
        """Switch task (implies a reset). Raises TaskError / CheckpointError and keeps the old task.

        ``name_or_path``: a built-in name, a task YAML path, or the name of the checkpoint's own task;
        "" goes back to the checkpoint's own task."""
        task = task_for(self.checkpoint, name_or_path)
        estimator = self._make_estimator(task)
        with self._lock:
            self.estimator = estimator
            self._new_episode_locked(EpisodeOrigin.TASK_SWITCH)
            self.counters.resets += 1
        return task

    def set_active(self, skill: str | None) -> str | None:
        """The planner's word on the active skill (``None``/"": no skill is being executed).

        Tracking continues from the planner's skill at the next detected event. Returns the previous one.
        TaskError, with nothing changed, for a skill the task does not have.
        """
        with self._lock:
            if skill:
                self.task.index(skill)
            previous = self.estimator.tracker.active_name
            self.estimator.set_active(skill or None)
            return previous

    # ------------------------------------------------------------------------------ diagnostics
    def status(self, now_s: float) -> RuntimeStatus:
        with self._lock:
            with self._health_lock:
                streams = tuple(mon.status(now_s) for mon in self.monitors.values())
                counters = RuntimeCounters(**vars(self.counters))
                if self._upstream and self._upstream_at is not None \
                        and now_s - self._upstream_at <= self.upstream_fresh_s:
                    streams = with_upstream(streams, self._upstream, self._upstream_name)
            stale = [s.name for s in streams if s.health is not Health.OK]
            lat = np.asarray(self._latencies[-500:], dtype=np.float64)
            tracker = self.estimator.tracker
            messages = tuple(f"{s.name} is {s.health.value}" for s in streams if s.health is not Health.OK)
            rate_note = self.resampler.note
            if rate_note:
                messages += (rate_note,)
            note = self.episode_note()
            if note:
                messages += (note,)
            return RuntimeStatus(
                task=self.task.name,
                healthy=not stale,
                streams=streams,
                active_skill=tracker.active_name,
                active_source=tracker.source,
                memory_size=len(self.estimator.memory),
                memory_capacity=self.estimator.memory.capacity,
                counters=counters,
                latency_ms_p50=float(np.percentile(lat, 50)) if lat.size else 0.0,
                latency_ms_p99=float(np.percentile(lat, 99)) if lat.size else 0.0,
                episode=self.episode,
                episode_origin=self.episode_origin,
                episode_note=note,
                messages=messages,
                trained_rate=self.trained_rate,
                input_rate_hz=self.resampler.input_rate_hz,
                rate_state=self.resampler.state,
                rate_note=rate_note,
            )

    def episode_note(self) -> str:
        """What a planner should know about the current episode's memory ("" when nothing).

        Said while the memory is still empty: after a node (re)start, events of the episode that was
        running before are unknown; after a reset or clock jump, a new episode began from nothing.
        """
        with self._lock:
            if self.estimator.memory.capacity == 0 or len(self.estimator.memory) > 0:
                return ""
            if self.episode_origin is EpisodeOrigin.NODE_START:
                return "event memory empty since node start (events before the start are unknown)"
            if self.counters.episode_ticks == 0:
                return f"new episode ({self.episode_origin.value}) with empty event memory"
            return ""

