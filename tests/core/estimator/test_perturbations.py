"""Each perturbation changes what it should and nothing else."""

from __future__ import annotations

import numpy as np
import pytest

from skillformer_core.errors import ConfigError
from skillformer_core.estimator.perturbations import (
    PAPER_LEVELS,
    Brightness,
    EventJitter,
    FlipSwap,
    FrameReversal,
    GaussianBlur,
    HorizontalFlip,
    HueShift,
    MemoryBlackout,
    Perturbation,
    SamplingSpeed,
    TactileBlackout,
    paper_suite,
    parse_perturbation,
)


@pytest.fixture()
def frames() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    rng = np.random.default_rng(0)
    rgb = rng.integers(0, 256, (48, 64, 3), dtype=np.uint8)
    left = rng.integers(0, 256, (48, 64, 3), dtype=np.uint8)
    right = rng.integers(0, 256, (48, 64, 3), dtype=np.uint8)
    return rgb, left, right


def _untouched_hooks(p: Perturbation, *, frames=True, stride=True, window=True, memory=True, offset=True) -> None:
    idx = np.array([3, 5, 7])
    if stride:
        assert p.stride(4) == 4
    if window:
        np.testing.assert_array_equal(p.window(idx), idx)
    if memory:
        assert not p.hides_memory
    if offset:
        assert p.event_offset == 0


def test_brightness_scales_rgb_only(frames) -> None:
    rgb, left, right = frames
    out_rgb, out_left, out_right = Brightness(0.5).frames(rgb, left, right)
    np.testing.assert_array_equal(out_rgb, np.rint(rgb.astype(np.float32) * 0.5).astype(np.uint8))
    assert out_left is left and out_right is right
    _untouched_hooks(Brightness(0.5))
    both = Brightness(0.75, include_tactile=True).frames(rgb, left, right)
    assert int(both[1].max()) <= int(np.rint(255 * 0.75)) and not np.array_equal(both[2], right)


def test_hue_shift_rotates_hue_keeps_value(frames) -> None:
    import cv2

    rgb, left, right = frames
    out, out_left, out_right = HueShift(108).frames(rgb, left, right)
    assert out_left is left and out_right is right
    hsv_in = cv2.cvtColor(rgb, cv2.COLOR_RGB2HSV).astype(np.int32)
    hsv_out = cv2.cvtColor(out, cv2.COLOR_RGB2HSV).astype(np.int32)
    # Value (max channel) is exactly preserved by a hue rotation; hue moves by 54 units of 2 degrees.
    np.testing.assert_array_equal(out.max(axis=2), rgb.max(axis=2))
    saturated = hsv_in[..., 1] > 128
    diff = (hsv_out[..., 0] - hsv_in[..., 0]) % 180
    assert np.median(diff[saturated]) == 54
    np.testing.assert_array_equal(HueShift(0).frames(rgb, left, right)[0].max(axis=2), rgb.max(axis=2))


def test_blur_smooths_rgb_and_keeps_a_flat_image(frames) -> None:
    rgb, left, right = frames
    out, out_left, _ = GaussianBlur(7).frames(rgb, left, right)
    assert out.shape == rgb.shape and out.dtype == np.uint8 and out_left is left
    assert out.astype(np.float32).std() < 0.5 * rgb.astype(np.float32).std()
    flat = np.full_like(rgb, 77)
    np.testing.assert_array_equal(GaussianBlur(15).frames(flat, left, right)[0], flat)
    with pytest.raises(ConfigError, match="odd"):
        GaussianBlur(4)


def test_speed_changes_only_the_stride(frames) -> None:
    rgb, left, right = frames
    assert SamplingSpeed(0.5).stride(4) == 2 and SamplingSpeed(2.0).stride(2) == 4
    assert SamplingSpeed(0.5).stride(1) == 1
    out = SamplingSpeed(2.0).frames(rgb, left, right)
    assert all(a is b for a, b in zip(out, frames))
    _untouched_hooks(SamplingSpeed(2.0), stride=False)


def test_reversal_reverses_window_order_only(frames) -> None:
    idx = np.array([0, 2, 4, 6])
    np.testing.assert_array_equal(FrameReversal().window(idx), [6, 4, 2, 0])
    np.testing.assert_array_equal(idx, [0, 2, 4, 6])  # input untouched
    assert all(a is b for a, b in zip(FrameReversal().frames(*frames), frames))
    _untouched_hooks(FrameReversal(), window=False)


def test_hflip_mirrors_all_streams_in_place(frames) -> None:
    rgb, left, right = frames
    out_rgb, out_left, out_right = HorizontalFlip().frames(rgb, left, right)
    np.testing.assert_array_equal(out_rgb, rgb[:, ::-1])
    np.testing.assert_array_equal(out_left, left[:, ::-1])
    np.testing.assert_array_equal(out_right, right[:, ::-1])
    _untouched_hooks(HorizontalFlip())


def test_flip_swap_exchanges_tactile_streams(frames) -> None:
    rgb, left, right = frames
    out_rgb, out_left, out_right = FlipSwap().frames(rgb, left, right)
    np.testing.assert_array_equal(out_rgb, rgb[:, ::-1])
    np.testing.assert_array_equal(out_left, right[:, ::-1])
    np.testing.assert_array_equal(out_right, left[:, ::-1])


def test_tactile_blackout_blacks_tactile_only(frames) -> None:
    rgb, left, right = frames
    out_rgb, out_left, out_right = TactileBlackout().frames(rgb, left, right)
    assert out_rgb is rgb and not out_left.any() and not out_right.any()
    assert out_left.shape == left.shape and left.any()  # the input is not modified
    _untouched_hooks(TactileBlackout())


def test_memory_blackout_and_jitter_flags(frames) -> None:
    assert MemoryBlackout().hides_memory
    _untouched_hooks(MemoryBlackout(), memory=False)
    assert EventJitter(-5).event_offset == -5 and EventJitter(5).event_offset == 5
    _untouched_hooks(EventJitter(5), offset=False)
    assert all(a is b for a, b in zip(MemoryBlackout().frames(*frames), frames))


def test_parse_and_labels_round_trip() -> None:
    for p in paper_suite():
        assert parse_perturbation(p.label) == p
    assert parse_perturbation("blur:7") == GaussianBlur(7)
    assert parse_perturbation("speed:0.5") == SamplingSpeed(0.5)
    assert parse_perturbation("clean") == Perturbation()
    assert len(paper_suite()) == sum(max(1, len(v)) for v in PAPER_LEVELS.values())
    for bad in ("warp", "blur", "blur:x", "hflip:2", "blur:7.5", "brightness:-1", "event_jitter:0.5"):
        with pytest.raises(ConfigError):
            parse_perturbation(bad)
