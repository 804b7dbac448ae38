"""Deterministic moving-pattern recordings for tests and benchmarks of the bag tools.

A pattern bag has the three UMI-Tac image topics with the drivers' rates, sizes and stamping habits
(camera stamped at capture; GelSight stamped at publish time, so late and jittery, with dropped frames)
and an ``annotations.json`` that splits the episode evenly over the task's skills. Every frame is a
shifted copy of a smooth per-stream picture, so any frame can be regenerated from (stream, index)
with :func:`pattern_frame` and exported frames can be checked pixel by pixel. This is independent of the
photo-realistic generator in :mod:`skillformer_core.synth`; it exists so the bag reader and exporter
can be tested (and timed) with exactly known content.
"""

from __future__ import annotations

import functools
import random
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .annotations import EpisodeAnnotation, SkillInstance
from ..bag import BagWriter
from ..errors import ConfigError
from ..streams import DEFAULT_RGB_TOPIC, DEFAULT_TACTILE_LEFT_TOPIC, DEFAULT_TACTILE_RIGHT_TOPIC
from ..tasks import builtin_task

__all__ = ["PatternBagSpec", "PatternBag", "pattern_frame", "pattern_timing", "receive_order", "write_pattern_bag"]

_NS_PER_S = 1_000_000_000
#: An arbitrary but realistic epoch (2023-11-14) for header stamps.
_T0_NS = 1_700_000_000_000_000_000


@dataclass(frozen=True)
class PatternBagSpec:
    """What to record. Sizes are (W, H)."""

    episode: str
    task: str = "lamp_replacement"
    duration_s: float = 4.0
    rgb_size: tuple[int, int] = (640, 480)
    tactile_size: tuple[int, int] = (320, 240)
    rgb_hz: float = 30.0
    tactile_hz: float = 25.0
    #: raw encoding of the camera (ignored when rgb_compressed) and of the tactile sensors
    rgb_encoding: str = "rgb8"
    tactile_encoding: str = "bgr8"
    #: None: raw sensor_msgs/Image; "jpeg"/"png": CompressedImage on ``<topic>/compressed``
    rgb_compressed: str | None = None
    jpeg_quality: int = 90
    storage: str = "mcap"
    #: tactile publish-time stamping: mean lag and uniform jitter (ms); probability of a dropped frame
    tactile_lag_ms: float = 15.0
    tactile_jitter_ms: float = 4.0
    drop_probability: float = 0.02
    #: receive (log) time after the header stamp, ms
    transport_delay_ms: float = 3.0
    seed: int = 0
    start_ns: int = _T0_NS

    def __post_init__(self) -> None:
        if self.duration_s <= 0:
            raise ConfigError(f"duration_s must be > 0, got {self.duration_s}")
        if self.rgb_compressed not in (None, "jpeg", "png"):
            raise ConfigError(f"rgb_compressed must be None, 'jpeg' or 'png', got {self.rgb_compressed!r}")
        if not 0.0 <= self.drop_probability < 1.0:
            raise ConfigError(f"drop_probability must be in [0, 1), got {self.drop_probability}")

    @property
    def rgb_topic(self) -> str:
        return DEFAULT_RGB_TOPIC + ("/compressed" if self.rgb_compressed else "")


@dataclass
class PatternBag:
    """A written pattern bag and its ground truth: per stream, (frame index, header stamp) written."""

    path: Path
    spec: PatternBagSpec
    topics: tuple[str, str, str]
    frames: tuple[list[tuple[int, int]], ...] = field(default_factory=tuple)
    annotation: EpisodeAnnotation | None = None

    def index_of(self, stream: int, stamp_ns: int) -> int:
        """The frame index that was written on ``stream`` with header stamp ``stamp_ns``."""
        for index, stamp in self.frames[stream]:
            if stamp == stamp_ns:
                return index
        raise KeyError(f"no frame with stamp {stamp_ns} on stream {stream}")

    def frame(self, stream: int, stamp_ns: int) -> np.ndarray:
        size = self.spec.rgb_size if stream == 0 else self.spec.tactile_size
        return pattern_frame(stream, self.index_of(stream, stamp_ns), size, self.spec.seed)


@functools.lru_cache(maxsize=16)
def _base_picture(stream: int, size: tuple[int, int], seed: int) -> np.ndarray:
    """A smooth, colourful (2H, 2W, 3) picture, different per stream and seed; frames are crops of it."""
    w, h = size
    rng = np.random.default_rng([seed, stream])
    y, x = np.mgrid[0 : 2 * h, 0 : 2 * w].astype(np.float32)
    picture = np.zeros((2 * h, 2 * w, 3), dtype=np.float32)
    for c in range(3):
        fx, fy = rng.uniform(0.5, 3.0, size=2) * 2 * np.pi / (2 * w), rng.uniform(0.5, 3.0) * 2 * np.pi / (2 * h)
        phase = rng.uniform(0, 2 * np.pi)
        picture[..., c] = 128 + 90 * np.sin(fx[0] * x + fy * y + phase) * np.cos(fx[1] * y * 0.7 + phase)
    return np.clip(picture, 0, 255).astype(np.uint8)


def pattern_frame(stream: int, index: int, size: tuple[int, int], seed: int = 0) -> np.ndarray:
    """Frame ``index`` of ``stream`` (0 rgb, 1 left, 2 right): RGB uint8 ``(H, W, 3)``.

    The window onto the stream's picture moves a few pixels per frame (wrapping), so consecutive frames
    differ everywhere and every frame is distinct for a long time.
    """
    w, h = size
    base = _base_picture(stream, (w, h), seed)
    dx = (index * 7) % w
    dy = (index * 5) % h
    return np.ascontiguousarray(base[dy : dy + h, dx : dx + w])


def _even_annotation(spec: PatternBagSpec, end_ns: int) -> EpisodeAnnotation:
    task = builtin_task(spec.task)
    n = task.num_skills
    span = (end_ns - spec.start_ns) // n
    skills = []
    for k, name in enumerate(task.skill_names):
        start = spec.start_ns + k * span
        # A small gap between skills, so targets show the "between instances" case too.
        end = start + span - span // 20
        skills.append(SkillInstance(name, task.skill(name).progress_type, start, end, 1))
    return EpisodeAnnotation(task=task.name, episode=spec.episode, skills=tuple(skills))


def pattern_timing(spec: PatternBagSpec) -> list[tuple[int, int, int, int]]:
    """When each frame of ``spec`` is stamped and received: ``(log_time_ns, stream, index, stamp_ns)`` in
    log (receive) order, streams 0 rgb, 1 left, 2 right. What :func:`write_pattern_bag` records, and, without
    the pixels, the driver-form input the synchronizer's tests and ``benchmarks/bench_sync_wait.py`` replay.
    """
    rng = random.Random(spec.seed)
    events: list[tuple[int, int, int, int]] = []  # (log_time_ns, stream, index, stamp_ns)
    delay_ns = int(spec.transport_delay_ms * 1e6)
    rgb_period = int(_NS_PER_S / spec.rgb_hz)
    for k in range(int(spec.duration_s * spec.rgb_hz)):
        stamp = spec.start_ns + k * rgb_period
        events.append((stamp + delay_ns, 0, k, stamp))
    tac_period = int(_NS_PER_S / spec.tactile_hz)
    for stream in (1, 2):
        last = 0
        phase = rng.randrange(tac_period)
        for k in range(int(spec.duration_s * spec.tactile_hz)):
            if rng.random() < spec.drop_probability:
                continue
            jitter = rng.uniform(-spec.tactile_jitter_ms, spec.tactile_jitter_ms)
            stamp = spec.start_ns + phase + k * tac_period + int((spec.tactile_lag_ms + jitter) * 1e6)
            stamp = max(stamp, last + 1)  # publish-time stamps of one driver never go backwards
            last = stamp
            events.append((stamp + delay_ns, stream, k, stamp))
    events.sort()
    return events


def receive_order(timing: list[tuple[int, int, int, int]], latency_ms: tuple[tuple[float, float], ...],
                  seed: int = 0) -> list[tuple[int, int, int]]:
    """``(receive_ns, stream, stamp_ns)`` in receive order: each frame of ``timing`` (:func:`pattern_timing`)
    received ``latency_ms[stream]`` (uniform low-high) after its stamp, each stream in its own order."""
    rng = random.Random(seed)
    out, last = [], [0] * len(latency_ms)
    for _, stream, _, stamp in sorted(timing, key=lambda e: (e[1], e[3])):
        low, high = latency_ms[stream]
        received = max(last[stream], stamp + round(rng.uniform(low, high) * 1e6))
        last[stream] = received
        out.append((received, stream, stamp))
    return sorted(out)


def write_pattern_bag(path: str | Path, spec: PatternBagSpec) -> PatternBag:
    """Write a pattern bag (atomically, with its annotations.json) and return its ground truth."""
    path = Path(path)
    topics = (spec.rgb_topic, DEFAULT_TACTILE_LEFT_TOPIC, DEFAULT_TACTILE_RIGHT_TOPIC)
    events = pattern_timing(spec)
    frames: tuple[list[tuple[int, int]], ...] = ([], [], [])
    end_ns = max(e[3] for e in events)
    annotation = _even_annotation(spec, end_ns)
    with BagWriter(path, storage=spec.storage) as bag:
        bag.add_image_topic(topics[0], compressed=spec.rgb_compressed is not None)
        bag.add_image_topic(topics[1], qos="sensor_data")
        bag.add_image_topic(topics[2], qos="sensor_data")
        for log_ns, stream, index, stamp in events:
            size = spec.rgb_size if stream == 0 else spec.tactile_size
            image = pattern_frame(stream, index, size, spec.seed)
            if stream == 0 and spec.rgb_compressed:
                bag.write_compressed(topics[0], stamp, image, spec.rgb_compressed, spec.jpeg_quality,
                                     frame_id="camera_color_optical_frame", log_time_ns=log_ns)
            else:
                encoding = spec.rgb_encoding if stream == 0 else spec.tactile_encoding
                bag.write_image(topics[stream], stamp, image, encoding, frame_id=f"stream{stream}",
                                log_time_ns=log_ns)
            frames[stream].append((index, stamp))
        bag.add_json("annotations.json", annotation.to_dict())
    return PatternBag(path=path, spec=spec, topics=topics, frames=frames, annotation=annotation)

