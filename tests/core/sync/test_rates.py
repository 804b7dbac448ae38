"""Trained tick rate and resampling of sets at another rate (skillformer_core.sync.rates)."""

from __future__ import annotations

import pytest

from skillformer_core.errors import ConfigError
from skillformer_core.sync.rates import TickResampler, held_stamps, trained_tick_rate


def _feed(resampler: TickResampler, rate_hz: float, seconds: float, t0: int = 10**18) -> list[int]:
    period = round(1e9 / rate_hz)
    return [resampler.ticks_for(t0 + k * period) for k in range(int(rate_hz * seconds))]


def test_trained_rate_from_checkpoint_override_or_assumed() -> None:
    assert trained_tick_rate({"tick_rate_hz": 30.0}).source == "checkpoint"
    assert trained_tick_rate({"tick_rate_hz": 30.0}).rate_hz == 30.0
    assert trained_tick_rate({"tick_rate_hz": 30.0}, override_hz=20.0).rate_hz == 20.0
    assumed = trained_tick_rate({})
    assert (assumed.rate_hz, assumed.source) == (25.0, "assumed")
    assert "assumed" in assumed.describe()
    with pytest.raises(ConfigError, match="tick_rate_hz"):
        trained_tick_rate({"tick_rate_hz": -1})


def test_matching_rate_is_one_tick_per_set_with_jitter() -> None:
    resampler = TickResampler(25.0)
    period = 40_000_000
    jitter = [0, 3, -2, 4, -4, 1, 0, -3] * 25
    counts = [resampler.ticks_for(10**18 + k * period + j * 1_000_000) for k, j in enumerate(jitter)]
    assert counts == [1] * len(jitter)
    assert resampler.state == "matched" and resampler.note == ""


def test_20hz_sets_become_25hz_ticks_by_holding() -> None:
    resampler = TickResampler(25.0)
    counts = _feed(resampler, 20.0, 10.0)
    measured = counts[:8]
    assert measured == [1] * 8  # rate unknown yet: one tick each
    # From then on 5 ticks per 4 sets (25 / 20): every fourth set is held for a second tick.
    assert sum(counts[8:]) == pytest.approx(len(counts[8:]) * 25 / 20, abs=2)
    assert set(counts[8:]) == {1, 2}
    assert resampler.state == "resampling" and resampler.repeated == sum(c - 1 for c in counts)
    assert "input sets at 20.0 Hz, trained at 25 Hz: resampled to 25 Hz (repeating held sets)" == resampler.note


def test_30hz_sets_are_thinned_to_25hz() -> None:
    resampler = TickResampler(25.0)
    counts = _feed(resampler, 30.0, 10.0)
    assert sum(counts[8:]) == pytest.approx(len(counts[8:]) * 25 / 30, abs=2)
    assert set(counts[8:]) == {0, 1} and resampler.skipped == counts.count(0)
    assert "skipping sets" in resampler.note


def test_too_slow_or_refused_input_makes_no_ticks() -> None:
    slow = TickResampler(25.0, min_ratio=0.5)
    counts = _feed(slow, 10.0, 3.0)
    assert counts[8:] == [0] * len(counts[8:]) and slow.state == "refused"
    assert "below 0.5x the trained rate" in slow.note
    refuse = TickResampler(25.0, mode="refuse")
    counts = _feed(refuse, 20.0, 3.0)
    assert counts[8:] == [0] * len(counts[8:]) and "refused (rate_adaptation refuse)" in refuse.note
    off = TickResampler(25.0, mode="off")
    assert _feed(off, 20.0, 3.0) == [1] * 60 and "not adapted" in off.note


def test_a_gap_restarts_the_grid_instead_of_a_burst_of_held_ticks() -> None:
    resampler = TickResampler(25.0)
    _feed(resampler, 20.0, 2.0)
    last = 10**18 + 39 * 50_000_000
    assert resampler.ticks_for(last + 3_000_000_000) == 1  # 3 s later: one tick, not 75


def test_held_stamps_stay_strictly_increasing() -> None:
    assert held_stamps((10, 20, 30), 0) == (10, 20, 30)
    assert held_stamps((10, 20, 30), 2) == (12, 22, 32)
