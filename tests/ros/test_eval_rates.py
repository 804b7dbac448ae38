"""eval's rate check: recordings of one setup vary by a few percent; only rates outside what the model
was trained on (its training episodes' range, widened by the tolerance) are refused."""

from __future__ import annotations

from types import SimpleNamespace

import pytest

from skillformer_core.errors import DatasetError
from skillformer_ros.cli.eval_cmd import check_episode_rates


def _episodes(*rates: float):
    return [SimpleNamespace(episode=f"ep{i}", meta={"tick_rate_hz": r}) for i, r in enumerate(rates)]


def test_rates_inside_the_trained_range_pass() -> None:
    # Trained on episodes at 20.7-23.1 Hz (mean 22.5): a 20.2 Hz episode is within 10% of the range.
    check_episode_rates(_episodes(20.2, 22.0, 24.9), 22.5, "data", trained_range=[20.7, 23.1])
    with pytest.raises(DatasetError, match=r"ep0 at 20.2 Hz"):
        check_episode_rates(_episodes(20.2, 22.0), 22.5, "data")  # the mean alone: 10.2% off


def test_rates_outside_the_range_are_refused_by_name() -> None:
    with pytest.raises(DatasetError, match=r"1 episode\(s\) .* ep1 at 15.0 Hz"):
        check_episode_rates(_episodes(22.0, 15.0), 22.5, "data", trained_range=[20.7, 23.1])
