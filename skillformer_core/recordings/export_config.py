"""How recordings become episodes (:class:`ExportConfig`) and what an export did (:class:`ExportReport`).

:mod:`.export` runs the pipeline; the config's :meth:`ExportConfig.fingerprint` decides whether an
episode exported earlier is still current.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import ConfigError
from ..images import DEFAULT_PASSTHROUGH, RAW_ENCODINGS
from ..streams import DEFAULT_RGB_TOPIC, DEFAULT_TACTILE_LEFT_TOPIC, DEFAULT_TACTILE_RIGHT_TOPIC, PerStreamSettings
from ..sync.rates import TickResampler
from ..sync.stamps import check_stamp_source
from ..sync.policy import SyncConfig

__all__ = ["ExportConfig", "ExportReport", "DEFAULT_EXPORT_SYNC", "BAD_FRAME_POLICIES"]

#: ExportConfig.on_bad_frame values.
BAD_FRAME_POLICIES = ("fail", "skip")

#: Offline defaults equal the live sync node's (config/nodes/sync.yaml): slop 40 ms, queue 30.
DEFAULT_EXPORT_SYNC = SyncConfig(queue_size=30, max_interval_ns=40_000_000, age_penalty=0.0)


def _check_size(name: str, value: Any) -> tuple[int, int]:
    try:
        w, h = value
    except (TypeError, ValueError):
        raise ConfigError(f"{name} must be (W, H), got {value!r}") from None
    for v in (w, h):
        if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or not 1 <= v <= 4096:
            raise ConfigError(f"{name} must be (W, H) with integers in [1, 4096], got {value!r}")
    return int(w), int(h)


@dataclass(frozen=True)
class ExportConfig(PerStreamSettings):
    """How recordings become episodes; an invalid field raises ConfigError."""

    #: wrist camera topic (sensor_msgs/Image or CompressedImage; the type is read from the bag)
    rgb_topic: str = DEFAULT_RGB_TOPIC
    #: left / right GelSight topics
    tactile_left_topic: str = DEFAULT_TACTILE_LEFT_TOPIC
    tactile_right_topic: str = DEFAULT_TACTILE_RIGHT_TOPIC
    #: exported frame sizes (W, H)
    rgb_size: tuple[int, int] = (64, 48)
    tactile_size: tuple[int, int] = (64, 48)
    #: ticks of the linear ramp of discrete skills (annotations.progress_targets)
    ramp_frames: int = 5
    #: conditional skills' targets: "terminal" (the outcome at the terminal tick) or "ramp" (the
    #: discrete ramp to the outcome), see annotations.progress_targets
    conditional_targets: str = "terminal"
    #: synchronizer options (slop, queue, age penalty, lower bounds)
    sync: SyncConfig = field(default_factory=lambda: DEFAULT_EXPORT_SYNC)
    #: fraction of episodes assigned to the test split (deterministic from the episode id)
    test_fraction: float = 0.1
    #: stamp source per stream, as the nodes' rgb_stamp_source / tactile_stamp_source: "header", "receipt"
    #: (the bag's log time, the recorder's clock on arrival) or "auto" (header; log time for a stream whose
    #: header stamps are zero or frozen)
    rgb_stamp_source: str = "auto"
    tactile_stamp_source: str = "auto"
    #: channel order of "passthrough" / "8UCn" images, as the nodes' *_passthrough_encoding
    rgb_passthrough_encoding: str = DEFAULT_PASSTHROUGH
    tactile_passthrough_encoding: str = DEFAULT_PASSTHROUGH
    #: resample the synchronized sets to this tick rate (a model's training rate), as the inference node
    #: does with rate_adaptation resample; None: every set is one tick
    tick_rate_hz: float | None = None
    #: what a bad frame does to its episode: "fail" (export nothing, name every bad frame) or "skip"
    #: (drop it as the live nodes do and record it in the episode's ``bad_frames``)
    on_bad_frame: str = "fail"

    def __post_init__(self) -> None:
        for name in ("rgb_topic", "tactile_left_topic", "tactile_right_topic"):
            value = getattr(self, name)
            if not isinstance(value, str) or not value.startswith("/") or len(value) < 2:
                raise ConfigError(f"{name} must be an absolute topic name, got {value!r}")
        if len(set(self.topics)) != 3:
            raise ConfigError(f"rgb/tactile topics must be three different topics, got {list(self.topics)}")
        object.__setattr__(self, "rgb_size", _check_size("rgb_size", self.rgb_size))
        object.__setattr__(self, "tactile_size", _check_size("tactile_size", self.tactile_size))
        if isinstance(self.ramp_frames, bool) or not isinstance(self.ramp_frames, int) or self.ramp_frames < 1:
            raise ConfigError(f"ramp_frames must be an integer >= 1, got {self.ramp_frames!r}")
        if self.conditional_targets not in ("terminal", "ramp"):
            raise ConfigError(f"conditional_targets must be terminal or ramp, got {self.conditional_targets!r}")
        if not isinstance(self.sync, SyncConfig):
            raise ConfigError(f"sync must be a SyncConfig, got {type(self.sync).__name__}")
        if self.sync.min_interval_ns is not None and len(self.sync.min_interval_ns) != 3:
            raise ConfigError(f"sync.min_interval_ns needs 3 entries (rgb, left, right), got {self.sync.min_interval_ns}")
        if not isinstance(self.test_fraction, (int, float)) or not 0.0 <= self.test_fraction <= 1.0:
            raise ConfigError(f"test_fraction must be in [0, 1], got {self.test_fraction!r}")
        check_stamp_source("rgb_stamp_source", self.rgb_stamp_source)
        check_stamp_source("tactile_stamp_source", self.tactile_stamp_source)
        for name in ("rgb_passthrough_encoding", "tactile_passthrough_encoding"):
            if getattr(self, name) not in RAW_ENCODINGS:
                raise ConfigError(f"{name} must be one of {sorted(RAW_ENCODINGS)}, got {getattr(self, name)!r}")
        if self.tick_rate_hz is not None:
            TickResampler(self.tick_rate_hz)  # ConfigError for a rate out of range
        if self.on_bad_frame not in BAD_FRAME_POLICIES:
            raise ConfigError(f"on_bad_frame must be one of {', '.join(BAD_FRAME_POLICIES)}, got {self.on_bad_frame!r}")

    @property
    def topics(self) -> tuple[str, str, str]:
        return (self.rgb_topic, self.tactile_left_topic, self.tactile_right_topic)

    def fingerprint(self) -> dict[str, Any]:
        """Everything that changes an episode's content; an episode is reused only if this matches."""
        sync = asdict(self.sync)
        if sync["min_interval_ns"] is not None:
            sync["min_interval_ns"] = list(sync["min_interval_ns"])
        if sync["max_lag_ns"] is None:
            del sync["max_lag_ns"]  # added later: episodes exported before it stay current
        else:
            sync["max_lag_ns"] = list(sync["max_lag_ns"])
        return {
            "topics": list(self.topics),
            "rgb_size": list(self.rgb_size),
            "tactile_size": list(self.tactile_size),
            "ramp_frames": self.ramp_frames,
            "conditional_targets": self.conditional_targets,
            "sync": sync,
            # Options added later enter only when not at their defaults, so that episodes exported before
            # they existed (with what the defaults do to well-stamped bags) stay current.
            **{name: getattr(self, name) for name, default in _LATER_DEFAULTS.items() if getattr(self, name) != default},
        }


#: ExportConfig fields added after episodes were first exported, and their defaults (see fingerprint).
_LATER_DEFAULTS = {"rgb_stamp_source": "auto", "tactile_stamp_source": "auto",
                   "rgb_passthrough_encoding": DEFAULT_PASSTHROUGH,
                   "tactile_passthrough_encoding": DEFAULT_PASSTHROUGH, "tick_rate_hz": None}


@dataclass
class ExportReport:
    """What :func:`export_bags` did."""

    root: Path
    exported: list[dict[str, Any]]    # one row per exported bag: episode, bag, num_ticks, recording_s, export_s
    skipped: list[str]                # episodes already complete with the same settings
    failed: list[tuple[str, str]]     # (bag, error message)
    seconds: float                    # wall time of the whole call

    @property
    def recording_s(self) -> float:
        return float(sum(row["recording_s"] for row in self.exported))

    @property
    def realtime_factor(self) -> float:
        """Seconds of recording exported per second of wall time (exported bags only)."""
        return self.recording_s / self.seconds if self.seconds > 0 else 0.0
