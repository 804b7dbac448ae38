"""Tests of the one windowing function (clamping, strides, batch == scalar, speed)."""

from __future__ import annotations

import numpy as np
import pytest

from skillformer_core.errors import ConfigError
from skillformer_core.estimator.windows import effective_stride, history_length, window_indices, window_indices_batch


def test_window_is_oldest_to_newest_with_stride() -> None:
    np.testing.assert_array_equal(window_indices(20, 6, 2), [10, 12, 14, 16, 18, 20])
    np.testing.assert_array_equal(window_indices(9, 2, 4), [5, 9])
    assert window_indices(9, 2, 4).dtype == np.int64


def test_window_clamps_at_episode_start() -> None:
    np.testing.assert_array_equal(window_indices(0, 3, 2), [0, 0, 0])
    np.testing.assert_array_equal(window_indices(1, 3, 2), [0, 0, 1])
    np.testing.assert_array_equal(window_indices(3, 3, 2), [0, 1, 3])
    np.testing.assert_array_equal(window_indices(4, 3, 2), [0, 2, 4])


def test_horizon_one_is_the_current_frame() -> None:
    np.testing.assert_array_equal(window_indices(7, 1, 5), [7])
    assert history_length(1, 5) == 1


def test_history_length_covers_the_window() -> None:
    assert history_length(6, 2) == 11
    assert history_length(2, 4) == 5
    t = 30
    idx = window_indices(t, 6, 2)
    assert t - idx[0] + 1 == history_length(6, 2)


def test_batch_equals_scalar() -> None:
    ticks = np.array([0, 1, 2, 5, 9, 10, 11, 40], dtype=np.int64)
    batch = window_indices_batch(ticks, 6, 2)
    assert batch.shape == (8, 6) and batch.dtype == np.int64
    for row, t in zip(batch, ticks):
        np.testing.assert_array_equal(row, window_indices(int(t), 6, 2))
    assert window_indices_batch(np.zeros(0, dtype=np.int64), 3, 1).shape == (0, 3)


def test_effective_stride_rounds_half_up_and_never_below_one() -> None:
    assert effective_stride(4, 0.5) == 2
    assert effective_stride(2, 0.5) == 1
    assert effective_stride(1, 0.5) == 1  # no spacing below one tick
    assert effective_stride(3, 0.5) == 2  # 1.5 -> 2 (round() would give 2 here, but 2.5 -> 2)
    assert effective_stride(5, 0.5) == 3  # 2.5 -> 3, where round() gives 2
    assert effective_stride(2, 2.0) == 4
    assert effective_stride(4) == 4


@pytest.mark.parametrize(
    "call",
    [
        lambda: window_indices(-1, 3, 1),
        lambda: window_indices(0, 0, 1),
        lambda: window_indices(0, 3, 0),
        lambda: window_indices(True, 3, 1),
        lambda: window_indices_batch(np.array([[1, 2]]), 3, 1),
        lambda: window_indices_batch(np.array([-1, 2]), 3, 1),
        lambda: window_indices_batch(np.array([1.0, 2.0]), 3, 1),
        lambda: history_length(2, 0),
        lambda: effective_stride(2, 0.0),
        lambda: effective_stride(2, float("nan")),
    ],
)
def test_invalid_arguments_raise_config_error(call) -> None:
    with pytest.raises(ConfigError):
        call()
