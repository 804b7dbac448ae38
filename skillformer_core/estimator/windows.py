"""Observation windows: which past frames a tick's window holds (paper, Sec. 3.2, eq. tokens).

For a modality with horizon ``H`` and stride ``d``, the window at tick ``t`` holds the frames

    t - (H - 1 - j) * d,   j = 0 .. H - 1        (oldest .. newest; the newest is always ``t``)

so it spans ``history_length(H, d) = (H - 1) * d + 1`` ticks. This module is the only place that
computes these indices: the exporter, training, offline evaluation and the live node all call it, so
a window means the same frames everywhere.

Episode start: indices before the first frame are clamped to 0, i.e. the first frame repeats until
enough history exists (``t=1, H=3, d=2`` gives ``[0, 0, 1]``). The alternative, padding with zero
features, would give the model an input it sees only in the first ticks of every episode; repeating
a real frame looks like "the scene did not change", which is what a robot standing still at the start
also produces. Training and inference both clamp, so the model learns this convention.

Sampling speed (the paper's robustness test "speed x0.5 / x2") multiplies the spacing between sampled
frames, keeping ``H``: :func:`effective_stride` turns a stride and a speed factor into the integer
stride used, ``max(1, floor(stride * speed + 0.5))`` (round half up, never below one tick). Callers
pass the effective stride to :func:`window_indices`; with stride 1, a speed of 0.5 has no effect
because no spacing shorter than one tick exists.
"""

from __future__ import annotations

import math

import numpy as np

from ..errors import ConfigError

__all__ = [
    "history_length",
    "effective_stride",
    "window_indices",
    "window_indices_batch",
]


def _check_positive_int(name: str, value: object) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
        raise ConfigError(f"{name} must be an integer >= 1, got {value!r}")
    return int(value)


def history_length(horizon: int, stride: int) -> int:
    """Ticks a window of ``horizon`` frames with ``stride`` spans: ``(horizon - 1) * stride + 1``."""
    horizon = _check_positive_int("horizon", horizon)
    stride = _check_positive_int("stride", stride)
    return (horizon - 1) * stride + 1


def effective_stride(stride: int, speed: float = 1.0) -> int:
    """Integer stride after scaling the spacing between sampled frames by ``speed``.

    ``max(1, floor(stride * speed + 0.5))``: half-up rounding (Python's ``round`` rounds half to even,
    which would make ``3 * 0.5`` and ``5 * 0.5`` round in different directions).
    """
    stride = _check_positive_int("stride", stride)
    if isinstance(speed, bool) or not isinstance(speed, (int, float)) or not math.isfinite(speed) or speed <= 0:
        raise ConfigError(f"speed must be a finite number > 0, got {speed!r}")
    return max(1, int(math.floor(stride * float(speed) + 0.5)))


def window_indices(t: int, horizon: int, stride: int) -> np.ndarray:
    """Frame indices ``(horizon,)`` int64 of the window ending at tick ``t``, oldest to newest.

    Entry ``j`` is ``max(0, t - (horizon - 1 - j) * stride)``: clamped at the episode start.
    """
    if isinstance(t, bool) or not isinstance(t, (int, np.integer)) or t < 0:
        raise ConfigError(f"tick t must be an integer >= 0, got {t!r}")
    horizon = _check_positive_int("horizon", horizon)
    stride = _check_positive_int("stride", stride)
    offsets = (np.arange(horizon, dtype=np.int64) - (horizon - 1)) * stride  # (H,) <= 0, last is 0
    return np.maximum(int(t) + offsets, 0)


def window_indices_batch(ts: np.ndarray | list[int], horizon: int, stride: int) -> np.ndarray:
    """Vectorised :func:`window_indices`: ticks ``(B,)`` -> indices ``(B, horizon)`` int64."""
    ticks = np.asarray(ts)
    if ticks.ndim != 1:
        raise ConfigError(f"ticks must be a 1-D array, got shape {ticks.shape}")
    if ticks.size and not np.issubdtype(ticks.dtype, np.integer):
        raise ConfigError(f"ticks must be integers, got dtype {ticks.dtype}")
    if ticks.size and int(ticks.min()) < 0:
        raise ConfigError(f"ticks must be >= 0, got min {int(ticks.min())}")
    horizon = _check_positive_int("horizon", horizon)
    stride = _check_positive_int("stride", stride)
    offsets = (np.arange(horizon, dtype=np.int64) - (horizon - 1)) * stride  # (H,)
    return np.maximum(ticks.astype(np.int64)[:, None] + offsets[None, :], 0)  # (B, H)
