"""The CDR layout of ``sensor_msgs/msg/Image`` and ``sensor_msgs/msg/CompressedImage``, read and written directly.

Images dominate a SkillFormer recording (a 640x480 rgb8 camera is ~28 MB/s), so the image path avoids
rosbags' generic (de)serializer: :func:`encode_image_cdr` / :func:`parse_image_cdr` (and the
CompressedImage pair) validate every length and hand out the pixel bytes as a zero-copy ``memoryview``.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass

import numpy as np

from ..errors import BagError
from ..images import DEFAULT_PASSTHROUGH, image_from_compressed, image_from_raw

__all__ = [
    "IMAGE_TYPE",
    "COMPRESSED_IMAGE_TYPE",
    "IMAGE_TYPES",
    "RawImageMsg",
    "CompressedImageMsg",
    "encode_image_cdr",
    "encode_compressed_cdr",
    "parse_image_cdr",
    "parse_compressed_cdr",
    "header_stamp",
]

IMAGE_TYPE = "sensor_msgs/msg/Image"
COMPRESSED_IMAGE_TYPE = "sensor_msgs/msg/CompressedImage"
IMAGE_TYPES = (IMAGE_TYPE, COMPRESSED_IMAGE_TYPE)
NS_PER_S = 1_000_000_000

# ---------------------------------------------------------------------------------------------------
# CDR codec of the two image messages
#
# A ROS 2 message on the wire / in a bag is a 4-byte encapsulation header (0x00 0x01 = CDR little
# endian, 0x00 0x00 = big endian, then two option bytes) followed by the fields in declaration order,
# each aligned to its own size relative to the end of that header. Strings are a uint32 length that
# counts a terminating NUL, then the bytes and the NUL; uint8[] is a uint32 count then the bytes.
#   Image:           stamp.sec i32, stamp.nanosec u32, frame_id str, height u32, width u32,
#                    encoding str, is_bigendian u8, step u32, data u8[]
#   CompressedImage: stamp.sec i32, stamp.nanosec u32, frame_id str, format str, data u8[]
# ---------------------------------------------------------------------------------------------------

_CDR_LE = b"\x00\x01\x00\x00"
_CDR_BE = b"\x00\x00\x00\x00"


@dataclass(frozen=True)
class RawImageMsg:
    """The fields of a ``sensor_msgs/msg/Image``; ``data`` is a view into the message buffer."""

    stamp_ns: int
    frame_id: str
    height: int
    width: int
    encoding: str
    is_bigendian: int
    step: int
    data: memoryview

    def to_rgb(self, size: tuple[int, int] | None = None, where: str = "",
               passthrough: str = DEFAULT_PASSTHROUGH) -> np.ndarray:
        """RGB uint8; ``passthrough`` is the channel order of a ``passthrough`` / ``8UCn`` frame."""
        return image_from_raw(self.data, self.width, self.height, self.encoding, self.step, size=size, where=where,
                              passthrough=passthrough)


@dataclass(frozen=True)
class CompressedImageMsg:
    """The fields of a ``sensor_msgs/msg/CompressedImage``; ``data`` is a view into the buffer."""

    stamp_ns: int
    frame_id: str
    format: str
    data: memoryview

    def to_rgb(self, size: tuple[int, int] | None = None, reduce: int | None = None, where: str = "") -> np.ndarray:
        return image_from_compressed(self.data, self.format, reduce=reduce, size=size, where=where)


def _split_stamp(stamp_ns: int) -> tuple[int, int]:
    if isinstance(stamp_ns, bool) or not isinstance(stamp_ns, (int, np.integer)):
        raise BagError(f"stamp_ns must be an integer (nanoseconds), got {stamp_ns!r}")
    sec, nanosec = divmod(int(stamp_ns), NS_PER_S)
    if not -(2**31) <= sec < 2**31:
        raise BagError(f"stamp_ns {stamp_ns} does not fit builtin_interfaces/Time (int32 seconds)")
    return sec, nanosec


class _CdrOut:
    """Little-endian CDR writer; alignment is relative to the end of the encapsulation header."""

    __slots__ = ("parts", "offset")

    def __init__(self) -> None:
        self.parts: list[bytes] = [_CDR_LE]
        self.offset = 0

    def _align(self, size: int) -> None:
        pad = -self.offset % size
        if pad:
            self.parts.append(b"\x00" * pad)
            self.offset += pad

    def raw(self, fmt: str, *values: Any) -> None:
        size = struct.calcsize("<" + fmt[0])
        self._align(size)
        chunk = struct.pack("<" + fmt, *values)
        self.parts.append(chunk)
        self.offset += len(chunk)

    def string(self, text: str) -> None:
        encoded = text.encode("utf-8") + b"\x00"
        self.raw("I", len(encoded))
        self.parts.append(encoded)
        self.offset += len(encoded)

    def octets(self, data: bytes | memoryview) -> None:
        self.raw("I", len(data))
        self.parts.append(bytes(data) if not isinstance(data, bytes) else data)
        self.offset += len(data)

    def getvalue(self) -> bytes:
        return b"".join(self.parts)


def encode_image_cdr(
    stamp_ns: int, frame_id: str, height: int, width: int, encoding: str, step: int, data: bytes
) -> bytes:
    """CDR bytes of a ``sensor_msgs/msg/Image`` (little endian, is_bigendian = 0)."""
    if len(data) != step * height:
        raise BagError(f"Image data length {len(data)} != step*height = {step}*{height}")
    sec, nanosec = _split_stamp(stamp_ns)
    out = _CdrOut()
    out.raw("iI", sec, nanosec)
    out.string(frame_id)
    out.raw("II", height, width)
    out.string(encoding)
    out.raw("B", 0)
    out.raw("I", step)
    out.octets(data)
    return out.getvalue()


def encode_compressed_cdr(stamp_ns: int, frame_id: str, fmt: str, data: bytes) -> bytes:
    """CDR bytes of a ``sensor_msgs/msg/CompressedImage`` (little endian)."""
    sec, nanosec = _split_stamp(stamp_ns)
    out = _CdrOut()
    out.raw("iI", sec, nanosec)
    out.string(frame_id)
    out.string(fmt)
    out.octets(data)
    return out.getvalue()


class _CdrIn:
    """Bounds-checked CDR reader over one serialized message; every failure is a ValueError."""

    __slots__ = ("buf", "pos", "endian", "what")

    def __init__(self, buf: bytes | memoryview, what: str) -> None:
        self.buf = memoryview(buf).cast("B") if not isinstance(buf, memoryview) else buf.cast("B")
        self.what = what
        if len(self.buf) < 4:
            raise ValueError(f"{what}: {len(self.buf)} bytes is shorter than the CDR header")
        header = bytes(self.buf[:4])
        if header[:2] == _CDR_LE[:2]:
            self.endian = "<"
        elif header[:2] == _CDR_BE[:2]:
            self.endian = ">"
        else:
            raise ValueError(f"{what}: unsupported CDR encapsulation {header[:2].hex()} (expected 0001 or 0000)")
        self.pos = 4

    def _align(self, size: int) -> None:
        self.pos += -(self.pos - 4) % size

    def _take(self, count: int, field_name: str) -> memoryview:
        end = self.pos + count
        if count < 0 or end > len(self.buf):
            raise ValueError(
                f"{self.what}: field {field_name!r} needs {count} bytes at offset {self.pos}, "
                f"message has {len(self.buf)} (truncated or not a {self.what})"
            )
        view = self.buf[self.pos:end]
        self.pos = end
        return view

    def unpack(self, fmt: str, field_name: str) -> tuple[Any, ...]:
        size = struct.calcsize("<" + fmt[0])
        self._align(size)
        return struct.unpack(self.endian + fmt, self._take(struct.calcsize("<" + fmt), field_name))

    def string(self, field_name: str) -> str:
        (length,) = self.unpack("I", field_name)
        if length == 0:
            return ""  # some serializers write an empty string as a bare zero length
        raw = self._take(length, field_name)
        if raw[-1] != 0:
            raise ValueError(f"{self.what}: string {field_name!r} is not NUL-terminated")
        try:
            return bytes(raw[:-1]).decode("utf-8")
        except UnicodeDecodeError as exc:
            raise ValueError(f"{self.what}: string {field_name!r} is not UTF-8: {exc}") from None

    def octets(self, field_name: str) -> memoryview:
        (length,) = self.unpack("I", field_name)
        return self._take(length, field_name)

    def finish(self) -> None:
        # The uint8[] payload ends the message; serializers may pad the total to a multiple of 4.
        trailing = len(self.buf) - self.pos
        if trailing > 3:
            raise ValueError(f"{self.what}: {trailing} unexpected bytes after the last field")

    def stamp_ns(self) -> int:
        sec, nanosec = self.unpack("iI", "header.stamp")
        if nanosec >= NS_PER_S:
            raise ValueError(f"{self.what}: header.stamp.nanosec {nanosec} >= 1e9")
        return sec * NS_PER_S + nanosec


def parse_image_cdr(data: bytes | memoryview) -> RawImageMsg:
    """Fields of a serialized ``sensor_msgs/msg/Image``; ValueError naming the bad field."""
    cdr = _CdrIn(data, "sensor_msgs/msg/Image")
    stamp = cdr.stamp_ns()
    frame_id = cdr.string("header.frame_id")
    height, width = cdr.unpack("II", "height/width")
    encoding = cdr.string("encoding")
    (is_bigendian,) = cdr.unpack("B", "is_bigendian")
    (step,) = cdr.unpack("I", "step")
    pixels = cdr.octets("data")
    cdr.finish()
    return RawImageMsg(stamp, frame_id, height, width, encoding, is_bigendian, step, pixels)


def parse_compressed_cdr(data: bytes | memoryview) -> CompressedImageMsg:
    """Fields of a serialized ``sensor_msgs/msg/CompressedImage``; ValueError naming the bad field."""
    cdr = _CdrIn(data, "sensor_msgs/msg/CompressedImage")
    stamp = cdr.stamp_ns()
    frame_id = cdr.string("header.frame_id")
    fmt = cdr.string("format")
    payload = cdr.octets("data")
    cdr.finish()
    return CompressedImageMsg(stamp, frame_id, fmt, payload)


def header_stamp(data: bytes, where: str) -> int:
    """The header stamp at the start of any stamped message, without parsing the rest."""
    if len(data) < 12:
        raise BagError(f"{where}: {len(data)} bytes is too short for a message header (truncated)")
    if data[:2] == _CDR_LE[:2]:
        sec, nanosec = struct.unpack_from("<iI", data, 4)
    elif data[:2] == _CDR_BE[:2]:
        sec, nanosec = struct.unpack_from(">iI", data, 4)
    else:
        raise BagError(f"{where}: unsupported CDR encapsulation {bytes(data[:2]).hex()}")
    if nanosec >= NS_PER_S:
        raise BagError(f"{where}: header.stamp.nanosec {nanosec} >= 1e9 (corrupt message)")
    return sec * NS_PER_S + nanosec
