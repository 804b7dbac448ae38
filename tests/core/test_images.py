"""Image conversions: every encoding round trip, padding, compressed decode, and each bad input."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from skillformer_core.errors import ImageError
from skillformer_core.images import (
    RAW_ENCODINGS,
    as_rgb_uint8,
    compressed_kind,
    image_from_compressed,
    image_from_raw,
    image_to_compressed,
    image_to_raw,
    reduction_for,
    resize,
)


def pattern(h: int = 24, w: int = 32) -> np.ndarray:
    """Distinct values per channel and position, so channel swaps and transposes are visible."""
    y, x = np.mgrid[0:h, 0:w]
    return np.stack([(x * 7) % 256, (y * 11) % 256, (x + 3 * y) % 256], axis=-1).astype(np.uint8)


@pytest.mark.parametrize("encoding", ["rgb8", "bgr8", "rgba8", "bgra8"])
def test_color_round_trip_is_exact(encoding: str) -> None:
    rgb = pattern()
    data, step = image_to_raw(rgb, encoding)
    assert step == 32 * RAW_ENCODINGS[encoding] and len(data) == step * 24
    back = image_from_raw(data, 32, 24, encoding, step)
    assert back.dtype == np.uint8 and back.shape == (24, 32, 3) and back.flags.c_contiguous
    np.testing.assert_array_equal(back, rgb)


def test_channel_order_in_buffer() -> None:
    rgb = np.array([[[10, 20, 30]]], dtype=np.uint8)
    assert image_to_raw(rgb, "bgr8")[0] == bytes([30, 20, 10])
    assert image_to_raw(rgb, "rgba8")[0] == bytes([10, 20, 30, 255])
    assert image_to_raw(rgb, "bgra8")[0] == bytes([30, 20, 10, 255])
    np.testing.assert_array_equal(image_from_raw(bytes([30, 20, 10]), 1, 1, "bgr8"), rgb)
    np.testing.assert_array_equal(image_from_raw(bytes([30, 20, 10, 0]), 1, 1, "bgra8"), rgb)


def test_mono_round_trip_and_replication() -> None:
    gray = pattern()[..., 0]
    data, step = image_to_raw(gray, "mono8")
    assert step == 32
    back = image_from_raw(data, 32, 24, "mono8")
    assert back.shape == (24, 32, 3)
    for c in range(3):
        np.testing.assert_array_equal(back[..., c], gray)
    # An RGB image written as mono8 becomes its luma.
    luma, _ = image_to_raw(pattern(), "mono8")
    expected = cv2.cvtColor(pattern(), cv2.COLOR_RGB2GRAY)
    assert luma == expected.tobytes()


def test_row_padding_is_skipped() -> None:
    rgb = pattern(5, 7)
    rows = np.zeros((5, 7 * 3 + 11), dtype=np.uint8)
    rows[:, : 7 * 3] = rgb.reshape(5, -1)
    rows[:, 7 * 3 :] = 99  # garbage in the padding
    back = image_from_raw(rows.tobytes(), 7, 5, "rgb8", step=32)
    np.testing.assert_array_equal(back, rgb)
    # numpy input of any shape, as long as the bytes are right
    np.testing.assert_array_equal(image_from_raw(rows, 7, 5, "rgb8", step=32), rgb)


def test_raw_result_does_not_alias_input() -> None:
    buf = bytearray(pattern().tobytes())
    out = image_from_raw(buf, 32, 24, "rgb8")
    buf[0] = 255 - buf[0]
    assert out[0, 0, 0] != buf[0]


@pytest.mark.parametrize("encoding", ["rgb8", "bgr8", "rgba8", "bgra8", "mono8"])
def test_decode_with_size_matches_decode_then_resize(encoding: str) -> None:
    rgb = pattern(48, 64)
    data, step = image_to_raw(rgb, encoding)
    direct = image_from_raw(data, 64, 48, encoding, step, size=(16, 12))
    full = image_from_raw(data, 64, 48, encoding, step)
    assert direct.shape == (12, 16, 3)
    # Resizing before or after a channel permutation/replication is the same operation per channel.
    np.testing.assert_array_equal(direct, resize(full, (16, 12)))


@pytest.mark.parametrize(
    "kwargs, message",
    [
        ({"encoding": "yuv422"}, "image encoding 'yuv422' is packed YUV"),
        ({"encoding": "bogus"}, "unknown image encoding 'bogus'"),
        ({"encoding": "16UC1"}, "16-bit, signed or float image"),
        ({"width": 0}, "zero-size image: width=0"),
        ({"height": 0}, "zero-size image: height=0"),
        ({"step": 10}, "step 10 < width\\*channels"),
        ({"data": bytes(24 * 32 * 3 - 1)}, "data length 2303 != step\\*height"),
        ({"data": bytes(24 * 32 * 3 + 5)}, "data length 2309"),
        ({"data": np.zeros(24 * 32 * 3, dtype=np.float32)}, "must be uint8"),
    ],
)
def test_raw_errors_name_the_problem(kwargs: dict, message: str) -> None:
    args = {"data": bytes(24 * 32 * 3), "width": 32, "height": 24, "encoding": "rgb8", "step": None}
    args.update(kwargs)
    with pytest.raises(ImageError, match=message):
        image_from_raw(args["data"], args["width"], args["height"], args["encoding"], args["step"],
                       where="bag x: topic /t message 3")
    with pytest.raises(ImageError, match="bag x: topic /t message 3"):
        image_from_raw(args["data"], args["width"], args["height"], args["encoding"], args["step"],
                       where="bag x: topic /t message 3")


def smooth(h: int = 48, w: int = 64) -> np.ndarray:
    """A smooth colour gradient: what JPEG reproduces closely (unlike the aliased `pattern`)."""
    y, x = np.mgrid[0:h, 0:w]
    return np.stack([255 * x / w, 255 * y / h, 128 + 60 * np.sin(x / 9.0)], axis=-1).astype(np.uint8)


@pytest.mark.parametrize("fmt", ["jpeg", "png"])
def test_compressed_round_trip(fmt: str) -> None:
    rgb = smooth() if fmt == "jpeg" else pattern(48, 64)
    blob = image_to_compressed(rgb, fmt, quality=95)
    back = image_from_compressed(blob, f"rgb8; {fmt} compressed bgr8")
    assert back.shape == (48, 64, 3)
    if fmt == "png":
        np.testing.assert_array_equal(back, rgb)
    else:
        assert np.abs(back.astype(int) - rgb).mean() < 2.0  # lossy, but channel order right


def test_jpeg_channel_order() -> None:
    red = np.zeros((16, 16, 3), dtype=np.uint8)
    red[..., 0] = 200
    back = image_from_compressed(image_to_compressed(red, "jpeg", 95), "jpeg")
    assert back[..., 0].mean() > 180 and back[..., 2].mean() < 20


@pytest.mark.parametrize("reduce", [2, 4, 8])
def test_reduced_jpeg_decode(reduce: int) -> None:
    rgb = smooth(480, 640)
    blob = image_to_compressed(rgb, "jpeg", 95)
    small = image_from_compressed(blob, "jpeg", reduce=reduce)
    assert small.shape == (480 // reduce, 640 // reduce, 3)
    sized = image_from_compressed(blob, "jpeg", reduce=reduce, size=(64, 48))
    reference = resize(rgb, (64, 48))
    assert sized.shape == (48, 64, 3)
    assert np.abs(sized.astype(int) - reference).mean() < 2.0


def test_reduction_for() -> None:
    assert reduction_for(640, 480, (64, 48)) == 8
    assert reduction_for(640, 480, (100, 48)) == 4
    assert reduction_for(320, 240, (64, 48)) == 4
    assert reduction_for(64, 48, (64, 48)) == 1


@pytest.mark.parametrize(
    "data, fmt, message",
    [
        (b"", "jpeg", "empty jpeg payload"),
        (b"\xff\xd8not a jpeg at all", "jpeg", "could not decode 19 bytes as jpeg"),
        (b"abc", "tiff", "unknown compressed image format 'tiff'"),
        (b"abc", "16UC1; compressedDepth png", "compressedDepth"),
    ],
)
def test_compressed_errors(data: bytes, fmt: str, message: str) -> None:
    with pytest.raises(ImageError, match=message):
        image_from_compressed(data, fmt)


def test_truncated_jpeg_is_an_error_not_a_frame() -> None:
    blob = image_to_compressed(pattern(48, 64), "jpeg", 90)
    with pytest.raises(ImageError, match="could not decode"):
        image_from_compressed(blob[:20], "jpeg")


def test_compressed_kind_parses_image_transport_formats() -> None:
    assert compressed_kind("bgr8; jpeg compressed bgr8") == "jpeg"
    assert compressed_kind("rgb8; png compressed rgb8") == "png"
    assert compressed_kind("JPG") == "jpeg"


def test_as_rgb_uint8_validation() -> None:
    as_float = pattern().astype(np.float32) / 255.0
    np.testing.assert_array_equal(as_rgb_uint8(as_float), pattern())
    bad = as_float.copy()
    bad[3, 4, 1] = np.nan
    with pytest.raises(ImageError, match="NaN"):
        as_rgb_uint8(bad)
    with pytest.raises(ImageError, match="\\[0, 1\\]"):
        as_rgb_uint8(as_float * 2)
    with pytest.raises(ImageError, match="shape"):
        as_rgb_uint8(np.zeros((4, 4, 4), dtype=np.uint8))
    with pytest.raises(ImageError, match="zero-size"):
        as_rgb_uint8(np.zeros((0, 4, 3), dtype=np.uint8))
    with pytest.raises(ImageError, match="dtype int32"):
        as_rgb_uint8(np.zeros((4, 4, 3), dtype=np.int32))
    with pytest.raises(ImageError, match="NaN"):
        image_to_raw(bad, "rgb8")


def test_resize_uses_area_interpolation() -> None:
    rgb = pattern(48, 64)
    out = resize(rgb, (16, 12))
    np.testing.assert_array_equal(out, cv2.resize(rgb, (16, 12), interpolation=cv2.INTER_AREA))
    assert resize(rgb, (64, 48)) is not None and resize(rgb, (64, 48)).shape == (48, 64, 3)
    # Area averaging of a 4x4 block: exact mean for an integer factor.
    block = np.zeros((4, 4, 3), dtype=np.uint8)
    block[:2] = 100
    assert resize(block, (1, 1))[0, 0, 0] == 50
    with pytest.raises(ImageError, match="zero-size"):
        resize(rgb, (0, 12))


def test_compressed_dimensions_from_headers() -> None:
    from skillformer_core.images import compressed_dimensions

    rgb = smooth(30, 50)
    assert compressed_dimensions(image_to_compressed(rgb, "jpeg"), "jpeg") == (50, 30)
    assert compressed_dimensions(image_to_compressed(rgb, "png"), "png") == (50, 30)
    assert compressed_dimensions(b"\xff\xd8\xff\xda", "jpeg") is None
    assert compressed_dimensions(b"nope", "jpeg") is None


def test_automatic_reduction_equals_explicit() -> None:
    blob = image_to_compressed(smooth(480, 640), "jpeg", 90)
    auto = image_from_compressed(blob, "jpeg", size=(64, 48))
    np.testing.assert_array_equal(auto, image_from_compressed(blob, "jpeg", reduce=8, size=(64, 48)))
    # A target that 1/8 would undershoot falls back to a milder reduction.
    wide = image_from_compressed(blob, "jpeg", size=(100, 75))
    np.testing.assert_array_equal(wide, image_from_compressed(blob, "jpeg", reduce=4, size=(100, 75)))
    # Without a size nothing is reduced.
    assert image_from_compressed(blob, "jpeg").shape == (480, 640, 3)


# -- encodings real drivers publish -------------------------------------------------------------------
def test_passthrough_decodes_in_the_declared_channel_order() -> None:
    from skillformer_core.images import resolve_encoding

    rgb = np.random.default_rng(3).integers(0, 255, (6, 8, 3), dtype=np.uint8)
    bgr_bytes = np.ascontiguousarray(rgb[..., ::-1]).tobytes()  # what cv_bridge passes through for an OpenCV frame
    for encoding in ("passthrough", "8UC3"):
        assert np.array_equal(image_from_raw(bgr_bytes, 8, 6, encoding), rgb)  # default declared order: bgr8
        assert np.array_equal(image_from_raw(rgb.tobytes(), 8, 6, encoding, passthrough="rgb8"), rgb)
    assert resolve_encoding("8UC1", "bgr8") == "mono8" and resolve_encoding("8UC4", "rgb8") == "rgba8"
    assert resolve_encoding("8UC4", "bgr8") == "bgra8"


def test_passthrough_with_the_wrong_declared_order_names_it() -> None:
    with pytest.raises(ImageError, match=r"'passthrough' decoded as the declared 'mono8'"):
        image_from_raw(bytes(8 * 6 * 3), 8, 6, "passthrough", passthrough="mono8")
    with pytest.raises(ImageError, match="need a declared channel order"):
        image_from_raw(bytes(8 * 6 * 3), 8, 6, "passthrough", passthrough="yuv422")


@pytest.mark.parametrize("encoding, says", [
    ("yuv422", "packed YUV"), ("yuyv", "packed YUV"), ("uyvy", "packed YUV"), ("yuv422_yuy2", "packed YUV"),
    ("mono16", "16-bit"), ("16UC1", "depth"), ("32FC1", "float"), ("rgb16", "16-bit"),
    ("bayer_rggb8", "Bayer"),
])
def test_yuv_depth_and_16_bit_are_refused_with_the_reason(encoding: str, says: str) -> None:
    with pytest.raises(ImageError, match=says) as info:
        image_from_raw(bytes(8 * 6 * 2), 8, 6, encoding, where="/cam")
    assert str(info.value).startswith(f"/cam: image encoding {encoding!r}")
