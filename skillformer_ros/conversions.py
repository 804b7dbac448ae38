"""The one place where ROS messages become core data and back.

Nodes call only these functions: a ``sensor_msgs`` image becomes an RGB ``np.ndarray`` through the
core's :mod:`skillformer_core.images` (the same decoder the bag reader and exporter use, so live and
offline frames are bit-identical), and core results become ``skillformer_msgs`` messages. Nothing here
holds state or logic beyond field mapping.
"""

from __future__ import annotations

from typing import Any, Mapping, Sequence

import numpy as np
from builtin_interfaces.msg import Time
from sensor_msgs.msg import CompressedImage, Image

from skillformer_core.errors import ImageError
from skillformer_core.images import (
    DEFAULT_PASSTHROUGH,
    PASSTHROUGH_ENCODINGS,
    image_from_compressed,
    image_from_raw,
    image_to_raw,
    resolve_encoding,
)
from skillformer_core.streams import STREAMS

__all__ = [
    "stamp_to_ns",
    "ns_to_stamp",
    "image_msg_to_rgb",
    "rgb_to_image_msg",
    "fill_message",
    "check_image_msg",
    "declare_passthrough",
    "fill_synced_members",
    "synced_members",
]



def stamp_to_ns(stamp: Any) -> int:
    """builtin_interfaces/Time -> integer nanoseconds."""
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def ns_to_stamp(stamp_ns: int) -> Time:
    """Integer nanoseconds -> builtin_interfaces/Time (negative stamps are refused by the message)."""
    sec, nanosec = divmod(int(stamp_ns), 1_000_000_000)
    return Time(sec=sec, nanosec=nanosec)


def image_msg_to_rgb(msg: Image | CompressedImage, size: tuple[int, int] | None = None,
                     where: str = "", passthrough: str = DEFAULT_PASSTHROUGH) -> np.ndarray:
    """RGB uint8 ``(H, W, 3)`` from an Image or CompressedImage; ``size=(W, H)`` resizes (INTER_AREA).

    ``passthrough`` is the declared channel order of a ``passthrough`` / ``8UCn`` image. Raises
    :class:`ImageError` naming ``where`` (the topic) and what is wrong.
    """
    if isinstance(msg, CompressedImage):
        return image_from_compressed(bytes(msg.data), msg.format, size=size, where=where)
    if isinstance(msg, Image):
        return image_from_raw(bytes(msg.data), msg.width, msg.height, msg.encoding, step=msg.step or None,
                              size=size, where=where, passthrough=passthrough)
    raise ImageError(f"{where}: expected sensor_msgs/Image or CompressedImage, got {type(msg).__name__}")


def rgb_to_image_msg(rgb: np.ndarray, stamp_ns: int, frame_id: str = "", encoding: str = "rgb8") -> Image:
    """sensor_msgs/Image from an RGB array, converted to ``encoding``."""
    data, step = image_to_raw(rgb, encoding)
    msg = Image()
    msg.header.stamp = ns_to_stamp(stamp_ns)
    msg.header.frame_id = frame_id
    msg.height, msg.width = int(rgb.shape[0]), int(rgb.shape[1])
    msg.encoding = encoding
    msg.is_bigendian = 0
    msg.step = step
    msg.data = data
    return msg




def fill_synced_members(out: Any, members: Sequence[Image | CompressedImage]) -> None:
    """Put the three member messages of a set into a SyncedObservation, raw or compressed as received."""
    transports = []
    for name, msg in zip(STREAMS, members):
        if isinstance(msg, CompressedImage):
            setattr(out, f"{name}_compressed", msg)
            transports.append(out.TRANSPORT_COMPRESSED)
        else:
            setattr(out, name, msg)
            transports.append(out.TRANSPORT_RAW)
    out.transports = transports


def synced_members(msg: Any) -> tuple[Image | CompressedImage, Image | CompressedImage, Image | CompressedImage]:
    """The three member messages of a SyncedObservation (rgb, tactile_left, tactile_right); ImageError for
    a member whose transport is unknown."""
    members = []
    for name, transport in zip(STREAMS, msg.transports):
        if transport == msg.TRANSPORT_COMPRESSED:
            members.append(getattr(msg, f"{name}_compressed"))
        elif transport == msg.TRANSPORT_RAW:
            members.append(getattr(msg, name))
        else:
            raise ImageError(f"SyncedObservation.{name}: unknown transport {transport}")
    return members[0], members[1], members[2]


def fill_message(msg: Any, fields: Mapping[str, Any]) -> Any:
    """Set ``msg``'s fields from a mapping of :mod:`skillformer_core.estimator.messages` (``header_stamp_ns`` /
    ``header_frame_id`` -> ``header``, ``<name>_ns`` -> the ``<name>`` Time field); returns ``msg``."""
    for name, value in fields.items():
        if name == "header_stamp_ns":
            msg.header.stamp = ns_to_stamp(value)
        elif name == "header_frame_id":
            msg.header.frame_id = value
        elif name.endswith("_ns"):
            setattr(msg, name[:-3], ns_to_stamp(value))
        else:
            setattr(msg, name, value)
    return msg


def declare_passthrough(msg: Image | CompressedImage, passthrough: str) -> None:
    """Relabel a ``passthrough`` / ``8UCn`` Image with the plain encoding it is decoded as (in place).

    The pixels are untouched; a SyncedObservation carrying the member then says how to decode it, for
    any consumer and for a recording of the sets.
    """
    if isinstance(msg, Image) and msg.encoding in PASSTHROUGH_ENCODINGS:
        msg.encoding = resolve_encoding(msg.encoding, passthrough)


def check_image_msg(msg: Image | CompressedImage, where: str = "", passthrough: str = DEFAULT_PASSTHROUGH) -> None:
    """Cheap structural check of an image message without decoding it (used by the synchronizer).

    Raises :class:`ImageError` for an unknown or refused encoding/format (YUV, 16-bit/depth; see
    :func:`skillformer_core.images.resolve_encoding`), zero size, or a data length that does not match
    ``step * height``.
    """
    from skillformer_core.images import channels_of, compressed_kind

    if isinstance(msg, CompressedImage):
        compressed_kind(msg.format, where)
        if len(msg.data) == 0:
            raise ImageError(f"{where}: empty CompressedImage data")
        return
    channels = channels_of(msg.encoding, where, passthrough=passthrough)
    if msg.width == 0 or msg.height == 0:
        raise ImageError(f"{where}: image has zero size {msg.width}x{msg.height}")
    step = msg.step or msg.width * channels
    if step < msg.width * channels:
        raise ImageError(f"{where}: step {step} < width*channels {msg.width * channels}")
    if len(msg.data) != step * msg.height:
        raise ImageError(f"{where}: data length {len(msg.data)} != step*height {step * msg.height}")
