"""Fuzzing image decoding: random raw buffers of every encoding with wrong sizes, steps and data lengths,
and damaged / mislabelled / garbage JPEG and PNG payloads. Either a correct RGB frame comes out or an
ImageError naming ``where``; never another exception, and never a decompression bomb.

The same functions serve the bag reader, the exporter and the live nodes (tests/ros/test_fuzz_conversions.py
runs the ROS message side).
"""

from __future__ import annotations

import random
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

from skillformer_core.errors import ImageError
from skillformer_core.images import MAX_COMPRESSED_PIXELS, image_from_compressed, image_from_raw, image_to_compressed

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from fuzzing import claim_size, random_compressed, random_raw, smooth  # noqa: E402

WHERE = "/fuzz/topic"


@pytest.fixture(scope="module")
def seeds() -> dict[str, bytes]:
    frame = smooth(24, 32)
    return {"jpeg": image_to_compressed(frame, "jpeg", 90), "png": image_to_compressed(frame, "png")}


def check_frame(out: np.ndarray, size: tuple[int, int] | None) -> None:
    assert out.dtype == np.uint8 and out.ndim == 3 and out.shape[2] == 3 and out.flags.c_contiguous
    if size is not None:
        assert out.shape[:2] == (size[1], size[0])


def test_random_raw_buffers() -> None:
    rng, nrng = random.Random(0), np.random.default_rng(0)
    decoded = refused = 0
    for _ in range(10000):
        case = random_raw(rng, nrng)
        size = rng.choice([None, (8, 6), (64, 48)])
        try:
            out = image_from_raw(**case, size=size, where=WHERE)
        except ImageError as exc:
            assert str(exc).startswith(WHERE), exc
            refused += 1
            continue
        check_frame(out, size)
        if size is None:
            assert out.shape[:2] == (case["height"], case["width"])
        decoded += 1
    assert decoded > 300 and refused > 3000, (decoded, refused)


def test_random_compressed_payloads(seeds: dict[str, bytes]) -> None:
    rng, nrng = random.Random(1), np.random.default_rng(1)
    decoded = refused = 0
    for _ in range(5000):
        blob, fmt = random_compressed(rng, nrng, seeds)
        size = rng.choice([None, (8, 6), (64, 48)])
        try:
            out = image_from_compressed(blob, fmt, size=size, where=WHERE)
        except ImageError as exc:
            assert str(exc).startswith(WHERE), exc
            refused += 1
            continue
        check_frame(out, size)
        decoded += 1
    assert decoded > 300 and refused > 1000, (decoded, refused)


# -- regressions found by the fuzzer ------------------------------------------------------------------


@pytest.mark.parametrize("fmt", ["jpeg", "png"])  # "png": cv2 sniffs the payload and would decode the JPEG anyway
def test_header_claiming_a_huge_frame_is_refused_before_decoding(seeds: dict[str, bytes], fmt: str) -> None:
    # 1.6 KB claiming 30000 x 30000: cv2 used to allocate and fill a 2.7 GB frame (5 GB peak, 8 s).
    bomb = claim_size(seeds["jpeg"], 30000, 30000)
    with pytest.raises(ImageError, match=rf"^{WHERE}: jpeg header claims a 30000x30000 frame in \d+ bytes"):
        image_from_compressed(bomb, fmt, where=WHERE)
    with pytest.raises(ImageError, match="refused as corrupt"):
        image_from_compressed(bomb, fmt, size=(64, 48), where=WHERE)
    assert 30000 * 30000 > MAX_COMPRESSED_PIXELS >= 8192 * 8192
    # A real frame of a plausible size still decodes.
    assert image_from_compressed(claim_size(seeds["jpeg"], 32, 24), fmt).shape == (24, 32, 3)


def test_payload_that_is_neither_jpeg_nor_png_is_refused() -> None:
    ok, bmp = cv2.imencode(".bmp", smooth(6, 8))
    assert ok
    # cv2 decodes BMP/TIFF/... whatever the format string says; the format says jpeg, so refuse.
    with pytest.raises(ImageError, match=rf"{WHERE}: could not decode \d+ bytes as jpeg .*neither JPEG nor PNG "
                                         r"\(starts with 424d"):
        image_from_compressed(bmp.tobytes(), "jpeg", where=WHERE)


def test_mislabelled_but_valid_payload_still_decodes(seeds: dict[str, bytes]) -> None:
    # A driver that says png for a JPEG loses nothing: the frame is the JPEG's.
    np.testing.assert_array_equal(image_from_compressed(seeds["jpeg"], "png"),
                                  image_from_compressed(seeds["jpeg"], "jpeg"))


def test_png_chunk_length_past_the_payload_is_refused_at_once() -> None:
    # 117 bytes whose last chunk length was corrupted to ~2.6 GB: cv2's PNG reader spent 2.5 s on it
    # (a stalled inference worker); the chunk walk refuses it before cv2 sees it.
    png = bytearray(image_to_compressed(smooth(24, 32), "png"))
    iend = bytes(png).rindex(b"IEND")
    png[iend - 4:iend] = (0x9B000000).to_bytes(4, "big")
    with pytest.raises(ImageError, match=rf"{WHERE}: could not decode {len(png)} bytes as png: chunk b'IEND' "
                                         r"at offset \d+ claims 2600468480 bytes"):
        image_from_compressed(bytes(png), "png", where=WHERE)
    with pytest.raises(ImageError, match="no IEND chunk"):
        image_from_compressed(bytes(png[:iend - 4]), "png", where=WHERE)
