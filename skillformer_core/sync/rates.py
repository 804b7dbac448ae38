"""Tick rates: the rate a model was trained at, and sensor rates that differ from it.

A model's observation windows are counted in ticks (``rgb_stride: 4`` = four synchronized sets back),
so they span the time the model was trained on only at the training tick rate. The shipped models were
trained on 25 Hz sets (the GelSight Mini's rate); GelSight's own ROS 2 example publishes at 20 Hz and a
D455 runs at 15, 30 or 60 Hz, so live sets can come at another rate than the model knows.

* :func:`trained_tick_rate`: the training tick rate of a checkpoint -- ``metadata["tick_rate_hz"]``
  when the checkpoint stores it, an explicit override, or else an assumed 25 Hz, with where it came from.
* :class:`TickResampler`: per synchronized set, how many model ticks it becomes, so ticks come at the
  trained rate. Within ``tolerance`` of the trained rate every set is one tick (nothing changes). A
  faster input skips the sets that fall between two ticks of the trained grid; a slower one repeats a set
  for each grid tick it covers (the newest real frames are held, nothing is interpolated), down to
  ``min_ratio`` of the trained rate; below that, or with ``mode="refuse"``, no tick is estimated and
  :attr:`TickResampler.note` says why. ``mode="off"`` passes every set through and only reports.
  The decision uses the set stamps alone, so offline export (``ExportConfig.tick_rate_hz``) and the live
  node turn one recording into the same ticks.
* :func:`held_stamps`: the member stamps of the ``k``-th repeat of a held set: its own stamps plus
  ``k`` ns, so tick stamps stay strictly increasing (the episode format and every consumer of
  /skill_progress rely on that) while saying, to the nanosecond, when the frames were taken.
"""

from __future__ import annotations

import collections
import math
import threading
from dataclasses import dataclass
from typing import Any, Mapping

from ..errors import ConfigError

__all__ = ["DEFAULT_TRAINED_RATE_HZ", "RATE_ADAPTATIONS", "TrainedRate", "trained_tick_rate", "TickResampler",
           "held_stamps"]

#: The tick rate every shipped checkpoint was trained at (25 Hz synthetic GelSight-paced sets); assumed
#: for a checkpoint that does not store its own.
DEFAULT_TRAINED_RATE_HZ = 25.0
#: What to do with input at another rate: resample to the trained rate, refuse it, or pass it through.
RATE_ADAPTATIONS = ("resample", "refuse", "off")
_NS_PER_S = 1_000_000_000


@dataclass(frozen=True)
class TrainedRate:
    """A model's training tick rate and where the number came from ("checkpoint", "parameter", "assumed")."""

    rate_hz: float
    source: str

    def describe(self) -> str:
        if self.source == "assumed":
            return f"{self.rate_hz:g} Hz (assumed: the checkpoint does not store its tick rate)"
        return f"{self.rate_hz:g} Hz (from the {self.source})"


def _positive_rate(name: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) \
            or not 0.0 < value <= 1000.0:
        raise ConfigError(f"{name} must be a rate in (0, 1000] Hz, got {value!r}")
    return float(value)


def trained_tick_rate(metadata: Mapping[str, Any], override_hz: float | None = None) -> TrainedRate:
    """The tick rate a checkpoint's model was trained at.

    ``override_hz`` (a node parameter, for a checkpoint trained at a known rate that it does not store)
    wins; then ``metadata["tick_rate_hz"]``; else :data:`DEFAULT_TRAINED_RATE_HZ`, marked as assumed.
    A given rate outside (0, 1000] Hz raises ConfigError.
    """
    if override_hz:
        return TrainedRate(_positive_rate("trained_tick_rate_hz", override_hz), "parameter")
    stored = metadata.get("tick_rate_hz") if isinstance(metadata, Mapping) else None
    if stored is not None:
        return TrainedRate(_positive_rate("checkpoint metadata tick_rate_hz", stored), "checkpoint")
    return TrainedRate(DEFAULT_TRAINED_RATE_HZ, "assumed")


class TickResampler:
    """``ticks_for(set_stamp_ns) -> int``: how many model ticks a synchronized set becomes.

    The input rate is the median of the last ``history`` set-stamp intervals; until ``min_intervals`` are
    known every set is one tick. A gap longer than ``max_gap_s`` (a stalled sensor, a pause) restarts the
    trained-rate grid at the next set instead of repeating it for the whole gap.

    The intervals are those of the sets given to :meth:`ticks_for`, unless the caller reports every set as
    it arrives with :meth:`observe` (a live node whose queue may drop sets while the model is busy): then
    the rate is the sensors' own, and sets dropped before estimation do not make the input look slower
    (which would repeat held sets, cost more compute and drop more). :meth:`observe` may be called from
    another thread than :meth:`ticks_for`. Invalid settings raise ConfigError.
    """

    def __init__(self, trained_rate_hz: float, mode: str = "resample", tolerance: float = 0.1,
                 min_ratio: float = 0.5, history: int = 16, min_intervals: int = 8, max_gap_s: float = 0.5) -> None:
        self.trained_rate_hz = _positive_rate("trained_rate_hz", trained_rate_hz)
        if mode not in RATE_ADAPTATIONS:
            raise ConfigError(f"rate_adaptation must be one of {list(RATE_ADAPTATIONS)}, got {mode!r}")
        if not 0.0 <= tolerance < 1.0:
            raise ConfigError(f"rate_tolerance must be in [0, 1), got {tolerance!r}")
        if not 0.0 < min_ratio <= 1.0:
            raise ConfigError(f"min_rate_ratio must be in (0, 1], got {min_ratio!r}")
        if not 1 <= min_intervals <= history:
            raise ConfigError(f"need 1 <= min_intervals <= history, got {min_intervals}, {history}")
        if not max_gap_s > 0:
            raise ConfigError(f"max_gap_s must be > 0, got {max_gap_s!r}")
        self.mode = mode
        self.tolerance = float(tolerance)
        self.min_ratio = float(min_ratio)
        self.min_intervals = min_intervals
        self.period_ns = _NS_PER_S / self.trained_rate_hz
        self.max_gap_ns = int(max_gap_s * _NS_PER_S)
        self._intervals: collections.deque[int] = collections.deque(maxlen=history)
        self._intervals_lock = threading.Lock()
        self._observing = False  # observe() reports arrivals: ticks_for() then measures nothing
        self._last_observed: int | None = None
        self._last: int | None = None
        self._next_grid: float | None = None
        self.sets = 0  # sets seen
        self.ticks = 0  # ticks they became
        self.repeated = 0  # ticks that repeat a set (input slower than trained)
        self.skipped = 0  # sets that became no tick (input faster than trained)
        self.refused = 0  # sets not estimated because the rate is refused

    # ------------------------------------------------------------------------------ rate
    @property
    def input_rate_hz(self) -> float | None:
        """Median set rate over the recent sets (None until ``min_intervals`` intervals are known)."""
        with self._intervals_lock:
            ordered = sorted(self._intervals)
        if len(ordered) < self.min_intervals:
            return None
        median = ordered[len(ordered) // 2]
        return _NS_PER_S / median if median > 0 else None

    @property
    def ratio(self) -> float | None:
        """Input rate / trained rate (None while unknown)."""
        rate = self.input_rate_hz
        return None if rate is None else rate / self.trained_rate_hz

    @property
    def state(self) -> str:
        """"measuring", "matched", "resampling", "refused" or "unadapted" (mode off, rates differ)."""
        ratio = self.ratio
        if ratio is None:
            return "measuring"
        if abs(ratio - 1.0) <= self.tolerance:
            return "matched"
        if self.mode == "off":
            return "unadapted"
        if self.mode == "refuse" or ratio < self.min_ratio:
            return "refused"
        return "resampling"

    @property
    def note(self) -> str:
        """One line for logs and /diagnostics ("" while the input runs at the trained rate)."""
        state = self.state
        rate = self.input_rate_hz
        trained = f"trained at {self.trained_rate_hz:g} Hz"
        if state in ("measuring", "matched"):
            return ""
        assert rate is not None
        if state == "resampling":
            how = "repeating held sets" if rate < self.trained_rate_hz else "skipping sets"
            return f"input sets at {rate:.1f} Hz, {trained}: resampled to {self.trained_rate_hz:g} Hz ({how})"
        if state == "unadapted":
            return (f"input sets at {rate:.1f} Hz, {trained}: not adapted (rate_adaptation off), windows span "
                    f"{self.trained_rate_hz / rate:.2f}x the trained time")
        if self.mode == "refuse":
            return (f"input sets at {rate:.1f} Hz, {trained}: refused (rate_adaptation refuse); "
                    "use rate_adaptation resample or run the sensors at the trained rate")
        return (f"input sets at {rate:.1f} Hz, {trained}: refused, below {self.min_ratio:g}x the trained rate "
                "(too few frames to resample); run the sensors faster")

    def _measure(self, gap: int | None) -> None:
        if gap is not None and 0 < gap <= self.max_gap_ns:
            with self._intervals_lock:
                self._intervals.append(gap)

    def observe(self, stamp_ns: int) -> None:
        """A set stamped ``stamp_ns`` arrived (whether or not it will be estimated): the rate is measured
        from arrivals from now on."""
        stamp_ns = int(stamp_ns)
        with self._intervals_lock:
            self._observing = True
            last, self._last_observed = self._last_observed, stamp_ns
        self._measure(None if last is None else stamp_ns - last)

    # ------------------------------------------------------------------------------ ticks
    def ticks_for(self, stamp_ns: int) -> int:
        """Ticks the set stamped ``stamp_ns`` (its newest member) becomes: 0, 1 or more."""
        stamp_ns = int(stamp_ns)
        last, self._last = self._last, stamp_ns
        gap = None if last is None else stamp_ns - last
        if not self._observing:
            self._measure(gap)
        self.sets += 1
        state = self.state
        if state == "refused":
            self.refused += 1
            self._next_grid = None
            return 0
        if state != "resampling":
            self._next_grid = None
            return self._count(1)
        if self._next_grid is None or gap is None or gap <= 0 or gap > self.max_gap_ns:
            self._next_grid = stamp_ns + self.period_ns  # (re)start the grid at this set
            return self._count(1)
        count = 0
        while self._next_grid <= stamp_ns:
            count += 1
            self._next_grid += self.period_ns
        return self._count(count)

    def _count(self, ticks: int) -> int:
        self.ticks += ticks
        if ticks == 0:
            self.skipped += 1
        elif ticks > 1:
            self.repeated += ticks - 1
        return ticks

    def reset(self) -> None:
        """A new timeline (clock jump, new episode): forget the last stamp and the grid; keep the rate and counts."""
        self._last = None
        self._next_grid = None

    def stats(self) -> dict[str, Any]:
        rate = self.input_rate_hz
        return {
            "trained_rate_hz": self.trained_rate_hz,
            "input_rate_hz": None if rate is None else round(rate, 3),
            "state": self.state,
            "mode": self.mode,
            "sets": self.sets,
            "ticks": self.ticks,
            "repeated": self.repeated,
            "skipped": self.skipped,
            "refused": self.refused,
        }


def held_stamps(stamps_ns: tuple[int, ...], repeat: int) -> tuple[int, ...]:
    """Member stamps of the ``repeat``-th extra tick of a held set (0: the set's own stamps)."""
    return tuple(int(t) + repeat for t in stamps_ns)
