"""Validated configuration of the live nodes, independent of ROS.

The rclpy nodes declare one ROS parameter per field below (same name, same default), validate every
change through :meth:`from_mapping`, and hand the dataclass to the core. The same dataclasses load from
a ROS params file (``config/nodes/*.yaml``, ``<node>: {ros__parameters: {...}}``), so a file is checked
identically whether the node or a test reads it. Every refused value, key or file is a
:class:`ConfigError` naming its source and the parameter.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any, Mapping, TypeVar

import yaml

from ..errors import ConfigError
from ..images import RAW_ENCODINGS
from ..streams import (
    DEFAULT_RGB_TOPIC,
    DEFAULT_TACTILE_LEFT_TOPIC,
    DEFAULT_TACTILE_RIGHT_TOPIC,
    PerStreamSettings,
    per_stream,
)
from ..sync.rates import RATE_ADAPTATIONS
from ..sync.stamps import STAMP_SOURCES
from ..sync.policy import SYNC_POLICIES

__all__ = [
    "SyncNodeConfig",
    "InferNodeConfig",
    "SENSOR_INPUT_FIELDS",
    "load_ros_params",
    "load_driver_preset",
]


_TRANSPORTS = ("raw", "compressed")
_RELIABILITY = ("best_effort", "reliable")
_PRECISIONS = ("fp32", "bf16", "mixed")  # skillformer_core.estimator.online.PRECISIONS (kept torch-free here)
_ENGINES = ("torch", "onnxruntime")  # skillformer_core.engine.ENGINES (kept torch-free here)

C = TypeVar("C", bound="_NodeConfig")


class _NodeConfig:
    """Shared loading/validation: exact field names, types coerced only int -> float."""

    @classmethod
    def from_mapping(cls: type[C], values: Mapping[str, Any], source: str = "parameters") -> C:
        known = {f.name: f for f in fields(cls)}  # type: ignore[arg-type]
        unknown = sorted(set(values) - set(known))
        if unknown:
            raise ConfigError(f"{source}: unknown parameter(s) {unknown}; known: {sorted(known)}")
        kwargs: dict[str, Any] = {}
        defaults = cls()  # type: ignore[call-arg]
        for name, value in values.items():
            expected = type(getattr(defaults, name))
            if expected is float and isinstance(value, int) and not isinstance(value, bool):
                value = float(value)
            if expected is str and isinstance(value, bool):
                # YAML 1.1 (params files, `-p NAME:=off`) reads an unquoted off / on as a boolean; a
                # string setting meant the word ("off" is a rate_adaptation choice)
                value = "on" if value else "off"
            if not isinstance(value, expected) or (expected is not bool and isinstance(value, bool)):
                raise ConfigError(
                    f"{source}: parameter {name!r} must be {expected.__name__}, got {value!r} ({type(value).__name__})"
                )
            kwargs[name] = value
        try:
            return cls(**kwargs)  # type: ignore[call-arg]
        except ConfigError as exc:
            raise ConfigError(f"{source}: {exc}") from None

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)  # type: ignore[call-overload]


def _check_topic(name: str, value: str) -> None:
    if not value.startswith("/") or " " in value or value.endswith("/"):
        raise ConfigError(f"{name} must be an absolute topic name like '/camera/image', got {value!r}")


def _check_choice(name: str, value: str, choices: tuple[str, ...]) -> None:
    if value not in choices:
        raise ConfigError(f"{name} must be one of {list(choices)}, got {value!r}")


@dataclass(frozen=True)
class _SensorInputs(PerStreamSettings):
    """The sensor inputs and the synchronizer policy: skillformer-sync's, and skillformer-infer's when it
    runs the synchronizer in-process (one definition, one validation, one synchronizer factory)."""

    #: Wrist camera colour topic (realsense-ros default).
    rgb_topic: str = DEFAULT_RGB_TOPIC
    #: Left / right fingertip GelSight Mini topics.
    tactile_left_topic: str = DEFAULT_TACTILE_LEFT_TOPIC
    tactile_right_topic: str = DEFAULT_TACTILE_RIGHT_TOPIC
    #: "raw" = sensor_msgs/Image; "compressed" = sensor_msgs/CompressedImage (topic names are used as given).
    rgb_transport: str = "raw"
    tactile_transport: str = "raw"
    #: Subscription reliability per stream. "reliable" gets every frame of a reliable driver (realsense-ros
    #: publishes reliable); a best-effort subscription of a reliable publisher loses most large raw frames
    #: under load (measured: 51-77% of 921 KB 640x480 rgb8 frames on the 2-core machine; small frames
    #: ~0.1%). "best_effort" also matches best-effort drivers, which a reliable subscriber never hears
    #: (the node then reports the stream as waiting/stale on /diagnostics).
    rgb_reliability: str = "reliable"
    tactile_reliability: str = "best_effort"
    #: ApproximateTime: largest allowed spread of a set (max interval duration), milliseconds.
    slop_ms: float = 40.0
    #: ApproximateTime age penalty (>= 0): prefers emitting sets sooner over minimal spread.
    age_penalty: float = 0.0
    #: Lower bounds on the stamp gap between two messages of one stream, milliseconds (0 = none, C++'s
    #: default). ApproximateTime must wait for later messages to prove a set optimal; a bound lets it
    #: use messages that cannot have arrived yet, so sets go out sooner (same sets while the bound
    #: holds; a gap below it is counted in the synchronizer's bound_violations). Keep them below the
    #: smallest gap the drivers produce: capture-stamped D455 frames at 30 Hz are 33 ms apart;
    #: publish-stamped GelSight frames at 25 Hz jitter down to ~13 ms on the synthetic recordings.
    rgb_min_interval_ms: float = 25.0
    tactile_min_interval_ms: float = 10.0
    #: Upper bounds on how late a stream's messages arrive, as stamps, milliseconds (0 = none): each
    #: arrives before any message of any stream stamped more than this after it. Without one, a set whose
    #: oldest member's stream then loses a frame waits for that stream's frame after next (two periods
    #: and its jitter); with one, the newest stamp received tells ApproximateTime that the frame is lost,
    #: not late (same sets while the bound holds; a later message is counted in lag_violations).
    #: Publish-stamped GelSight frames arrive within a few ms of their stamp (p99.9 18-50 ms behind the
    #: newest stamp received, measured with driver-form publishers on the loaded 2-core machine);
    #: capture-stamped camera frames lag by the driver's and the transport's time, so the camera has no
    #: bound by default.
    rgb_max_lag_ms: float = 0.0
    tactile_max_lag_ms: float = 30.0
    #: Upper bounds on how long after its own stamp a stream's message reaches this node, on the node's
    #: clock, milliseconds (0 = none). With one, the clock releases the sets ApproximateTime holds back
    #: (each message's receipt time, and in the sync node a timer every ``release_period_ms``): a set goes
    #: out once no better partner can still arrive, instead of when the next message happens to (same sets
    #: while the bounds hold). Needs the stamps on the node's clock (live drivers on this machine's clock,
    #: or a bag played with --clock and use_sim_time): while a stream's latest message arrives later than
    #: its bound, the clock release is suspended and /diagnostics says why. Capture-stamped camera frames
    #: arrive after the driver's and the transport's time (the diagnostics report the longest delay seen
    #: per stream); publish-stamped GelSight frames within a few ms.
    rgb_max_delay_ms: float = 0.0
    tactile_max_delay_ms: float = 0.0
    #: "approximate" (ApproximateTime, the sets the shipped models were exported with; offline export
    #: reproduces them exactly) or "latest" (a set goes out as soon as every stream has a fresh frame:
    #: no policy wait, but up to one frame period of spread, and sets depend on arrival order; see
    #: skillformer_core.sync.policy.LatestTimeSynchronizer and benchmarks/bench_sync_wait.py).
    sync_policy: str = "approximate"
    #: Which stamp a stream is synchronized by: "header" (header.stamp), "receipt" (this node's clock when
    #: the message arrived, like message_filters' allow_headerless), or "auto": the header, falling back to
    #: receipt time, with a warning, for a stream whose stamps are zero (GelSight's own ROS 2 example never
    #: stamps) or frozen. See skillformer_core.sync.stamps.
    rgb_stamp_source: str = "auto"
    tactile_stamp_source: str = "auto"
    #: Channel order of images whose encoding has none ("passthrough", or cv_bridge's "8UC3"): one of
    #: rgb8, bgr8, rgba8, bgra8, mono8. cv_bridge passes an OpenCV frame through as it is, in BGR.
    rgb_passthrough_encoding: str = "bgr8"
    tactile_passthrough_encoding: str = "bgr8"
    #: Seconds without data from a sensor before it is reported stale (and skillformer-infer pauses progress).
    stale_after_s: float = 0.5
    #: Period of the node's /diagnostics status.
    diagnostics_period_s: float = 1.0

    def _check_inputs(self) -> None:
        if self.stale_after_s <= 0:
            raise ConfigError(f"stale_after_s must be > 0, got {self.stale_after_s}")
        if self.diagnostics_period_s <= 0:
            raise ConfigError(f"diagnostics_period_s must be > 0, got {self.diagnostics_period_s}")
        for name in ("rgb_topic", "tactile_left_topic", "tactile_right_topic"):
            _check_topic(name, getattr(self, name))
        _check_choice("rgb_transport", self.rgb_transport, _TRANSPORTS)
        _check_choice("tactile_transport", self.tactile_transport, _TRANSPORTS)
        _check_choice("rgb_reliability", self.rgb_reliability, _RELIABILITY)
        _check_choice("tactile_reliability", self.tactile_reliability, _RELIABILITY)
        _check_choice("sync_policy", self.sync_policy, SYNC_POLICIES)
        _check_choice("rgb_stamp_source", self.rgb_stamp_source, STAMP_SOURCES)
        _check_choice("tactile_stamp_source", self.tactile_stamp_source, STAMP_SOURCES)
        _check_choice("rgb_passthrough_encoding", self.rgb_passthrough_encoding, tuple(RAW_ENCODINGS))
        _check_choice("tactile_passthrough_encoding", self.tactile_passthrough_encoding, tuple(RAW_ENCODINGS))
        if len({self.rgb_topic, self.tactile_left_topic, self.tactile_right_topic}) != 3:
            raise ConfigError("rgb_topic, tactile_left_topic and tactile_right_topic must be three different topics")
        if not 0.0 < self.slop_ms <= 10_000.0:
            raise ConfigError(f"slop_ms must be in (0, 10000], got {self.slop_ms}")
        if self.age_penalty < 0:
            raise ConfigError(f"age_penalty must be >= 0, got {self.age_penalty}")
        for name in ("rgb_min_interval_ms", "tactile_min_interval_ms", "rgb_max_lag_ms", "tactile_max_lag_ms",
                     "rgb_max_delay_ms", "tactile_max_delay_ms"):
            if not 0.0 <= getattr(self, name) <= 1_000.0:
                raise ConfigError(f"{name} must be in [0, 1000], got {getattr(self, name)}")

    @property
    def reliabilities(self) -> tuple[str, str, str]:
        """Subscription reliability of the (rgb, left, right) streams."""
        return per_stream(self.rgb_reliability, self.tactile_reliability)

    @property
    def slop_ns(self) -> int:
        return int(round(self.slop_ms * 1e6))

    @property
    def min_interval_ns(self) -> tuple[int, int, int]:
        """Per-stream lower bounds (rgb, left, right) in nanoseconds."""
        rgb, tac = (int(round(v * 1e6)) for v in (self.rgb_min_interval_ms, self.tactile_min_interval_ms))
        return per_stream(rgb, tac)

    @property
    def max_lag_ns(self) -> tuple[int | None, int | None, int | None]:
        """Per-stream arrival lag bounds (rgb, left, right) in nanoseconds (None: no bound)."""
        rgb, tac = (int(round(v * 1e6)) or None for v in (self.rgb_max_lag_ms, self.tactile_max_lag_ms))
        return per_stream(rgb, tac)

    @property
    def max_delay_ns(self) -> tuple[int | None, int | None, int | None]:
        """Per-stream receipt delay bounds (rgb, left, right) in nanoseconds (None: no bound)."""
        rgb, tac = (int(round(v * 1e6)) or None for v in (self.rgb_max_delay_ms, self.tactile_max_delay_ms))
        return per_stream(rgb, tac)


@dataclass(frozen=True)
class SyncNodeConfig(_SensorInputs, _NodeConfig):
    """skillformer-sync: aligns the D455 colour stream with the two GelSight Mini streams."""

    input_depth: int = 10
    #: Per-stream message queue of the synchronizer.
    queue_size: int = 30
    #: Output topic of skillformer_msgs/SyncedObservation.
    output_topic: str = "/skillformer/synced_observation"
    #: Sets waiting to be converted and published (drop-oldest beyond this).
    output_queue_size: int = 4
    #: Period of the clock-release timer, milliseconds (with a receipt delay bound only; see
    #: ``rgb_max_delay_ms``); the inference node's in-process mode has the same timer.
    release_period_ms: float = 2.0

    def __post_init__(self) -> None:
        self._check_inputs()
        _check_topic("output_topic", self.output_topic)
        if self.queue_size < 1:
            raise ConfigError(f"queue_size must be >= 1, got {self.queue_size}")
        if self.input_depth < 1:
            raise ConfigError(f"input_depth must be >= 1, got {self.input_depth}")
        if self.output_queue_size < 1:
            raise ConfigError(f"output_queue_size must be >= 1, got {self.output_queue_size}")
        if not 0.0 < self.release_period_ms <= 1_000.0:
            raise ConfigError(f"release_period_ms must be in (0, 1000], got {self.release_period_ms}")

    def make_synchronizer(self) -> "LiveSynchronizer":
        """The live synchronizer these settings describe (the sync node's and in-process mode's)."""
        from ..sync.live import LiveSynchronizer

        return LiveSynchronizer(num_streams=3, queue_size=self.queue_size, max_interval_ns=self.slop_ns,
                                age_penalty=self.age_penalty, min_interval_ns=self.min_interval_ns,
                                max_lag_ns=self.max_lag_ns, max_delay_ns=self.max_delay_ns,
                                policy=self.sync_policy, stamp_sources=self.stamp_sources)


@dataclass(frozen=True)
class InferNodeConfig(_SensorInputs, _NodeConfig):
    """skillformer-infer: rolling windows, event memory, progress and events for a task planner.

    The sensor-input fields (topics, transports, synchronizer policy) are used when ``input_mode`` is
    "in_process" and mean what they mean in :class:`SyncNodeConfig`.
    """

    #: Checkpoint directory (config.json + model.safetensors). Required.
    checkpoint: str = ""
    #: Task to estimate: "" = the task the checkpoint was trained on (its stored task graph); else a
    #: built-in name or a task YAML path, checked against the checkpoint's skill vocabulary at start.
    task: str = ""
    #: "synced": subscribe to skillformer-sync's output; "in_process": run the synchronizer inside this node.
    input_mode: str = "synced"
    synced_topic: str = "/skillformer/synced_observation"
    #: Observations waiting for the model (drop-oldest beyond this; drops are counted on /diagnostics).
    queue_size: int = 2
    #: Outputs.
    progress_topic: str = "/skill_progress"
    events_topic: str = "/skill_events"
    #: Topic (std_msgs/String) on which a planner may state the active skill ("" = back to tracking).
    active_skill_topic: str = "/skillformer/active_skill"
    #: Torch threads for inference and the compute device ("cpu" or "cuda"). One: on the 2-core machine,
    #: with the synchronizer and drivers beside it, one thread gave lower end-to-end latency than two in
    #: every task (benchmarks/bench_pipeline.py --settings latest/fp32 latest/fp32/two_process/1).
    num_threads: int = 1
    device: str = "cpu"
    #: Inference precision: "fp32"; "bf16"; "mixed" = bf16 fusion transformer with fp32 frame
    #: encoders (fastest on CPUs with AVX512-BF16; see benchmarks/bench_online.py).
    precision: str = "fp32"
    #: Inference engine: "onnxruntime" (the checkpoint's ONNX graphs in ONNX Runtime, CPU, fp32: the faster
    #: per-tick compute on the 2-core machines, docs/performance.md) or "torch" (the model's own modules;
    #: any device and precision). Both give the same progress to 1e-4 (tests/core/engine).
    engine: str = "onnxruntime"
    #: Where the onnxruntime engine caches the graphs it exports from the checkpoint (keyed by the
    #: checkpoint's hash): "" = <checkpoint>/onnx; set it when the checkpoint directory is read-only.
    onnx_cache_dir: str = ""
    #: Sets arriving at another rate than the model's training tick rate (windows count ticks):
    #: "resample" to the trained rate (skip surplus sets, or hold a set for the ticks it covers, down to
    #: min_rate_ratio of the trained rate), "refuse" (publish no progress, say why), or "off" (estimate
    #: every set as it comes, report the mismatch). See skillformer_core.sync.rates.
    rate_adaptation: str = "resample"
    #: The model's training tick rate in Hz; 0 = from the checkpoint (assumed 25 Hz where it stores none).
    trained_tick_rate_hz: float = 0.0
    #: Relative rate difference within which every set is one tick (nothing is resampled).
    rate_tolerance: float = 0.1
    #: Slowest input, as a fraction of the trained rate, that is still resampled (slower is refused).
    min_rate_ratio: float = 0.5
    #: input_mode synced: the /diagnostics status of skillformer-sync whose per-stream health names the
    #: stream that stopped when the sets stop ("" = do not listen).
    upstream_status: str = "skillformer_sync: synchronizer"
    #: input_mode in_process, with a receipt delay bound: the clock-release timer's period, milliseconds
    #: (as skillformer-sync's ``release_period_ms``).
    release_period_ms: float = 2.0
    #: Freeze every object alive once the node has started (``gc.freeze``: the model, torch, rclpy), so that
    #: a garbage collection walks only what the running node allocated since (a full one otherwise walks
    #: ~190k objects: 75-140 ms on the 2-core machine). Off by default: in 1-minute soaks no full collection
    #: happened either way, and with it the young collections' longest pause fell from 1.4-2.3 to 0.3-0.4 ms
    #: but end-to-end p99 and the memory slope did not improve (docs/performance.md). ``/diagnostics`` counts
    #: the collections and their longest pauses either way (skillformer_core.live.gc_pauses).
    gc_freeze: bool = False
    #: input_mode in_process: encode each sensor frame as it arrives, while the worker would otherwise
    #: wait, so that once a set is complete only its last frame and the fusion are left to compute
    #: (the token equals the tick's own encoding to float rounding; frames that join no set are encoded
    #: for nothing). /diagnostics counts ``encoded_ahead`` and ``encoded_ahead_used``.
    encode_ahead: bool = True

    def __post_init__(self) -> None:
        self._check_inputs()
        if not 0.0 < self.release_period_ms <= 1_000.0:
            raise ConfigError(f"release_period_ms must be in (0, 1000], got {self.release_period_ms}")
        for name in ("synced_topic", "progress_topic", "events_topic", "active_skill_topic"):
            _check_topic(name, getattr(self, name))
        _check_choice("input_mode", self.input_mode, ("synced", "in_process"))
        if not isinstance(self.task, str):
            raise ConfigError(f"task must be a string (a built-in name, a task YAML path, or '' for the "
                              f"checkpoint's own task), got {self.task!r}")
        if self.queue_size < 1:
            raise ConfigError(f"queue_size must be >= 1, got {self.queue_size}")
        if self.num_threads < 1:
            raise ConfigError(f"num_threads must be >= 1, got {self.num_threads}")
        if self.device != "cpu" and not self.device.startswith("cuda"):
            raise ConfigError(f"device must be 'cpu' or 'cuda[:N]', got {self.device!r}")
        _check_choice("precision", self.precision, _PRECISIONS)
        _check_choice("engine", self.engine, _ENGINES)
        if self.engine == "onnxruntime" and (self.device != "cpu" or self.precision != "fp32"):
            raise ConfigError(f"engine 'onnxruntime' runs on the CPU in fp32; device {self.device!r} / precision "
                              f"{self.precision!r} need engine: torch")
        _check_choice("rate_adaptation", self.rate_adaptation, RATE_ADAPTATIONS)
        if not 0.0 <= self.trained_tick_rate_hz <= 1000.0:
            raise ConfigError(f"trained_tick_rate_hz must be 0 (from the checkpoint) or a rate in (0, 1000], "
                              f"got {self.trained_tick_rate_hz}")
        if not 0.0 <= self.rate_tolerance < 1.0:
            raise ConfigError(f"rate_tolerance must be in [0, 1), got {self.rate_tolerance}")
        if not 0.0 < self.min_rate_ratio <= 1.0:
            raise ConfigError(f"min_rate_ratio must be in (0, 1], got {self.min_rate_ratio}")

    def sync_config(self) -> SyncNodeConfig:
        """The synchronizer settings for in_process mode (the shared sensor-input fields)."""
        return SyncNodeConfig(**{f.name: getattr(self, f.name) for f in fields(_SensorInputs)},
                              release_period_ms=self.release_period_ms)


#: The fields a driver preset (config/drivers/*.yaml) may set: what describes the sensor streams.
SENSOR_INPUT_FIELDS = tuple(f.name for f in fields(_SensorInputs))


def load_driver_preset(path: str | Path) -> dict[str, Any]:
    """The sensor-input parameters of a driver preset (``/**: ros__parameters: {...}``), validated.

    A preset describes how drivers publish (topics, transports, encodings, QoS, stamp source); the nodes
    read it as a second ``--params-file``, and export / eval read it here. Keys other than the
    :data:`SENSOR_INPUT_FIELDS` are refused, and the values are checked as the nodes check them (any
    refusal is a ConfigError).
    """
    path = Path(path)
    try:
        data = yaml.safe_load(path.read_text()) or {}
    except (OSError, yaml.YAMLError) as exc:
        raise ConfigError(f"Could not read driver preset {path}: {exc}") from exc
    section = data.get("/**") if isinstance(data, dict) else None
    if not isinstance(section, dict) or not isinstance(section.get("ros__parameters"), dict):
        raise ConfigError(f"{path}: a driver preset needs a '/**: ros__parameters:' section")
    values = dict(section["ros__parameters"])
    extra = sorted(set(values) - set(SENSOR_INPUT_FIELDS))
    if extra:
        raise ConfigError(f"{path}: a driver preset sets only sensor inputs; not {extra} "
                          f"(allowed: {list(SENSOR_INPUT_FIELDS)})")
    SyncNodeConfig.from_mapping(values, source=str(path))  # same types and checks as the nodes
    return values


def load_ros_params(path: str | Path, node_name: str, cls: type[C]) -> C:
    """Read ``<node_name>: {ros__parameters: {...}}`` (or ``/**``) from a ROS params file into ``cls``;
    ConfigError if the file cannot be read, lacks the section or holds an invalid parameter."""
    path = Path(path)
    try:
        data = yaml.safe_load(path.read_text()) or {}
    except (OSError, yaml.YAMLError) as exc:
        raise ConfigError(f"Could not read params file {path}: {exc}") from exc
    section = data.get(node_name) or data.get(f"/{node_name}") or data.get("/**")
    if not isinstance(section, dict) or not isinstance(section.get("ros__parameters"), dict):
        raise ConfigError(f"{path}: no '{node_name}: ros__parameters:' section")
    return cls.from_mapping(section["ros__parameters"], source=str(path))
