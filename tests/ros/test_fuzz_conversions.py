"""Fuzzing the message conversions: random sensor_msgs Image / CompressedImage messages of every encoding
with wrong sizes, steps and data lengths, and damaged JPEG / PNG, through ``check_image_msg`` (what the
synchronizer runs on every message) and ``image_msg_to_rgb`` (what the inference worker runs).

Either a correct RGB frame comes out or an ImageError naming the topic; and a raw message that passes
the cheap check always decodes, so the sync node never forwards a raw frame the inference node must drop.
"""

from __future__ import annotations

import random
import sys
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("rclpy")

from sensor_msgs.msg import CompressedImage, Image  # noqa: E402

from skillformer_core.errors import ImageError  # noqa: E402
from skillformer_msgs.msg import SyncedObservation  # noqa: E402
from skillformer_ros.conversions import check_image_msg, image_msg_to_rgb, synced_members  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from fuzzing import random_compressed, random_raw, smooth  # noqa: E402

from skillformer_core.images import image_to_compressed  # noqa: E402

pytestmark = pytest.mark.ros
TOPIC = "/fuzz/gsmini_left/image_raw"


def raw_message(rng: random.Random, nrng: np.random.Generator) -> Image:
    case = random_raw(rng, nrng)
    msg = Image()
    msg.width, msg.height, msg.encoding = case["width"], case["height"], case["encoding"]
    msg.step = (case["step"] or 0) % 2**32  # 0 = "tightly packed", as some drivers leave it
    msg.is_bigendian = rng.randrange(2)
    msg.data = case["data"]
    return msg


def test_random_messages_decode_or_raise_image_error() -> None:
    rng, nrng = random.Random(2), np.random.default_rng(2)
    frame = smooth(24, 32)
    seeds = {"jpeg": image_to_compressed(frame, "jpeg", 90), "png": image_to_compressed(frame, "png")}
    counts = {"decoded": 0, "refused": 0, "checked_then_refused": 0}
    for _ in range(4000):
        if rng.random() < 0.5:
            msg = raw_message(rng, nrng)
        else:
            blob, fmt = random_compressed(rng, nrng, seeds)
            msg = CompressedImage(format=fmt, data=blob)
        size = rng.choice([None, (64, 48), (8, 6)])
        try:
            check_image_msg(msg, TOPIC)
            passed_check = True
        except ImageError as exc:
            assert TOPIC in str(exc), exc
            passed_check = False
        try:
            out = image_msg_to_rgb(msg, size=size, where=TOPIC)
        except ImageError as exc:
            assert TOPIC in str(exc), exc
            counts["refused"] += 1
            if passed_check:
                # Only a compressed payload can pass the cheap check and still fail to decode.
                assert isinstance(msg, CompressedImage), (msg.width, msg.height, msg.encoding, msg.step, len(msg.data))
                counts["checked_then_refused"] += 1
            continue
        assert passed_check, "decoded a message the synchronizer's check refuses"
        assert out.dtype == np.uint8 and out.ndim == 3 and out.shape[2] == 3
        if size is not None:
            assert out.shape[:2] == (size[1], size[0])
        elif isinstance(msg, Image):
            assert out.shape[:2] == (msg.height, msg.width)
        counts["decoded"] += 1
    assert counts["decoded"] > 300 and counts["refused"] > 1500, counts


def test_synced_observation_with_unknown_transport() -> None:
    obs = SyncedObservation()
    obs.transports = [0, 7, 0]
    with pytest.raises(ImageError, match="SyncedObservation.tactile_left: unknown transport 7"):
        synced_members(obs)


def test_not_an_image_message() -> None:
    with pytest.raises(ImageError, match=f"{TOPIC}: expected sensor_msgs/Image or CompressedImage, got String"):
        from std_msgs.msg import String

        image_msg_to_rgb(String(data="x"), where=TOPIC)
