"""Motion primitives of the episode scripts: eased scalar tracks of time and smooth random wobble.

A :class:`Track` holds one scripted quantity (a camera coordinate, the finger gap, the grip force, ...)
as a constant broken by chronological, non-overlapping transitions, each shaped by one of the
:data:`EASES`. A :class:`Wobble` adds the small, smooth zero-mean noise of a human hand on top.
"""

from __future__ import annotations

import bisect
import math
from typing import Callable, Mapping

import numpy as np

from ..errors import ConfigError

__all__ = ["EASES", "Track", "Wobble"]


def _minjerk(x: float) -> float:
    return x * x * x * (10.0 + x * (-15.0 + 6.0 * x))


#: Easing profiles tau in [0, 1] -> [0, 1]. "reach" keeps some velocity at both ends (a human reach
#: never really stands still), so that every instant of a reach looks different from the previous one.
EASES: Mapping[str, Callable[[float], float]] = {
    "linear": lambda x: x,
    "smooth": lambda x: x * x * (3.0 - 2.0 * x),
    "minjerk": _minjerk,
    "reach": lambda x: 0.3 * x + 0.7 * _minjerk(x),
    "in": lambda x: x * x,
    "out": lambda x: 1.0 - (1.0 - x) * (1.0 - x),
}


class Track:
    """A scalar signal of time: constant, except during chronological, non-overlapping transitions."""

    def __init__(self, name: str, initial: float) -> None:
        self.name = name
        self.initial = float(initial)
        self._starts: list[float] = []
        self._segments: list[tuple[float, float, float, float, Callable[[float], float]]] = []

    @property
    def end_s(self) -> float:
        return self._segments[-1][1] if self._segments else -math.inf

    @property
    def final(self) -> float:
        return self._segments[-1][3] if self._segments else self.initial

    def move_to(self, value: float, t0: float, t1: float, ease: str = "smooth") -> None:
        """Go from the current value to ``value`` during ``[t0, t1]``."""
        if ease not in EASES:
            raise ConfigError(f"track {self.name!r}: unknown ease {ease!r}; known: {sorted(EASES)}")
        if t1 < t0:
            raise ConfigError(f"track {self.name!r}: transition ends at {t1} before it starts at {t0}")
        if t0 < self.end_s - 1e-9:
            raise ConfigError(f"track {self.name!r}: transition at {t0:.3f} s overlaps the previous one "
                              f"ending at {self.end_s:.3f} s")
        self._starts.append(float(t0))
        self._segments.append((float(t0), float(t1), self.final, float(value), EASES[ease]))

    def __call__(self, t: float) -> float:
        i = bisect.bisect_right(self._starts, t) - 1
        if i < 0:
            return self.initial
        t0, t1, v0, v1, ease = self._segments[i]
        if t >= t1:
            return v1
        return v0 + (v1 - v0) * ease((t - t0) / (t1 - t0))


class Wobble:
    """A smooth zero-mean random signal: a few sinusoids with random frequencies and phases."""

    def __init__(self, rng: np.random.Generator, amplitude: float, freq_hz: tuple[float, float], terms: int = 4) -> None:
        self.freqs = rng.uniform(*freq_hz, size=terms) * 2.0 * math.pi
        self.phases = rng.uniform(0.0, 2.0 * math.pi, size=terms)
        weights = rng.uniform(0.5, 1.0, size=terms)
        self.weights = amplitude * weights / math.sqrt(float(np.sum(weights**2)) / 2.0)  # RMS ~ amplitude/sqrt2

    def __call__(self, t: float) -> float:
        return float(np.dot(self.weights, np.sin(self.freqs * t + self.phases)))
