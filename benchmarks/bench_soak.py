"""Soak: skillformer-sync + skillformer-infer against fake UMI-Tac drivers for minutes; JSON + a table.

The drivers (``python -m skillformer_ros.fake_drivers``: D455 colour 640x480 rgb8 at 30 Hz, two GelSight
Mini 320x240 bgr8 at 25 Hz, default topics and QoS) and the two nodes (``config/nodes/*.yaml``, the
shipped ``checkpoints/cpu_lamp_replacement``) run as separate processes, as on the robot. This process is
the planner: it validates every ``/skill_progress`` and ``/skill_events`` message as it arrives, reads
``/diagnostics``, and samples each node's resident memory. It reports and checks:

- memory: RSS of each node over time, least-squares growth slope (MB/min) after a warm-up, and the
  growth over the second half of the run (mean of the minute at its middle vs the last minute). A
  process fills its allocator arenas and DDS sample buffers during the first minutes (the 921 KB camera
  frames: steps of ~10 MB) and then stays flat; a leak keeps growing, so it shows in the second half of
  any run long enough. The first-vs-last-minute change, start-up included, is reported as well;
- queues: the inference queue length, drop counters and the pipeline lag (progress arrival minus the
  newest sensor stamp of its tick) over time; a growing backlog anywhere shows up as growing lag;
- ticks: sets the drivers made possible (the fewer tactile frames of the two fingers) against progress
  messages received, and every loss the nodes count on /diagnostics (synchronizer drops, output queue
  drops, sets missing from the synchronizer's sequence, inference queue drops, stale skips, bad
  inputs); ``missed_beyond_counted`` is what is left (transport loss before the synchronizer, which no
  node can see, sets still queued, in flight), broken down by stage;
- messages: every field of every message against its definition (msg_schemas/msg/*.msg).

The exit status is 1 when a criterion fails. Run from the repository root (the other benchmarks'
convention; ``make soak`` does the 10-minute run)::

    .venv/bin/python benchmarks/bench_soak.py --minutes 10 --out artifacts/benchmarks/bench_soak.json

tests/ros/test_soak.py runs the same code for ~25 s with loose limits.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import signal
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np
import yaml

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from skillformer_core.errors import ConfigError  # noqa: E402
from skillformer_core.estimator.messages import progress_type_codes  # noqa: E402
from skillformer_core.live.node_config import InferNodeConfig, SyncNodeConfig, load_ros_params  # noqa: E402
from skillformer_core.tasks import ProgressType, TaskSpec, builtin_task  # noqa: E402

_NS_PER_S = 1_000_000_000
_RGB_FRAME_ID = "camera_color_optical_frame"  # what skillformer_ros.fake_drivers stamps on the camera


@dataclass(frozen=True)
class SoakConfig:
    """What to run."""

    seconds: float = 600.0
    checkpoint: Path = ROOT / "checkpoints" / "cpu_lamp_replacement"
    task: str = "lamp_replacement"
    rgb_size: tuple[int, int] = (640, 480)
    tactile_size: tuple[int, int] = (320, 240)
    rates_hz: tuple[float, float, float] = (30.0, 25.0, 25.0)
    sync_params: Path = ROOT / "config" / "nodes" / "sync.yaml"
    infer_params: Path = ROOT / "config" / "nodes" / "infer.yaml"
    #: extra -p overrides of skillformer-infer (e.g. {"num_threads": 1})
    infer_overrides: dict[str, Any] = field(default_factory=dict)
    #: extra -p overrides of skillformer-sync (e.g. {"sync_policy": "latest", "rgb_max_delay_ms": 5.0});
    #: with ``in_process`` they go to skillformer-infer, which then synchronizes
    sync_overrides: dict[str, Any] = field(default_factory=dict)
    #: no skillformer-sync: skillformer-infer subscribes to the drivers itself (``input_mode: in_process``)
    in_process: bool = False
    #: the drivers in issue #16's form: each GelSight stamped at publish time, uniformly this many ms
    #: (low, high) after its capture on its own phase, and this share of tactile frames lost; None: every
    #: stream stamped at capture and published at once, nothing lost
    tactile_publish_delay_ms: tuple[float, float] | None = None
    tactile_drop: float = 0.0
    #: RSS / diagnostics sampling period, and the start-up time left out of the memory slope
    sample_period_s: float = 5.0
    warmup_s: float = 30.0
    #: the "first / last minute" windows (shorter runs use a quarter of the measured span)
    window_s: float = 60.0
    #: after the drivers stop: time for the pipeline to drain and final diagnostics to arrive
    drain_s: float = 3.0
    startup_timeout_s: float = 120.0

    def __post_init__(self) -> None:
        if self.seconds <= 0 or self.sample_period_s <= 0 or self.warmup_s < 0 or self.drain_s < 0:
            raise ValueError(f"invalid soak timing: {self}")


@dataclass(frozen=True)
class SoakLimits:
    """Pass criteria (defaults: the 10-minute benchmark)."""

    max_rss_slope_mb_per_min: float = 1.0
    max_rss_delta_mb: float = 10.0
    max_lag_growth_ms: float = 250.0
    #: ticks lost inside the pipeline beyond those the nodes count (missed_beyond_counted less the
    #: driver-to-synchronizer transport loss, which no node can see): an absolute allowance for sets
    #: still queued or in flight at the end, plus a fraction of the expected ticks
    max_missed_ticks: int = 5
    max_missed_fraction: float = 0.001
    #: progress flows at all; the fraction itself is a capacity figure (reported, not a reliability criterion)
    min_published_fraction: float = 0.05
    max_invalid_messages: int = 0


# ---------------------------------------------------------------------------------------------------
# Message validation (pure: works on any object with the message's attributes)
# ---------------------------------------------------------------------------------------------------


def _stamp_ns(stamp: Any) -> int:
    return int(stamp.sec) * _NS_PER_S + int(stamp.nanosec)


def _finite(x: float) -> bool:
    return math.isfinite(float(x))


class MessageValidator:
    """Checks every SkillProgress / SkillEvent against its definition and the task; keeps only counts,
    the first violations and the per-tick facts the cross-checks need (memory stays bounded per tick)."""

    def __init__(self, task: TaskSpec, slop_ms: float, max_kept: int = 20) -> None:
        self.task = task
        self.names = list(task.skill_names)
        self.codes = progress_type_codes(task)
        self.thresholds = [float(t) for t in task.thresholds()]
        self.conditional = [s.progress_type is ProgressType.CONDITIONAL for s in task.skills]
        self.slop_ms = slop_ms
        self.max_kept = max_kept
        self.progress_count = self.event_count = 0
        self.invalid_progress = self.invalid_events = 0
        self.violations: list[str] = []
        self.negative_non_conditional = 0  # informative: the msg documents [0, 1] targets, not a clamp
        self.capacity: int | None = None
        self._last_tick: int | None = None
        self._last_stamp: int | None = None
        self._last_memory = 0
        self._last_event_stamp: int | None = None
        self.active_at_tick: dict[int, int] = {}  # tick -> active skill index (for the event cross-check)
        self.event_ticks: list[tuple[int, int]] = []  # (tick, skill_index)

    def _fail(self, kind: str, problems: list[str], where: str) -> None:
        if kind == "progress":
            self.invalid_progress += 1
        else:
            self.invalid_events += 1
        if len(self.violations) < self.max_kept:
            self.violations.append(f"{where}: " + "; ".join(problems))

    def progress(self, msg: Any) -> None:
        self.progress_count += 1
        p: list[str] = []
        n = len(self.names)
        stamp, tick = _stamp_ns(msg.header.stamp), int(msg.tick)
        if msg.task != self.task.name:
            p.append(f"task {msg.task!r} != {self.task.name!r}")
        if list(msg.skill_names) != self.names:
            p.append(f"skill_names {list(msg.skill_names)} != task vocabulary")
        lengths = (len(msg.progress), len(msg.progress_types), len(msg.event_thresholds))
        if lengths != (n, n, n):
            p.append(f"progress/progress_types/event_thresholds lengths {lengths}, expected {n} each")
        values = [float(v) for v in msg.progress]
        if not all(_finite(v) and -1.0 <= v <= 1.0 for v in values):
            p.append(f"progress not finite in [-1, 1]: {values}")
        self.negative_non_conditional += sum(1 for v, c in zip(values, self.conditional) if v < 0 and not c)
        if list(msg.progress_types) != self.codes:
            p.append(f"progress_types {list(msg.progress_types)} != {self.codes}")
        if any(abs(float(a) - b) > 1e-6 for a, b in zip(msg.event_thresholds, self.thresholds)):
            p.append(f"event_thresholds {list(msg.event_thresholds)} != {self.thresholds}")
        idx = int(msg.active_skill_index)
        if idx == -1:
            if msg.active_skill != "":
                p.append(f"active_skill {msg.active_skill!r} with index -1")
        elif not 0 <= idx < n or self.names[idx] != msg.active_skill:
            p.append(f"active_skill {msg.active_skill!r} does not match index {idx}")
        if msg.active_source not in (msg.ACTIVE_FROM_TRACKER, msg.ACTIVE_FROM_PLANNER):
            p.append(f"active_source {msg.active_source}")
        if self.capacity is None:
            self.capacity = int(msg.memory_capacity)
        if int(msg.memory_capacity) != self.capacity:
            p.append(f"memory_capacity changed {self.capacity} -> {msg.memory_capacity}")
        if not 0 <= int(msg.memory_size) <= int(msg.memory_capacity):
            p.append(f"memory_size {msg.memory_size} outside [0, {msg.memory_capacity}]")
        if not (_finite(msg.latency_ms) and msg.latency_ms > 0):
            p.append(f"latency_ms {msg.latency_ms}")
        if not (_finite(msg.sync_spread_ms) and 0 <= msg.sync_spread_ms <= self.slop_ms + 1e-3):
            p.append(f"sync_spread_ms {msg.sync_spread_ms} outside [0, slop {self.slop_ms}]")
        if msg.header.frame_id != _RGB_FRAME_ID:
            p.append(f"frame_id {msg.header.frame_id!r} != {_RGB_FRAME_ID!r}")
        # One episode, nothing lost on the way to the planner: ticks consecutive, stamps increasing,
        # the LastK memory never shrinks.
        if self._last_tick is not None and tick != self._last_tick + 1:
            p.append(f"tick {tick} after {self._last_tick} (a lost message or an unexpected new episode)")
        if self._last_stamp is not None and stamp <= self._last_stamp:
            p.append(f"stamp {stamp} not after the previous {self._last_stamp}")
        if int(msg.memory_size) < self._last_memory:
            p.append(f"memory_size fell {self._last_memory} -> {msg.memory_size} within the episode")
        self._last_tick, self._last_stamp, self._last_memory = tick, stamp, int(msg.memory_size)
        self.active_at_tick[tick] = idx
        if p:
            self._fail("progress", p, f"progress tick {tick}")

    def event(self, msg: Any) -> None:
        self.event_count += 1
        p: list[str] = []
        n = len(self.names)
        idx = int(msg.skill_index)
        if msg.task != self.task.name:
            p.append(f"task {msg.task!r}")
        if not 0 <= idx < n or self.names[idx] != msg.skill:
            p.append(f"skill {msg.skill!r} does not match index {idx}")
        else:
            if msg.outcome not in (1, -1) or (msg.outcome == -1 and not self.conditional[idx]):
                p.append(f"outcome {msg.outcome} for a {self.task.skills[idx].progress_type.value} skill")
            if abs(float(msg.threshold) - self.thresholds[idx]) > 1e-6:
                p.append(f"threshold {msg.threshold} != {self.thresholds[idx]}")
            triggers = (msg.TRIGGER_THRESHOLD, msg.TRIGGER_SUCCESSOR, msg.TRIGGER_PLATEAU, msg.TRIGGER_REVISION)
            if msg.trigger not in triggers:
                p.append(f"trigger {msg.trigger!r} not one of {triggers}")
            elif not _finite(msg.progress):
                p.append(f"progress {msg.progress} not finite")
            elif msg.trigger == msg.TRIGGER_THRESHOLD and abs(float(msg.progress)) < float(msg.threshold) - 1e-6:
                # (a recovered event -- successor evidence, a plateau -- carries the ended skill's own
                # progress, below its threshold by design)
                p.append(f"|progress| {msg.progress} below its threshold {msg.threshold}")
            if self.conditional[idx] and msg.outcome * float(msg.progress) < 0:
                p.append(f"outcome {msg.outcome} disagrees with the sign of progress {msg.progress}")
        start, end, stamp = _stamp_ns(msg.window_start), _stamp_ns(msg.window_end), _stamp_ns(msg.header.stamp)
        if not start <= end or stamp != end:
            p.append(f"window {start}..{end}, header stamp {stamp} (expected the window end)")
        if not int(msg.memory_slot) < int(msg.memory_size) or (self.capacity is not None
                                                                and int(msg.memory_size) > self.capacity):
            p.append(f"memory_slot {msg.memory_slot} / memory_size {msg.memory_size} (capacity {self.capacity})")
        if msg.next_skill and msg.next_skill not in self.names:
            p.append(f"next_skill {msg.next_skill!r} not in the task")
        if self._last_event_stamp is not None and stamp <= self._last_event_stamp:
            p.append(f"stamp {stamp} not after the previous event's {self._last_event_stamp}")
        self._last_event_stamp = stamp
        self.event_ticks.append((int(msg.tick), idx))
        if p:
            self._fail("event", p, f"event tick {msg.tick} {msg.skill!r}")

    def finish(self) -> None:
        """Cross-check: an event fires at a published tick, on the skill that tick called active."""
        for tick, idx in self.event_ticks:
            if self.active_at_tick.get(tick, idx) != idx:
                self._fail("event", [f"tick {tick} published active skill {self.active_at_tick[tick]}, "
                                     f"the event is for {idx}"], f"event tick {tick}")

    def summary(self) -> dict[str, Any]:
        return {"progress": self.progress_count, "events": self.event_count,
                "invalid_progress": self.invalid_progress, "invalid_events": self.invalid_events,
                "invalid": self.invalid_progress + self.invalid_events, "violations": self.violations,
                "negative_non_conditional_values": self.negative_non_conditional}


# ---------------------------------------------------------------------------------------------------
# Measurements
# ---------------------------------------------------------------------------------------------------


def rss_mb(pid: int) -> float | None:
    """Resident set size of ``pid`` in MB (VmRSS), None once the process is gone."""
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024.0
    except OSError:
        return None
    return None


def _windows(t: np.ndarray, start: float, window_s: float) -> tuple[np.ndarray, np.ndarray]:
    """Masks of the first and last window of the samples at or after ``start``."""
    span = t[-1] - start if t.size else 0.0
    w = min(window_s, max(span / 4.0, 1e-9))
    return (t >= start) & (t <= start + w), t >= t[-1] - w


def memory_summary(samples: list[tuple[float, float]], warmup_s: float, window_s: float) -> dict[str, Any]:
    """Growth of one process's RSS: slope after the warm-up (least squares) and first vs last window."""
    if len(samples) < 3:
        return {"samples": samples, "slope_mb_per_min": None, "delta_mb": None}
    t = np.array([s[0] for s in samples])
    mb = np.array([s[1] for s in samples])
    start = warmup_s if (t >= warmup_s).sum() >= 3 else float(t[0])
    after = t >= start
    slope = float(np.polyfit(t[after] / 60.0, mb[after], 1)[0]) if after.sum() >= 3 else None
    first, last = _windows(t, start, window_s)
    middle_t = start + (t[-1] - start) / 2
    w = min(window_s, max((t[-1] - start) / 4.0, 1e-9))
    middle = (t >= middle_t) & (t <= middle_t + w)
    second = t >= middle_t
    late = float(np.polyfit(t[second] / 60.0, mb[second], 1)[0]) if second.sum() >= 3 else None
    return {
        "samples": [[round(a, 1), round(b, 2)] for a, b in samples],
        "warmup_s": start,
        "slope_mb_per_min": slope,
        "second_half_slope_mb_per_min": late,
        "first_window_mb": float(mb[first].mean()),
        "last_window_mb": float(mb[last].mean()),
        "delta_mb": float(mb[last].mean() - mb[first].mean()),
        "middle_window_mb": float(mb[middle].mean()),
        "second_half_delta_mb": float(mb[last].mean() - mb[middle].mean()),
        "max_mb": float(mb.max()),
    }


def lag_summary(arrivals: list[tuple[float, float]], warmup_s: float, window_s: float) -> dict[str, Any]:
    """(t, lag_ms) per progress message: first vs last window medians and the growth between them."""
    if len(arrivals) < 8:
        return {"count": len(arrivals), "growth_ms": None}
    t = np.array([a[0] for a in arrivals])
    lag = np.array([a[1] for a in arrivals])
    start = warmup_s if (t >= warmup_s).sum() >= 8 else float(t[0])
    first, last = _windows(t, start, window_s)
    return {
        "count": int(t.size),
        "p50_ms": float(np.percentile(lag, 50)),
        "p99_ms": float(np.percentile(lag, 99)),
        "max_ms": float(lag.max()),
        "first_window_p50_ms": float(np.median(lag[first])),
        "last_window_p50_ms": float(np.median(lag[last])),
        "growth_ms": float(np.median(lag[last]) - np.median(lag[first])),
    }


def tick_accounting(drivers: dict[str, int], sync: dict[str, str] | None, infer: dict[str, str],
                    received: int, lost_by_drivers: dict[str, int] | None = None) -> dict[str, Any]:
    """Expected ticks vs progress received, every counted loss, and what is left, stage by stage.

    ``drivers``: frames published per stream; ``lost_by_drivers``: frames the drivers captured and never
    published (driver form), which the synchronizer's stamp gaps report as missing like frames lost in
    transport. ``sync`` is skillformer-sync's /diagnostics; None with ``input_mode: in_process``, where the
    inference node's own count the streams as skillformer-sync does, and every set it forms goes straight
    into its queue (no hop between them). Sets the inference node's rate adaptation skipped
    or refused are counted losses, and a set it repeated is one more tick (counted as a negative loss)."""
    def num(values: dict[str, str], key: str) -> int:
        return int(float(values.get(key, 0)))

    limiting = min(("tactile_left", "tactile_right"), key=lambda s: drivers[s])
    expected = drivers[limiting]
    in_process = sync is None
    if sync is None:
        sync = infer
    sets_formed = (num(infer, "observations_received") if in_process
                   else num(sync, "sets_published") + num(sync, "output_queue_drops"))
    counted = {
        f"sync.{limiting}.sync_dropped": num(sync, f"{limiting}.sync_dropped"),
        **({} if in_process else {"sync.output_queue_drops": num(sync, "output_queue_drops")}),
        "infer.queue_drops": num(infer, "queue_drops"),
        "infer.stale_skipped": num(infer, "stale_skipped"),
        "infer.bad_inputs": num(infer, "bad_inputs"),
        "infer.synced_missing": num(infer, "synced_missing"),  # gaps in SyncedObservation.sequence
        "infer.rate_skipped": num(infer, "rate_skipped"),
        "infer.rate_refused": num(infer, "rate_refused"),
        "infer.rate_repeated": -num(infer, "rate_repeated"),
    }
    missed = expected - received - sum(counted.values())
    transport_lost = expected - num(sync, f"{limiting}.received")
    return {
        "limiting_stream": limiting,
        "expected": expected,
        "published_by_infer": num(infer, "published"),
        "received_by_planner": received,
        "published_fraction": received / expected if expected else 0.0,
        "counted_drops": counted,
        "counted_total": sum(counted.values()),
        "missed_beyond_counted": missed,
        # Best-effort inputs lose samples in DDS before any node sees them (Image has no sequence number
        # to count them by); the rest of missed_beyond_counted happened inside the pipeline.
        "transport_lost_before_sync": transport_lost,
        "lost_by_drivers": int((lost_by_drivers or {}).get(limiting, 0)),
        # ... which, with the frames the drivers never published, the synchronizer estimates from the stamp
        # gaps of each stream (/diagnostics <stream>.missing_estimated): what a user sees of it without the
        # drivers' own counts.
        "transport_lost_reported_by_sync": num(sync, f"{limiting}.missing_estimated"),
        "rgb_transport_lost_reported_by_sync": num(sync, "rgb.missing_estimated"),
        "missed_in_pipeline_uncounted": missed - transport_lost,
        # Camera frames lost before the synchronizer are not ticks lost by themselves (the set waits for
        # the next frame), but they cost ticks the synchronizer then counts as tactile drops.
        "rgb_transport_lost": drivers["rgb"] - num(sync, "rgb.received"),
        "rgb_received_fraction": num(sync, "rgb.received") / drivers["rgb"] if drivers["rgb"] else 0.0,
        "breakdown": {  # the stages missed_beyond_counted is made of
            "transport_lost_before_sync": transport_lost,
            "still_queued_in_sync": num(sync, f"{limiting}.received") - sets_formed
            - num(sync, f"{limiting}.sync_dropped"),
            "lost_sync_to_infer_uncounted": 0 if in_process else num(sync, "sets_published")
            - num(infer, "observations_received") - num(infer, "synced_missing"),
            "in_infer_queue_or_worker": num(infer, "observations_received") - num(infer, "published")
            - num(infer, "queue_drops") - num(infer, "stale_skipped") - num(infer, "bad_inputs")
            - num(infer, "rate_skipped") - num(infer, "rate_refused") + num(infer, "rate_repeated"),
            "lost_infer_to_planner": num(infer, "published") - received,
        },
    }


# ---------------------------------------------------------------------------------------------------
# The run
# ---------------------------------------------------------------------------------------------------


def _node_cmd(module: str, params_file: Path, overrides: dict[str, Any]) -> list[str]:
    cmd = [sys.executable, "-m", module, "--ros-args", "--params-file", str(params_file)]
    for key, value in overrides.items():
        cmd += ["-p", f"{key}:={str(value).lower() if isinstance(value, bool) else value}"]
    return cmd


def _stop(proc: subprocess.Popen) -> None:
    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(timeout=15)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


def run_soak(cfg: SoakConfig, workdir: Path, log: Callable[[str], None] = print) -> dict[str, Any]:
    """Run the soak; returns the measurements (no pass/fail: see :func:`evaluate`)."""
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.node import Node

    from skillformer_msgs.msg import SkillEvent, SkillProgress
    from skillformer_ros.qos import event_qos, progress_qos

    workdir.mkdir(parents=True, exist_ok=True)
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    os.environ.setdefault("ROS_DOMAIN_ID", str(1 + os.getpid() % 200))
    infer_cfg = load_ros_params(cfg.infer_params, "skillformer_infer", InferNodeConfig)
    infer_overrides = {"checkpoint": str(cfg.checkpoint), "task": cfg.task, **cfg.infer_overrides}
    if cfg.in_process:
        infer_overrides.update(input_mode="in_process", **cfg.sync_overrides)
        sync_cfg = dataclasses.replace(infer_cfg, **cfg.sync_overrides).sync_config()
    else:
        sync_cfg = dataclasses.replace(load_ros_params(cfg.sync_params, "skillformer_sync", SyncNodeConfig),
                                       **cfg.sync_overrides)
    nodes = ("infer",) if cfg.in_process else ("sync", "infer")
    task = builtin_task(cfg.task)
    validator = MessageValidator(task, slop_ms=sync_cfg.slop_ms)
    arrivals: list[tuple[float, float]] = []  # (t since drivers start, lag ms)
    diag: dict[str, dict[str, str]] = {}  # latest values per status kind ("inference", "synchronizer")
    diag_count = {"inference": 0} if cfg.in_process else {"inference": 0, "synchronizer": 0}
    t0 = [None]  # monotonic start of the drivers

    rclpy.init()
    node = Node("skillformer_soak_planner")

    def on_progress(msg: Any) -> None:
        validator.progress(msg)
        if t0[0] is not None:
            arrivals.append((time.monotonic() - t0[0], (time.time_ns() - _stamp_ns(msg.header.stamp)) / 1e6))

    def on_diagnostics(array: Any) -> None:
        for status in array.status:
            for kind in diag_count:
                if status.name.endswith(f": {kind}"):
                    diag[kind] = {kv.key: kv.value for kv in status.values}
                    diag[kind]["_message"] = status.message
                    diag_count[kind] += 1

    node.create_subscription(SkillProgress, infer_cfg.progress_topic, on_progress, progress_qos())
    node.create_subscription(SkillEvent, infer_cfg.events_topic, validator.event, event_qos())
    node.create_subscription(DiagnosticArray, "/diagnostics", on_diagnostics, 50)

    def spin_for(seconds: float) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            rclpy.spin_once(node, timeout_sec=min(0.05, max(0.0, end - time.monotonic())))

    procs: dict[str, subprocess.Popen] = {}
    logs = {name: open(workdir / f"{name}.log", "w") for name in (*nodes, "drivers")}
    stats_path = workdir / "drivers.json"
    samples: dict[str, list[tuple[float, float]]] = {name: [] for name in (*nodes, "drivers")}
    series: list[dict[str, Any]] = []
    died: list[str] = []
    load_start = os.getloadavg()
    try:
        if not cfg.in_process:
            procs["sync"] = subprocess.Popen(
                _node_cmd("skillformer_ros.sync_node", cfg.sync_params, cfg.sync_overrides),
                stdout=logs["sync"], stderr=subprocess.STDOUT, cwd=ROOT)
        procs["infer"] = subprocess.Popen(_node_cmd("skillformer_ros.infer_node", cfg.infer_params, infer_overrides),
                                          stdout=logs["infer"], stderr=subprocess.STDOUT, cwd=ROOT)
        deadline = time.monotonic() + cfg.startup_timeout_s
        while min(diag_count.values()) == 0:
            if time.monotonic() > deadline or any(p.poll() is not None for p in procs.values()):
                raise RuntimeError(f"nodes did not come up (see the logs in {workdir})")
            spin_for(0.2)
        log(f"nodes up; drivers for {cfg.seconds:.0f} s")
        topics = (sync_cfg.rgb_topic, sync_cfg.tactile_left_topic, sync_cfg.tactile_right_topic)
        driver_form = [] if cfg.tactile_publish_delay_ms is None else [
            "--tactile-publish-delay-ms", *map(str, cfg.tactile_publish_delay_ms), "--tactile-drop", str(cfg.tactile_drop)]
        procs["drivers"] = subprocess.Popen(
            [sys.executable, "-m", "skillformer_ros.fake_drivers", "--seconds", str(cfg.seconds),
             "--rgb-size", "x".join(map(str, cfg.rgb_size)), "--tactile-size", "x".join(map(str, cfg.tactile_size)),
             "--rates", *map(str, cfg.rates_hz), "--topics", *topics, "--stats", str(stats_path),
             "--wait-for-subscribers", "30", *driver_form],
            stdout=logs["drivers"], stderr=subprocess.STDOUT, cwd=ROOT)
        t0[0] = time.monotonic()
        next_sample = t0[0]
        next_report = t0[0] + 60.0
        while procs["drivers"].poll() is None:
            now = time.monotonic()
            if now >= next_sample:
                t = now - t0[0]
                for name, proc in procs.items():
                    mb = rss_mb(proc.pid)
                    if mb is not None and proc.poll() is None:
                        samples[name].append((t, mb))
                for name in nodes:
                    if procs[name].poll() is not None and name not in died:
                        died.append(name)
                inf, syn = diag.get("inference", {}), diag.get("synchronizer", {})
                series.append({"t": round(t, 1), **{k: inf.get(k) for k in (
                    "queue_len", "queue_drops", "observations_received", "published", "stale_skipped",
                    "bad_inputs", "end_to_end_ms_last", "latency_ms_p99")},
                    "sync.sets_published": syn.get("sets_published"),
                    "sync.output_queue_drops": syn.get("output_queue_drops")})
                next_sample += cfg.sample_period_s
            if now >= next_report:
                rss = " ".join(f"{name} {samples[name][-1][1]:.0f} MB" for name in nodes if samples[name])
                log(f"  {now - t0[0]:.0f} s: {validator.progress_count} progress, rss {rss}")
                next_report += 60.0
            spin_for(0.05)
        run_s = time.monotonic() - t0[0]
        # Drain: the last sets reach the planner; diagnostics published after that are the final count.
        counts_at_stop = dict(diag_count)
        spin_for(cfg.drain_s)
        while min(diag_count[k] - counts_at_stop[k] for k in diag_count) < 2 and time.monotonic() - t0[0] < run_s + 20:
            spin_for(0.2)
        for name in nodes:
            if procs[name].poll() is not None and name not in died:
                died.append(name)
    finally:
        for name in ("drivers", "infer", "sync"):
            if name in procs:
                _stop(procs[name])
        for fh in logs.values():
            fh.close()
        node.destroy_node()
        rclpy.try_shutdown()
    validator.finish()

    stats = json.loads(stats_path.read_text())
    drivers = stats["published"]
    inference = diag.get("inference", {})
    ticks = tick_accounting(drivers, None if cfg.in_process else diag.get("synchronizer", {}), inference,
                            validator.progress_count, lost_by_drivers=stats.get("lost"))
    queue_lens = [int(s["queue_len"]) for s in series if s.get("queue_len") is not None]
    return {
        "benchmark": "bench_soak",
        "config": {k: (str(v) if isinstance(v, Path) else v) for k, v in dataclasses.asdict(cfg).items()},
        "machine": {"cpus": os.cpu_count(), "load_avg_start": load_start, "load_avg_end": os.getloadavg(),
                    # the middleware and its profile, which every process of the run inherits
                    "rmw": os.environ.get("RMW_IMPLEMENTATION", "default (rmw_fastrtps_cpp on Jazzy)"),
                    "dds_profile": os.environ.get("FASTRTPS_DEFAULT_PROFILES_FILE")},
        "run_s": run_s,
        "nodes_died": died,
        "drivers": {"published": drivers, "seconds": stats["seconds"],
                    "rates_hz": {k: v / stats["seconds"] for k, v in drivers.items()},
                    "nominal_rates_hz": dict(zip(("rgb", "tactile_left", "tactile_right"), cfg.rates_hz))},
        "ticks": ticks,
        "memory": {name: memory_summary(samples[name], cfg.warmup_s, cfg.window_s) for name in nodes},
        "queue": {
            "queue_size": int(infer_cfg.queue_size if "queue_size" not in cfg.infer_overrides
                              else cfg.infer_overrides["queue_size"]),
            "queue_len_max": max(queue_lens) if queue_lens else None,
            "lag": lag_summary(arrivals, cfg.warmup_s, cfg.window_s),
            "series": series,
        },
        "final_diagnostics": {"inference": inference, "synchronizer": diag.get("synchronizer", {})},
        "messages": validator.summary(),
    }


def evaluate(result: dict[str, Any], limits: SoakLimits) -> dict[str, dict[str, Any]]:
    """criterion -> {value, limit, ok}."""
    ticks, memory, queue, messages = result["ticks"], result["memory"], result["queue"], result["messages"]
    allowed_missed = limits.max_missed_ticks + limits.max_missed_fraction * ticks["expected"]
    unreported = (ticks["transport_lost_before_sync"] + ticks.get("lost_by_drivers", 0)
                  - ticks["transport_lost_reported_by_sync"])
    criteria: dict[str, dict[str, Any]] = {
        "nodes_alive": {"value": result["nodes_died"], "limit": [], "ok": not result["nodes_died"]},
        "invalid_messages": {"value": messages["invalid"], "limit": limits.max_invalid_messages,
                             "ok": messages["invalid"] <= limits.max_invalid_messages and messages["progress"] > 0},
        "missed_in_pipeline_uncounted": {"value": ticks["missed_in_pipeline_uncounted"],
                                         "limit": round(allowed_missed, 1),
                                         "ok": abs(ticks["missed_in_pipeline_uncounted"]) <= allowed_missed},
        # Every frame lost before the synchronizer (in transport, or never published by the drivers) is
        # reported on /diagnostics (from stamp gaps). Negative: more reported than lost, which stamps
        # jittered by a publish-time stamp can give (a gap between 1.5 and 2 periods without a loss); a
        # reader is told too much, not too little, so only a positive value fails.
        "transport_loss_unreported": {"value": unreported, "limit": round(allowed_missed, 1),
                                      "ok": unreported <= allowed_missed},
        "published_fraction": {"value": round(ticks["published_fraction"], 4), "limit": limits.min_published_fraction,
                               "ok": ticks["published_fraction"] >= limits.min_published_fraction},
        "planner_received_every_published_tick": {
            "value": ticks["breakdown"]["lost_infer_to_planner"], "limit": 0,
            "ok": ticks["breakdown"]["lost_infer_to_planner"] == 0},
        "queue_len_bounded": {"value": queue["queue_len_max"], "limit": queue["queue_size"],
                              "ok": queue["queue_len_max"] is not None and queue["queue_len_max"] <= queue["queue_size"]},
        "lag_growth_ms": {"value": queue["lag"].get("growth_ms"), "limit": limits.max_lag_growth_ms,
                          "ok": queue["lag"].get("growth_ms") is not None
                          and queue["lag"]["growth_ms"] <= limits.max_lag_growth_ms},
    }
    for name, m in memory.items():
        criteria[f"{name}.rss_slope_mb_per_min"] = {
            "value": None if m["slope_mb_per_min"] is None else round(m["slope_mb_per_min"], 3),
            "limit": limits.max_rss_slope_mb_per_min,
            "ok": m["slope_mb_per_min"] is not None and m["slope_mb_per_min"] <= limits.max_rss_slope_mb_per_min}
        late = m.get("second_half_delta_mb")
        criteria[f"{name}.rss_second_half_delta_mb"] = {
            "value": None if late is None else round(late, 2), "limit": limits.max_rss_delta_mb,
            "ok": late is not None and late <= limits.max_rss_delta_mb}
    return criteria


def format_table(result: dict[str, Any]) -> str:
    t, q, msgs = result["ticks"], result["queue"], result["messages"]
    lines = [f"soak: {result['run_s']:.0f} s, drivers {result['drivers']['rates_hz']}, machine {result['machine']}",
             "", "| criterion | value | limit | ok |", "| --- | --- | --- | --- |"]
    for name, c in result["criteria"].items():
        lines.append(f"| {name} | {c['value']} | {c['limit']} | {'yes' if c['ok'] else 'NO'} |")
    lines += ["", "| node | RSS first window MB | middle MB | last window MB | first->last MB | second half MB "
              "| slope MB/min | max MB |", "| --- | --- | --- | --- | --- | --- | --- | --- |"]
    for name, m in result["memory"].items():
        if m.get("first_window_mb") is not None:
            lines.append(f"| {name} | {m['first_window_mb']:.1f} | {m['middle_window_mb']:.1f} "
                         f"| {m['last_window_mb']:.1f} | {m['delta_mb']:+.2f} | {m['second_half_delta_mb']:+.2f} "
                         f"| {m['slope_mb_per_min']:+.3f} | {m['max_mb']:.1f} |")
    lines += ["", f"ticks: expected {t['expected']} ({t['limiting_stream']}), received {t['received_by_planner']} "
              f"({100 * t['published_fraction']:.1f}%), counted drops {t['counted_drops']}, "
              f"missed beyond counted {t['missed_beyond_counted']} = {t['breakdown']}; {t['limiting_stream']} "
              f"frames lost before the synchronizer {t['transport_lost_before_sync']} in transport and "
              f"{t.get('lost_by_drivers', 0)} never published by the drivers, reported by it (stamp gaps) "
              f"{t['transport_lost_reported_by_sync']}; camera frames lost before the synchronizer "
              f"{t['rgb_transport_lost']} ({100 * (1 - t['rgb_received_fraction']):.1f}%), reported "
              f"{t['rgb_transport_lost_reported_by_sync']}",
              f"lag: {q['lag']}", f"queue_len max {q['queue_len_max']} / {q['queue_size']}",
              f"messages: {msgs['progress']} progress, {msgs['events']} events, {msgs['invalid']} invalid"
              + (f": {msgs['violations'][:3]}" if msgs["violations"] else "")]
    return "\n".join(lines)


def _size(text: str) -> tuple[int, int]:
    w, _, h = text.partition("x")
    return int(w), int(h)


def parse_overrides(items: Sequence[str], config_type: type) -> dict[str, Any]:
    """``KEY=VALUE`` node parameter overrides, each value read as YAML (as rcl reads ``-p KEY:=VALUE``) and
    checked by the node config's own ``from_mapping``: SystemExit naming a malformed item or a parameter
    the node does not have or a value it refuses."""
    defaults = config_type().to_dict()
    out: dict[str, Any] = {}
    for item in items:
        key, sep, text = item.partition("=")
        if not sep or key not in defaults:
            raise SystemExit(f"--sync-set {item!r}: expected KEY=VALUE with KEY one of {', '.join(sorted(defaults))}")
        try:
            out[key] = getattr(config_type.from_mapping({key: yaml.safe_load(text)}), key)
        except (ConfigError, yaml.YAMLError) as exc:
            raise SystemExit(f"--sync-set {item!r}: {key} takes a {type(defaults[key]).__name__}: {exc}") from None
    return out


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--minutes", type=float, default=10.0)
    parser.add_argument("--out", type=Path, help="write the JSON result here")
    parser.add_argument("--workdir", type=Path, default=None, help="node logs (default: next to --out or a temp dir)")
    parser.add_argument("--checkpoint", type=Path, default=SoakConfig.checkpoint)
    parser.add_argument("--task", default=SoakConfig.task)
    parser.add_argument("--rgb-size", type=_size, default=SoakConfig.rgb_size)
    parser.add_argument("--tactile-size", type=_size, default=SoakConfig.tactile_size)
    parser.add_argument("--sample-period-s", type=float, default=SoakConfig.sample_period_s)
    parser.add_argument("--warmup-s", type=float, default=SoakConfig.warmup_s)
    parser.add_argument("--infer-threads", type=int, default=None, help="override num_threads of skillformer-infer")
    parser.add_argument("--sync-set", nargs="+", default=[], metavar="KEY=VALUE",
                        help="override skillformer-sync parameters, e.g. sync_policy=latest rgb_max_delay_ms=5 "
                             "(with --in-process: skillformer-infer's synchronizer parameters)")
    parser.add_argument("--in-process", action="store_true",
                        help="no skillformer-sync: skillformer-infer synchronizes the drivers' topics itself")
    parser.add_argument("--driver-form", action="store_true",
                        help="drivers in issue #16's form: GelSight stamped at publish 5-28 ms after capture, 2%% lost")
    parser.add_argument("--rescore", type=Path, default=None, metavar="JSON",
                        help="no run: recompute the memory summary and criteria of a stored result (its RSS "
                             "samples) with this version's criteria; written to --out (default: in place)")
    args = parser.parse_args(argv)
    if args.rescore is not None:
        return rescore(args.rescore, args.out or args.rescore, args.warmup_s)
    overrides = {} if args.infer_threads is None else {"num_threads": args.infer_threads}
    cfg = SoakConfig(seconds=args.minutes * 60.0, checkpoint=args.checkpoint.resolve(), task=args.task,
                     rgb_size=args.rgb_size, tactile_size=args.tactile_size, infer_overrides=overrides,
                     sync_overrides=parse_overrides(args.sync_set,
                                                    InferNodeConfig if args.in_process else SyncNodeConfig),
                     in_process=args.in_process,
                     tactile_publish_delay_ms=(5.0, 28.0) if args.driver_form else None,
                     tactile_drop=0.02 if args.driver_form else 0.0,
                     sample_period_s=args.sample_period_s, warmup_s=args.warmup_s)
    if args.workdir is not None:
        workdir = args.workdir
    elif args.out is not None:
        workdir = args.out.parent / f"{args.out.stem}_logs"
    else:
        import tempfile

        workdir = Path(tempfile.mkdtemp(prefix="bench_soak_"))
    measured = run_soak(cfg, workdir, log=lambda s: print(s, file=sys.stderr, flush=True))
    criteria = evaluate(measured, SoakLimits())
    # Verdict and criteria first: readers of the JSON (and the report's first rows) see them at once.
    result = {"benchmark": measured.pop("benchmark"), "ok": all(c["ok"] for c in criteria.values()),
              "run_s": measured.pop("run_s"), "criteria": criteria, "limits": dataclasses.asdict(SoakLimits()),
              **measured, "logs": str(workdir)}
    text = json.dumps(result, indent=1)
    if args.out is not None:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(text)
    print(format_table(result), file=sys.stderr)
    print(json.dumps({k: result[k] for k in ("benchmark", "run_s", "ok", "criteria")}))
    return 0 if result["ok"] else 1


def rescore(path: Path, out: Path, warmup_s: float) -> int:
    """Criteria of a stored run, recomputed from its samples (the run itself is not repeated)."""
    result = json.loads(path.read_text())
    window = SoakConfig.window_s
    for name, m in result["memory"].items():
        samples = [tuple(x) for x in m["samples"]]
        result["memory"][name] = memory_summary(samples, float(m.get("warmup_s", warmup_s)), window)
    criteria = evaluate(result, SoakLimits())
    result.update(ok=all(c["ok"] for c in criteria.values()), criteria=criteria,
                  limits=dataclasses.asdict(SoakLimits()), rescored_from=str(path))
    ordered = {k: result[k] for k in ("benchmark", "ok", "run_s", "criteria", "limits")}
    ordered.update({k: v for k, v in result.items() if k not in ordered})
    tmp = out.with_suffix(out.suffix + ".tmp")
    tmp.write_text(json.dumps(ordered, indent=1))
    tmp.replace(out)
    print(format_table(ordered), file=sys.stderr)
    return 0 if ordered["ok"] else 1


if __name__ == "__main__":
    sys.exit(main())
