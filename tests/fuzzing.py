"""Seeded generators of damaged inputs for the fuzz tests (tests/core/**/test_fuzz_*.py, tests/ros/test_fuzz_*.py).

Everything takes a ``random.Random`` (and a numpy Generator for bulk bytes), so a failing case reproduces
from its seed and iteration alone.
"""

from __future__ import annotations

import random

import numpy as np

from skillformer_core.images import RAW_ENCODINGS

__all__ = ["mutate", "smooth", "random_raw", "random_compressed", "claim_size"]


def mutate(data: bytes, rng: random.Random, printable: bool = False) -> bytes:
    """Flip a few bits, overwrite a few bytes, or truncate."""
    out = bytearray(data)
    mode = rng.choice(["flip", "overwrite", "truncate"])
    if mode == "truncate":
        return bytes(out[: rng.randrange(len(out))])
    for _ in range(rng.randint(1, 4 if mode == "flip" else 40)):
        i = rng.randrange(len(out))
        if printable:
            out[i] = rng.randrange(32, 127)
        elif mode == "flip":
            out[i] ^= 1 << rng.randrange(8)
        else:
            out[i] = rng.randrange(256)
    return bytes(out)


#: Encodings no supported driver writes, spelled the way a buggy one might.
ODD_ENCODINGS = ["", "rgb16", "16UC1", "yuv422", "RGB8", "bgr8\x00", "32FC1"]
FORMATS = ["jpeg", "png", "rgb8; jpeg compressed bgr8", "bgr8; png compressed bgr8", "JPG", "", "tiff",
           "jpeg png", "16UC1; compressedDepth png"]


def smooth(h: int, w: int, seed: int = 0) -> np.ndarray:
    """A smooth RGB uint8 (h, w, 3) picture that compresses like a camera frame."""
    y, x = np.mgrid[0:h, 0:w]
    return np.stack([(x * 7 + seed) % 256, (y * 5) % 256, ((x + y) * 3) % 256], axis=-1).astype(np.uint8)


def random_raw(rng: random.Random, nrng: np.random.Generator) -> dict:
    """Keyword arguments of :func:`~skillformer_core.images.image_from_raw`: any encoding, including
    unsupported ones; zero, tiny and absurd (2**32 - 1) sizes; steps too short, padded or random; data
    lengths exact, short, long or empty. Buffers stay small (no case allocates more than a few MB)."""
    encoding = rng.choice(list(RAW_ENCODINGS) * 2 + ODD_ENCODINGS)
    width = rng.choice([0, 1, 2, 7, 33, rng.randrange(1, 120), 2**31 - 1, 2**32 - 1])
    height = rng.choice([0, 1, 3, 16, rng.randrange(1, 120), 2**32 - 1])
    if width * height > 1_000_000:
        width, height = (rng.randrange(1, 40), rng.randrange(1, 40)) if rng.random() < 0.8 else (width, height)
    channels = RAW_ENCODINGS.get(encoding, rng.randrange(1, 5))
    step = rng.choice([None, width * channels, width * channels + rng.randrange(1, 8),
                       max(0, width * channels - 1), rng.randrange(0, 2**32)])
    needed = (width * channels if step is None else step) * height
    if needed > 4_000_000:
        needed = rng.randrange(0, 1000)
    length = rng.choice([needed, needed, max(0, needed - rng.randrange(1, 10)), needed + rng.randrange(1, 10), 0])
    data = nrng.integers(0, 256, length, dtype=np.uint8).tobytes()
    return dict(data=data, width=width, height=height, encoding=encoding, step=step)


def random_compressed(rng: random.Random, nrng: np.random.Generator, seeds: dict[str, bytes]) -> tuple[bytes, str]:
    """(payload, format string): a seed JPEG/PNG kept, with bytes overwritten, truncated, replaced by
    garbage, or with a header claiming a huge frame; paired with a random (possibly wrong) format."""
    blob = bytearray(rng.choice(list(seeds.values()) + [b""]))
    op = rng.choice(["keep", "flip", "truncate", "garbage", "huge_header"])
    if op == "flip" and blob:
        for _ in range(rng.randint(1, 20)):
            blob[rng.randrange(len(blob))] = rng.randrange(256)
    elif op == "truncate" and blob:
        blob = blob[: rng.randrange(len(blob))]
    elif op == "garbage":
        blob = bytearray(nrng.integers(0, 256, rng.randrange(0, 300), dtype=np.uint8).tobytes())
    elif op == "huge_header":
        blob = bytearray(claim_size(seeds["jpeg"], *rng.choice([(65535, 65535), (30000, 30000), (9000, 9000)])))
    return bytes(blob), rng.choice(FORMATS)


def claim_size(jpeg: bytes, width: int, height: int) -> bytes:
    """The JPEG with its SOF0 header claiming ``width x height`` (the entropy data stays tiny)."""
    blob = bytearray(jpeg)
    sof = bytes(blob).index(b"\xff\xc0")
    blob[sof + 5:sof + 7] = height.to_bytes(2, "big")
    blob[sof + 7:sof + 9] = width.to_bytes(2, "big")
    return bytes(blob)
