"""Synthetic UMI-Tac episodes as rosbag2 recordings: timing of the three drivers, rendering, bag writing.

One episode = one rosbag2 directory ``<out>/<task>_<NNNN>`` with the three image topics of
docs/CONTRACTS.md "Default topics", the skill annotation (``annotations.json``) and a ``synth.json``
manifest (generator settings and the ground-truth facts of the episode: twist strokes, slip instant,
which box holds the cube, the drivers' lags, ...).

Timing is modelled on the real drivers, because the synchronizer and the exporter must cope with it:

* RGB (realsense-ros): frames at ``rgb_rate_hz`` on the device clock, ``header.stamp`` = capture time
  (sub-millisecond jitter); the recorder receives each frame a few milliseconds later (bag log time).
* Each GelSight (a community driver per sensor, an independent process): its own frame clock (random
  phase, a slight rate error, capture jitter), ``header.stamp`` = *publish* time = capture + a lag of
  ``tactile_lag_ms`` with jitter, and occasionally a frame that is never published. The tactile image
  shows the contact at its capture time, so a stamp is always a little late for its content.

Annotations (``start_ns``/``end_ns``) are the true event times, on the RGB capture clock.

Seeding: episode ``i`` of ``task`` under ``seed`` draws everything from
``SeedSequence([seed, crc32(task), i])``, so any episode regenerates alone, bit for bit, whatever else
is generated with it and in whatever order the worker pool runs.
"""

from __future__ import annotations

import json
import math
import multiprocessing
import os
import zlib
from concurrent.futures import FIRST_EXCEPTION, ProcessPoolExecutor, wait
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path
from typing import Any, Iterator, Mapping, Sequence

import cv2
import numpy as np

from ..recordings.annotations import ANNOTATION_FILENAME, EpisodeAnnotation
from ..errors import BagError, ConfigError
from ..images import RAW_ENCODINGS
from ..streams import DEFAULT_RGB_TOPIC, DEFAULT_TACTILE_LEFT_TOPIC, DEFAULT_TACTILE_RIGHT_TOPIC
from .gelsight import GelSightRenderer
from .scenes import SceneRenderer
from .scripts import TASK_NAMES, EpisodeScript, ScriptConfig, build_script
from ..streams import STREAMS

__all__ = [
    "DEFAULT_RGB_TOPIC",
    "DEFAULT_TACTILE_LEFT_TOPIC",
    "DEFAULT_TACTILE_RIGHT_TOPIC",
    "PAPER_SCALE_EPISODES",
    "STREAMS",
    "MANIFEST_FILENAME",
    "SYNTH_VERSION",
    "SynthOptions",
    "StreamSchedule",
    "rgb_schedule",
    "tactile_schedule",
    "SynthFrame",
    "RenderedEpisode",
    "episode_name",
    "episode_seed_sequence",
    "render_episode",
    "generate_episode",
    "generate_dataset",
    "directory_size_bytes",
]

#: Episodes per task of the paper's datasets (Sec. 4, "Dataset size and split").
PAPER_SCALE_EPISODES: Mapping[str, int] = {"lamp_replacement": 134, "bottle_capping": 151, "blind_cube_search": 144}
MANIFEST_FILENAME = "synth.json"
#: Bumped whenever the same seed would render different data; part of the manifest.
SYNTH_VERSION = 4

_FRAME_IDS = {"rgb": "camera_color_optical_frame", "tactile_left": "gsmini_left_optical_frame",
              "tactile_right": "gsmini_right_optical_frame"}
_EPOCH_S = 1_717_000_000  # June 2024: stamps look like a real recording's


def _parse_size(value: Any, name: str) -> tuple[int, int]:
    if isinstance(value, str):
        parts = value.lower().split("x")
        if len(parts) != 2 or not all(p.strip().isdigit() for p in parts):
            raise ConfigError(f"SynthOptions.{name} must be 'WxH' (e.g. 640x480), got {value!r}")
        value = (int(parts[0]), int(parts[1]))
    if (not isinstance(value, (tuple, list)) or len(value) != 2
            or not all(isinstance(v, (int, np.integer)) and not isinstance(v, bool) for v in value)):
        raise ConfigError(f"SynthOptions.{name} must be (W, H) integers, got {value!r}")
    return int(value[0]), int(value[1])


@dataclass(frozen=True)
class SynthOptions:
    """How synthetic episodes are rendered and recorded. Every field is validated on construction."""

    #: rosbag2 storage plugin: "mcap" or "sqlite3".
    storage: str = "mcap"
    #: Camera frame (W, H), rate and the base topic (``/compressed`` is appended when compressed).
    rgb_size: tuple[int, int] = (640, 480)
    rgb_rate_hz: float = 30.0
    rgb_topic: str = DEFAULT_RGB_TOPIC
    #: Publish ``sensor_msgs/CompressedImage`` (JPEG) instead of raw ``sensor_msgs/Image``.
    compressed_rgb: bool = False
    #: GelSight frame (W, H), rate, raw encoding (bgr8 as most drivers, or rgb8) and base topics.
    tactile_size: tuple[int, int] = (320, 240)
    tactile_rate_hz: float = 25.0
    tactile_encoding: str = "bgr8"
    tactile_left_topic: str = DEFAULT_TACTILE_LEFT_TOPIC
    tactile_right_topic: str = DEFAULT_TACTILE_RIGHT_TOPIC
    compressed_tactile: bool = False
    #: JPEG quality of compressed topics.
    jpeg_quality: int = 90
    #: Probability that a GelSight driver never publishes a captured frame.
    tactile_drop_rate: float = 0.01
    #: Range of the GelSight publish lag (publish stamp minus capture), milliseconds.
    tactile_lag_ms: tuple[float, float] = (10.0, 40.0)
    #: Episode content (see :class:`~.scripts.ScriptConfig`).
    motion_time_scale: float = 1.0
    min_repeats: int = 2
    max_repeats: int = 6
    #: Replace an existing bag directory instead of refusing.
    overwrite: bool = False

    def __post_init__(self) -> None:
        if self.storage not in ("mcap", "sqlite3"):
            raise ConfigError(f"SynthOptions.storage must be 'mcap' or 'sqlite3', got {self.storage!r}")
        for name, minimum in (("rgb_size", (32, 24)), ("tactile_size", (16, 12))):
            size = _parse_size(getattr(self, name), name)
            if size[0] < minimum[0] or size[1] < minimum[1] or size[0] > 4096 or size[1] > 4096:
                raise ConfigError(f"SynthOptions.{name} must be between {minimum[0]}x{minimum[1]} and 4096x4096, "
                                  f"got {size[0]}x{size[1]}")
            object.__setattr__(self, name, size)
        for name in ("rgb_rate_hz", "tactile_rate_hz"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not 1.0 <= value <= 240.0:
                raise ConfigError(f"SynthOptions.{name} must be a number in [1, 240] Hz, got {value!r}")
        if self.tactile_encoding not in ("bgr8", "rgb8"):
            raise ConfigError(f"SynthOptions.tactile_encoding must be 'bgr8' or 'rgb8', got {self.tactile_encoding!r}")
        assert set(("bgr8", "rgb8")) <= set(RAW_ENCODINGS)
        topics = (self.rgb_topic, self.tactile_left_topic, self.tactile_right_topic)
        for name, topic in zip(("rgb_topic", "tactile_left_topic", "tactile_right_topic"), topics):
            if not isinstance(topic, str) or not topic.startswith("/") or topic.endswith("/") or " " in topic:
                raise ConfigError(f"SynthOptions.{name} must be an absolute ROS topic name, got {topic!r}")
        if len(set(topics)) != 3:
            raise ConfigError(f"SynthOptions: the three topics must differ, got {topics}")
        if isinstance(self.jpeg_quality, bool) or not isinstance(self.jpeg_quality, int) or not 1 <= self.jpeg_quality <= 100:
            raise ConfigError(f"SynthOptions.jpeg_quality must be an integer in [1, 100], got {self.jpeg_quality!r}")
        if not 0.0 <= self.tactile_drop_rate < 0.5:
            raise ConfigError(f"SynthOptions.tactile_drop_rate must be in [0, 0.5), got {self.tactile_drop_rate!r}")
        lag = tuple(float(v) for v in self.tactile_lag_ms)
        if len(lag) != 2 or not 0.0 <= lag[0] <= lag[1] <= 500.0:
            raise ConfigError(f"SynthOptions.tactile_lag_ms must be (lo, hi) with 0 <= lo <= hi <= 500, got "
                              f"{self.tactile_lag_ms!r}")
        if lag[1] - lag[0] >= 1000.0 / self.tactile_rate_hz:
            raise ConfigError(f"SynthOptions.tactile_lag_ms spread {lag[1] - lag[0]} ms must be below the frame "
                              f"period {1000.0 / self.tactile_rate_hz:.1f} ms (stamps would reorder)")
        object.__setattr__(self, "tactile_lag_ms", lag)
        self.script_config()  # validates motion_time_scale and the repeat range

    # -- presets ------------------------------------------------------------------------------------
    @classmethod
    def sample(cls, **overrides: Any) -> "SynthOptions":
        """The small sample set shipped under ``bags/``: a few MB for three episodes.

        Shorter free-space motion and 2-3 repeats; JPEG topics (RGB at 224x168, tactile at 128x96). The
        sensor rates, the drivers' timing and the contact time constants are those of the real set.
        """
        preset = dict(rgb_size=(224, 168), compressed_rgb=True, tactile_size=(128, 96), compressed_tactile=True,
                      jpeg_quality=70, motion_time_scale=0.4, min_repeats=2, max_repeats=3)
        return cls(**{**preset, **overrides})

    @classmethod
    def paper_scale(cls, **overrides: Any) -> "SynthOptions":
        """The default for the paper-scale set (429 episodes): full resolution, JPEG-compressed topics.

        Raw 640x480 rgb8 plus two raw 320x240 tactile streams are ~39 MB/s of recording, ~220 GB for
        the whole set; with JPEG (quality 90) it is ~13 GB, 1/17 of that (benchmarks/bench_synth.py). The
        cost is JPEG loss (block artefacts on the camera and on the GelSight frames, which real Minis
        stream as MJPG anyway) and a decode per frame at export time.
        """
        preset = dict(compressed_rgb=True, compressed_tactile=True, jpeg_quality=90)
        return cls(**{**preset, **overrides})

    # -- derived ------------------------------------------------------------------------------------
    def script_config(self) -> ScriptConfig:
        return ScriptConfig(motion_time_scale=self.motion_time_scale, min_repeats=self.min_repeats,
                            max_repeats=self.max_repeats)

    def topic(self, stream: str) -> str:
        """The topic that ``stream`` (one of :data:`STREAMS`) is written to."""
        base, compressed = {
            "rgb": (self.rgb_topic, self.compressed_rgb),
            "tactile_left": (self.tactile_left_topic, self.compressed_tactile),
            "tactile_right": (self.tactile_right_topic, self.compressed_tactile),
        }[stream]
        return f"{base}/compressed" if compressed else base

    def compressed(self, stream: str) -> bool:
        return self.compressed_rgb if stream == "rgb" else self.compressed_tactile

    def to_dict(self) -> dict[str, Any]:
        data = asdict(self)
        for key, value in data.items():
            if isinstance(value, tuple):
                data[key] = list(value)
        return data

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> "SynthOptions":
        known = {f.name for f in fields(cls)}
        unknown = set(data) - known
        if unknown:
            raise ConfigError(f"SynthOptions: unknown field(s) {sorted(unknown)}")
        return cls(**{k: tuple(v) if isinstance(v, list) else v for k, v in data.items()})


# ---------------------------------------------------------------------------------------------------
# Driver timing
# ---------------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class StreamSchedule:
    """When each published frame of one stream was captured, stamped and received.

    ``capture_s`` is on the episode's true clock (seconds from its start); ``stamp_ns`` is the message's
    ``header.stamp``; ``log_time_ns`` the recorder's receive time (the bag's log time).
    """

    stream: str
    capture_s: np.ndarray  # (N,) float64
    stamp_ns: np.ndarray  # (N,) int64, strictly increasing
    log_time_ns: np.ndarray  # (N,) int64, >= stamp_ns
    dropped: int = 0
    driver: dict[str, float] = field(default_factory=dict)

    def __len__(self) -> int:
        return int(self.capture_s.shape[0])


def rgb_schedule(duration_s: float, t0_ns: int, rate_hz: float, rng: np.random.Generator) -> StreamSchedule:
    """A realsense-ros colour stream: hardware capture stamps, received a few milliseconds later."""
    count = int(math.floor(duration_s * rate_hz)) + 1
    capture = np.arange(count) / rate_hz + rng.normal(0.0, 1.5e-4, count)  # hardware-timestamped frames
    capture = np.maximum.accumulate(np.clip(capture, 0.0, None))
    stamp = t0_ns + np.round(capture * 1e9).astype(np.int64)
    stamp = _strictly_increasing(stamp)
    transport_base_ms = float(rng.uniform(3.0, 8.0))
    transport = transport_base_ms + rng.exponential(1.5, count)  # USB + driver + DDS to the recorder
    log = stamp + np.round(transport * 1e6).astype(np.int64)
    return StreamSchedule("rgb", capture, stamp, log, 0, {"transport_base_ms": round(transport_base_ms, 4)})


def tactile_schedule(stream: str, duration_s: float, t0_ns: int, rate_hz: float, lag_ms: tuple[float, float],
                      drop_rate: float, rng: np.random.Generator) -> StreamSchedule:
    """One GelSight driver: its own frame clock, stamped at publish time (capture + lag), some frames lost."""
    rate_error = float(rng.uniform(-0.003, 0.003))  # the sensor's own oscillator
    period = 1.0 / (rate_hz * (1.0 + rate_error))
    phase = float(rng.uniform(0.0, period))  # not phase-locked to the camera or to the other finger
    count = int(math.floor((duration_s - phase) / period)) + 1
    capture = phase + np.arange(count) * period + rng.normal(0.0, 1.2e-3, count)  # USB frame timing
    capture = np.clip(capture, 0.0, None)
    lo, hi = lag_ms
    base = float(rng.uniform(lo + 0.1 * (hi - lo), lo + 0.5 * (hi - lo)))
    lag = np.clip(base + rng.gamma(2.0, 0.12 * (hi - lo), count) - 0.1 * (hi - lo), lo, hi)  # right-skewed
    keep = rng.random(count) >= drop_rate
    capture, lag = capture[keep], lag[keep]
    order = np.argsort(capture, kind="stable")
    capture, lag = capture[order], lag[order]
    stamp = t0_ns + np.round((capture + lag * 1e-3) * 1e9).astype(np.int64)  # stamped when published
    stamp = _strictly_increasing(stamp)
    log = stamp + np.round(rng.uniform(0.2, 2.0, stamp.shape[0]) * 1e6).astype(np.int64)
    driver = {"rate_error": round(rate_error, 6), "phase_s": round(phase, 6), "lag_base_ms": round(base, 4),
              "lag_mean_ms": round(float(lag.mean()) if lag.size else 0.0, 4)}
    return StreamSchedule(stream, capture, stamp, log, int(count - keep.sum()), driver)


def _strictly_increasing(stamps: np.ndarray) -> np.ndarray:
    # Keeps stamps unique and ordered even if jitter happens to collide two of them (1 ns apart).
    offsets = np.arange(stamps.shape[0], dtype=np.int64)
    return np.maximum.accumulate(stamps - offsets) + offsets


# ---------------------------------------------------------------------------------------------------
# Episodes
# ---------------------------------------------------------------------------------------------------


def episode_name(task: str, index: int) -> str:
    return f"{task}_{index:04d}"


def episode_seed_sequence(seed: int, task: str, index: int) -> np.random.SeedSequence:
    """The root of all randomness of one episode: a function of (seed, task, index) only."""
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ConfigError(f"seed must be a non-negative integer, got {seed!r}")
    if isinstance(index, bool) or not isinstance(index, (int, np.integer)) or index < 0:
        raise ConfigError(f"episode index must be a non-negative integer, got {index!r}")
    return np.random.SeedSequence([int(seed), zlib.crc32(task.encode("utf-8")), int(index)])


@dataclass(frozen=True)
class SynthFrame:
    """One published frame: which stream, its index in that stream, its times and the RGB image."""

    stream: str
    index: int
    capture_ns: int  # true capture time (the instant the image shows)
    stamp_ns: int  # header.stamp
    log_time_ns: int  # receive time
    image: np.ndarray  # (H, W, 3) uint8 RGB


class RenderedEpisode:
    """An episode ready to render: script, annotation, driver schedules and the renderers.

    Frames are rendered on demand (:meth:`frames`, :meth:`frame`), so an episode costs memory for one
    frame at a time; every frame is a pure function of the episode seed and its index.
    """

    def __init__(self, task: str, index: int, seed: int, options: SynthOptions) -> None:
        if task not in TASK_NAMES:
            raise ConfigError(f"no synthetic episodes for task {task!r}; available: {TASK_NAMES}")
        self.task, self.index, self.seed, self.options = task, int(index), int(seed), options
        self.name = episode_name(task, index)
        root = episode_seed_sequence(seed, task, index)
        script_ss, light_ss, scene_ss, left_ss, right_ss, timing_ss = root.spawn(6)
        self.script: EpisodeScript = build_script(task, np.random.default_rng(script_ss), options.script_config(),
                                                  lighting_rng=np.random.default_rng(light_ss))
        timing = np.random.default_rng(timing_ss)
        self.t0_ns = (_EPOCH_S + int(timing.integers(0, 30 * 86400))) * 1_000_000_000 + int(timing.integers(0, 10**9))
        self.annotation: EpisodeAnnotation = self.script.to_annotation(self.name, self.t0_ns)
        duration = self.script.duration_s
        self.schedules: dict[str, StreamSchedule] = {
            "rgb": rgb_schedule(duration, self.t0_ns, options.rgb_rate_hz, timing),
            "tactile_left": tactile_schedule("tactile_left", duration, self.t0_ns, options.tactile_rate_hz,
                                              options.tactile_lag_ms, options.tactile_drop_rate, timing),
            "tactile_right": tactile_schedule("tactile_right", duration, self.t0_ns, options.tactile_rate_hz,
                                               options.tactile_lag_ms, options.tactile_drop_rate, timing),
        }
        self.scene = SceneRenderer(self.script.objects, options.rgb_size, np.random.default_rng(scene_ss))
        # A JPEG topic adds its own artefacts; a raw one carries the sensor's MJPG artefacts.
        gel_jpeg = None if options.compressed_tactile else 90
        self.gelsights = {
            "tactile_left": GelSightRenderer(options.tactile_size, "left", np.random.default_rng(left_ss), gel_jpeg),
            "tactile_right": GelSightRenderer(options.tactile_size, "right", np.random.default_rng(right_ss), gel_jpeg),
        }

    @property
    def duration_s(self) -> float:
        return self.script.duration_s

    def image(self, stream: str, index: int) -> np.ndarray:
        """Frame ``index`` of ``stream`` (RGB uint8), rendered from the state at its capture time."""
        if stream not in self.schedules:
            raise ConfigError(f"{self.name}: unknown stream {stream!r}; streams are {STREAMS}")
        schedule = self.schedules[stream]
        if not 0 <= index < len(schedule):
            raise ConfigError(f"{self.name}: {stream} has {len(schedule)} frames, no index {index}")
        t = float(schedule.capture_s[index])
        if stream == "rgb":
            return self.scene.render(self.script.scene_state(t), noise_index=index)
        return self.gelsights[stream].render(self.script.contact_state(t), frame_index=index)

    def frame(self, stream: str, index: int) -> SynthFrame:
        schedule = self.schedules[stream]
        return SynthFrame(stream, index, self.t0_ns + int(round(float(schedule.capture_s[index]) * 1e9)),
                          int(schedule.stamp_ns[index]), int(schedule.log_time_ns[index]), self.image(stream, index))

    def frames(self, streams: Sequence[str] = STREAMS) -> Iterator[SynthFrame]:
        """Frames of ``streams`` in receive (log-time) order, as a recorder would write them."""
        order = [(int(t), STREAMS.index(s), s, i) for s in streams for i, t in enumerate(self.schedules[s].log_time_ns)]
        order.sort()
        for _, _, stream, index in order:
            yield self.frame(stream, index)

    def manifest(self) -> dict[str, Any]:
        """``synth.json``: generator settings, the driver timing and the episode's ground-truth facts."""
        return {
            **_manifest_key(self.task, self.index, self.seed, self.options),
            "episode": self.name,
            "t0_ns": self.t0_ns,
            "duration_s": round(self.duration_s, 6),
            "streams": {
                s: {"topic": self.options.topic(s), "frames": len(sch), "dropped": sch.dropped, "driver": sch.driver}
                for s, sch in self.schedules.items()
            },
            "facts": self.script.facts,
        }


def render_episode(task: str, index: int, seed: int, options: SynthOptions | None = None) -> RenderedEpisode:
    """Episode ``index`` of ``task`` under ``seed``, ready to iterate without writing a bag."""
    return RenderedEpisode(task, index, seed, options if options is not None else SynthOptions())


def _manifest_key(task: str, index: int, seed: int, options: SynthOptions) -> dict[str, Any]:
    """What determines an episode's content: equal keys, equal bags (``overwrite`` changes nothing)."""
    return {
        "format": "skillformer.synth",
        "version": SYNTH_VERSION,
        "task": task,
        "index": int(index),
        "seed": int(seed),
        "options": {k: v for k, v in options.to_dict().items() if k != "overwrite"},
    }


def _is_generated_with(path: Path, key: Mapping[str, Any]) -> bool:
    """True if ``path`` is a complete bag whose ``synth.json`` has ``key``."""
    try:
        found = json.loads((path / MANIFEST_FILENAME).read_text())
    except (OSError, json.JSONDecodeError):
        return False
    complete = (path / "metadata.yaml").is_file() and (path / ANNOTATION_FILENAME).is_file()
    return complete and all(found.get(k) == v for k, v in key.items())


def generate_episode(task: str, index: int, seed: int, out_dir: str | Path, options: SynthOptions | None = None,
                     skip_existing: bool = False) -> Path:
    """Render episode ``index`` of ``task`` and write it as ``<out_dir>/<task>_<NNNN>``; returns the path.

    An existing directory is replaced with ``options.overwrite``; with ``skip_existing`` it is kept if its
    ``synth.json`` says it was generated with the same task, index, seed and options; otherwise
    :class:`BagError`.
    """
    from ..bag import BagWriter  # here, so that render-only users need no rosbags

    options = options if options is not None else SynthOptions()
    path = Path(out_dir) / episode_name(task, index)
    if path.exists() and not options.overwrite:
        # Checked before rendering anything, so that resuming a large run costs next to nothing.
        if skip_existing and _is_generated_with(path, _manifest_key(task, index, seed, options)):
            return path
        raise BagError(f"{path} exists already and was not generated with these settings "
                       "(set SynthOptions.overwrite, or --overwrite, to replace it)")
    episode = render_episode(task, index, seed, options)
    quality = options.jpeg_quality
    with BagWriter(path, storage=options.storage, overwrite=options.overwrite) as bag:
        for stream in STREAMS:
            bag.add_image_topic(options.topic(stream), compressed=options.compressed(stream), qos="reliable")
        for frame in episode.frames():
            topic = options.topic(frame.stream)
            if options.compressed(frame.stream):
                bag.write_compressed(topic, frame.stamp_ns, frame.image, fmt="jpeg", quality=quality,
                                     frame_id=_FRAME_IDS[frame.stream], log_time_ns=frame.log_time_ns)
            else:
                encoding = "rgb8" if frame.stream == "rgb" else options.tactile_encoding
                bag.write_image(topic, frame.stamp_ns, frame.image, encoding=encoding,
                                frame_id=_FRAME_IDS[frame.stream], log_time_ns=frame.log_time_ns)
        bag.add_json(ANNOTATION_FILENAME, episode.annotation.to_dict())
        bag.add_json(MANIFEST_FILENAME, episode.manifest())
    return path


def _init_worker() -> None:
    # One process per core: OpenCV's own thread pool would only oversubscribe the cores.
    cv2.setNumThreads(1)


def _generate_job(args: tuple[str, int, int, str, dict[str, Any], bool]) -> str:
    task, index, seed, out_dir, options, skip_existing = args
    return str(generate_episode(task, index, seed, out_dir, SynthOptions.from_dict(options), skip_existing))


def generate_dataset(
    tasks: Sequence[str],
    episodes: int | Mapping[str, int],
    seed: int,
    out_dir: str | Path,
    options: SynthOptions | None = None,
    workers: int = 2,
    progress: bool = True,
    skip_existing: bool = True,
) -> list[Path]:
    """Generate ``episodes`` (per task, or a count for every task) bags under ``out_dir`` in a process pool.

    Returns the bag paths in (task, index) order. Episodes whose bag already exists with the same
    settings are kept (``skip_existing``), so an interrupted run resumes where it stopped.
    """
    options = options if options is not None else SynthOptions()
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise ConfigError(f"workers must be a positive integer, got {workers!r}")
    counts: dict[str, int] = {}
    for task in tasks:
        if task not in TASK_NAMES:
            raise ConfigError(f"no synthetic episodes for task {task!r}; available: {TASK_NAMES}")
        n = episodes[task] if isinstance(episodes, Mapping) else episodes
        if isinstance(n, bool) or not isinstance(n, int) or n < 0:
            raise ConfigError(f"episodes for {task!r} must be a non-negative integer, got {n!r}")
        counts[task] = n
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    jobs = [(task, i, int(seed), str(out), options.to_dict(), skip_existing) for task in counts for i in range(counts[task])]
    from tqdm import tqdm

    bar = tqdm(total=len(jobs), unit="episode", desc="synth", disable=not progress)
    results: dict[int, str] = {}
    try:
        if workers == 1 or len(jobs) <= 1:
            for n, job in enumerate(jobs):
                results[n] = _generate_job(job)
                bar.update(1)
        else:
            # "spawn", not fork: a forked child of a process whose OpenCV thread pool has run can deadlock
            # on that pool's lock (it happens as soon as the caller rendered anything itself).
            context = multiprocessing.get_context("spawn")
            with ProcessPoolExecutor(max_workers=min(workers, len(jobs)), mp_context=context,
                                     initializer=_init_worker) as pool:
                futures = {pool.submit(_generate_job, job): n for n, job in enumerate(jobs)}
                pending = set(futures)
                try:
                    while pending:
                        done, pending = wait(pending, return_when=FIRST_EXCEPTION)
                        for future in done:
                            results[futures[future]] = future.result()  # re-raises a worker's error here
                            bar.update(1)
                except BaseException:
                    for future in pending:  # do not run the rest of the queue after a failure
                        future.cancel()
                    raise
    finally:
        bar.close()
    return [Path(results[n]) for n in range(len(jobs))]


def directory_size_bytes(path: str | Path) -> int:
    """Total size of the files under ``path`` (for reports)."""
    total = 0
    for root, _, files in os.walk(path):
        for name in files:
            total += os.path.getsize(os.path.join(root, name))
    return total

