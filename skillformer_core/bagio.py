"""Reading and writing rosbag2 recordings (MCAP or sqlite3) without a ROS install.

Built on rosbags. Images dominate a SkillFormer recording (a 640x480 rgb8 camera is ~28 MB/s), so the
image path avoids rosbags' generic (de)serializer: :func:`encode_image_cdr` / :func:`parse_image_cdr`
(and the CompressedImage pair) read and write the little CDR layout of ``sensor_msgs/msg/Image`` and
``sensor_msgs/msg/CompressedImage`` directly, validating every length, and hand out the pixel bytes as
a zero-copy ``memoryview``. Everything else goes through the rosbags typestore.

Writing (:class:`BagWriter`) happens in a hidden temporary directory next to the target that is renamed
into place on a successful close, so a crash never leaves a half-written bag at ``path``.
Reading (:class:`BagReader`) iterates image messages in log-time order as light :class:`ImageRecord`
objects whose pixels are decoded only on demand. Every failure is a :class:`BagError` naming the bag,
and where it applies the topic and the message index within that topic.
"""

from __future__ import annotations

import json
import os
import shutil
import struct
import tempfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterable, Iterator, Mapping, Sequence

import numpy as np

from .fsutil import replace_directory
from .errors import BagError, ImageError
from .images import (
    DEFAULT_PASSTHROUGH,
    compressed_kind,
    image_from_compressed,
    image_from_raw,
    image_to_compressed,
    image_to_raw,
    resolve_encoding,
)

__all__ = [
    "IMAGE_TYPE",
    "COMPRESSED_IMAGE_TYPE",
    "QOS_PRESETS",
    "RawImageMsg",
    "CompressedImageMsg",
    "encode_image_cdr",
    "encode_compressed_cdr",
    "parse_image_cdr",
    "parse_compressed_cdr",
    "load_msg_definitions",
    "project_msg_dir",
    "make_typestore",
    "BagWriter",
    "ImageRecord",
    "BagReader",
    "bag_info",
    "is_bag_dir",
    "bag_duration_s",
    "find_bags",
]

IMAGE_TYPE = "sensor_msgs/msg/Image"
COMPRESSED_IMAGE_TYPE = "sensor_msgs/msg/CompressedImage"
_STORAGES = ("mcap", "sqlite3")
_NS_PER_S = 1_000_000_000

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
    sec, nanosec = divmod(int(stamp_ns), _NS_PER_S)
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
        if nanosec >= _NS_PER_S:
            raise ValueError(f"{self.what}: header.stamp.nanosec {nanosec} >= 1e9")
        return sec * _NS_PER_S + nanosec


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


# ---------------------------------------------------------------------------------------------------
# Type store and custom message definitions
# ---------------------------------------------------------------------------------------------------


def project_msg_dir() -> Path:
    """``msg_schemas/msg`` of this repository (the skillformer_msgs definitions)."""
    return Path(__file__).resolve().parents[1] / "msg_schemas" / "msg"


def load_msg_definitions(msg_dir: str | Path, package: str) -> dict[str, str]:
    """``{"<package>/msg/<Name>": text}`` for every ``<Name>.msg`` in ``msg_dir``."""
    msg_dir = Path(msg_dir)
    files = sorted(msg_dir.glob("*.msg"))
    if not files:
        raise BagError(f"No .msg files in {msg_dir}")
    return {f"{package}/msg/{f.stem}": f.read_text() for f in files}


def make_typestore(definitions: Mapping[str, str] | None = None) -> Any:
    """A ROS 2 Jazzy rosbags typestore, plus ``definitions`` ({msgtype: .msg text}) registered."""
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    store = get_typestore(Stores.ROS2_JAZZY)
    if definitions:
        types: dict[str, Any] = {}
        for msgtype, text in definitions.items():
            try:
                types.update(get_types_from_msg(text, msgtype))
            except Exception as exc:  # rosbags raises its own parser errors
                raise BagError(f"Could not parse message definition {msgtype}: {exc}") from exc
        try:
            store.register(types)
        except Exception as exc:
            raise BagError(f"Could not register message types {sorted(types)}: {exc}") from exc
        for msgtype in definitions:
            # Registration accepts unresolved field types; generating the definition resolves them all,
            # so a typo fails here, naming the message, rather than at the first write.
            try:
                store.generate_msgdef(msgtype, ros_version=2)
                store.hash_rihs01(msgtype)
            except Exception as exc:
                raise BagError(f"Message definition {msgtype} is incomplete: {exc}") from exc
    return store


# ---------------------------------------------------------------------------------------------------
# Writer
# ---------------------------------------------------------------------------------------------------

#: Offered QoS recorded with a topic; `skillformer-bag play` republishes with it.
QOS_PRESETS: dict[str, dict[str, Any]] = {
    # rclpy's default: reliable, volatile, keep last 10 (what realsense-ros uses for images).
    "reliable": {"history": "KEEP_LAST", "depth": 10, "reliability": "RELIABLE", "durability": "VOLATILE"},
    # rclpy.qos.qos_profile_sensor_data
    "sensor_data": {"history": "KEEP_LAST", "depth": 5, "reliability": "BEST_EFFORT", "durability": "VOLATILE"},
    "transient_local": {"history": "KEEP_LAST", "depth": 1, "reliability": "RELIABLE",
                        "durability": "TRANSIENT_LOCAL"},
}


def _qos_profiles(qos: str | None) -> list[Any]:
    if qos is None:
        return []
    if qos not in QOS_PRESETS:
        raise BagError(f"unknown qos preset {qos!r} (known: {sorted(QOS_PRESETS)})")
    from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime

    preset = QOS_PRESETS[qos]
    default = QosTime(sec=0, nsec=0)  # RMW_DURATION_UNSPECIFIED: the middleware default (infinite)
    return [
        Qos(
            history=QosHistory[preset["history"]],
            depth=preset["depth"],
            reliability=QosReliability[preset["reliability"]],
            durability=QosDurability[preset["durability"]],
            deadline=default,
            lifespan=default,
            liveliness=QosLiveliness.AUTOMATIC,
            liveliness_lease_duration=default,
            avoid_ros_namespace_conventions=False,
        )
    ]


class BagWriter:
    """Write a rosbag2 directory atomically; use as a context manager.

    ::

        with BagWriter(path) as bag:
            bag.add_image_topic("/camera/camera/color/image_raw")
            bag.write_image("/camera/camera/color/image_raw", stamp_ns, rgb, encoding="rgb8")

    The bag is written under ``<parent>/.<name>.<random>.tmp/<name>`` and renamed to ``path`` when the
    ``with`` block exits normally; on an exception the temporary directory is removed. ``header.stamp``
    is ``stamp_ns`` (the capture stamp); the bag's log time is ``log_time_ns`` (the receive time) or
    ``stamp_ns`` when not given. Files added with :meth:`add_file` (e.g. ``annotations.json``) land in the
    bag directory in the same rename.
    """

    def __init__(
        self,
        path: str | Path,
        storage: str = "mcap",
        overwrite: bool = False,
        msg_definitions: Mapping[str, str] | None = None,
        version: int = 9,
    ) -> None:
        if storage not in _STORAGES:
            raise BagError(f"{path}: storage must be one of {_STORAGES}, got {storage!r}")
        if version not in (8, 9):
            raise BagError(f"{path}: rosbag2 version must be 8 or 9, got {version!r}")
        self.path = Path(path)
        self.storage = storage
        self.overwrite = overwrite
        self.version = version
        self._definitions: dict[str, str] = dict(msg_definitions or {})
        self._typestore: Any = None
        self._writer: Any = None
        self._tmp_root: Path | None = None
        self._topics: dict[str, tuple[Any, str]] = {}  # topic -> (connection, msgtype)
        self._files: dict[str, bytes] = {}
        self._closed = False

    # -- lifecycle -----------------------------------------------------------------------------------
    def __enter__(self) -> "BagWriter":
        self.open()
        return self

    def __exit__(self, exc_type: Any, exc: Any, tb: Any) -> None:
        if exc_type is None:
            self.close()
        else:
            self.abort()

    def open(self) -> None:
        from rosbags.rosbag2 import StoragePlugin, Writer

        if self._writer is not None or self._closed:
            raise BagError(f"{self.path}: BagWriter can be opened only once")
        if self.path.exists() and not self.overwrite:
            raise BagError(f"{self.path} exists already (pass overwrite=True to replace it)")
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._tmp_root = Path(tempfile.mkdtemp(dir=self.path.parent, prefix=f".{self.path.name}.", suffix=".tmp"))
        plugin = StoragePlugin.MCAP if self.storage == "mcap" else StoragePlugin.SQLITE3
        try:
            self._typestore = make_typestore(self._definitions)
            # The bag is created under its final name inside the temp dir, so the storage file is
            # called <name>.mcap / <name>.db3 as rosbag2 itself would name it.
            self._writer = Writer(self._tmp_root / self.path.name, version=self.version, storage_plugin=plugin)
            self._writer.open()
        except BaseException:
            shutil.rmtree(self._tmp_root, ignore_errors=True)
            self._tmp_root = None
            raise

    def close(self) -> Path:
        """Finish the bag and move it to ``path``; returns ``path``."""
        writer = self._require_open()
        tmp_root = self._tmp_root
        assert tmp_root is not None
        try:
            writer.close()
            staged = tmp_root / self.path.name
            for name, content in self._files.items():
                (staged / name).write_bytes(content)
            replace_directory(staged, self.path)  # overwrite=True was checked at open
        except Exception as exc:
            raise BagError(f"Could not finish bag {self.path}: {exc}") from exc
        finally:
            self._writer = None
            self._closed = True
            shutil.rmtree(tmp_root, ignore_errors=True)
            self._tmp_root = None
        return self.path

    def abort(self) -> None:
        """Discard everything written so far; ``path`` is left untouched."""
        writer, tmp_root = self._writer, self._tmp_root
        self._writer, self._tmp_root, self._closed = None, None, True
        if writer is not None and writer.storage is not None:
            try:
                writer.storage.abort()
            except Exception:  # best effort; the directory is removed below anyway
                pass
        if tmp_root is not None:
            shutil.rmtree(tmp_root, ignore_errors=True)

    def _require_open(self) -> Any:
        if self._writer is None:
            raise BagError(f"{self.path}: BagWriter is not open (use it as a context manager)")
        return self._writer

    # -- types and topics ----------------------------------------------------------------------------
    def register_msg_definitions(self, definitions: Mapping[str, str]) -> None:
        """Register custom message types ({msgtype: .msg text}) before adding their topics."""
        self._require_open()
        make_typestore(definitions)  # validate the texts on their own first, for a clear error
        merged = {**self._definitions, **definitions}
        self._typestore = make_typestore(merged)
        self._definitions = merged

    def register_msg_dir(self, msg_dir: str | Path, package: str) -> None:
        """Register every ``.msg`` of ``msg_dir`` as ``<package>/msg/<Name>``."""
        self.register_msg_definitions(load_msg_definitions(msg_dir, package))

    def add_topic(self, topic: str, msgtype: str, qos: str | None = None) -> None:
        """Declare ``topic`` with ``msgtype`` (a type known to the typestore) and an offered QoS preset."""
        writer = self._require_open()
        if topic in self._topics:
            existing = self._topics[topic][1]
            if existing != msgtype:
                raise BagError(f"{self.path}: topic {topic} already added with type {existing}, not {msgtype}")
            return
        if msgtype not in self._typestore.types:
            raise BagError(
                f"{self.path}: topic {topic}: unknown message type {msgtype} "
                "(register its .msg definition first)"
            )
        try:
            conn = writer.add_connection(
                topic, msgtype, typestore=self._typestore, offered_qos_profiles=_qos_profiles(qos)
            )
        except BagError:
            raise
        except Exception as exc:
            raise BagError(f"{self.path}: could not add topic {topic} ({msgtype}): {exc}") from exc
        self._topics[topic] = (conn, msgtype)

    def add_image_topic(self, topic: str, compressed: bool = False, qos: str | None = None) -> None:
        self.add_topic(topic, COMPRESSED_IMAGE_TYPE if compressed else IMAGE_TYPE, qos)

    def add_file(self, name: str, content: str | bytes) -> None:
        """Place a side file (e.g. ``annotations.json``) in the bag directory at close."""
        if "/" in name or name in ("", ".", "..", "metadata.yaml"):
            raise BagError(f"{self.path}: invalid side file name {name!r}")
        self._files[name] = content.encode("utf-8") if isinstance(content, str) else bytes(content)

    def add_json(self, name: str, obj: Any) -> None:
        self.add_file(name, json.dumps(obj, indent=1))

    # -- writing -------------------------------------------------------------------------------------
    def _write(self, topic: str, expected_type: str | None, log_time_ns: int, data: bytes) -> None:
        writer = self._require_open()
        if topic not in self._topics:
            if expected_type is None:
                raise BagError(f"{self.path}: topic {topic} was not added")
            self.add_topic(topic, expected_type)
        conn, msgtype = self._topics[topic]
        if expected_type is not None and msgtype != expected_type:
            raise BagError(f"{self.path}: topic {topic} has type {msgtype}, cannot write a {expected_type}")
        if isinstance(log_time_ns, bool) or not isinstance(log_time_ns, (int, np.integer)) or log_time_ns < 0:
            raise BagError(f"{self.path}: topic {topic}: log_time_ns must be a non-negative int, got {log_time_ns!r}")
        writer.write(conn, int(log_time_ns), data)

    def write_image(
        self,
        topic: str,
        stamp_ns: int,
        image: np.ndarray,
        encoding: str = "rgb8",
        frame_id: str = "",
        log_time_ns: int | None = None,
        passthrough: str = DEFAULT_PASSTHROUGH,
    ) -> None:
        """Write an RGB (or mono) uint8 image as a ``sensor_msgs/Image`` in ``encoding``.

        ``encoding="passthrough"`` (or ``8UC3`` ...) writes the pixels in the ``passthrough`` channel
        order under that label, as cv_bridge does for an OpenCV frame.
        """
        try:
            wire = resolve_encoding(encoding, passthrough, where=f"{self.path}: topic {topic}")
            data, step = image_to_raw(image, wire, where=f"{self.path}: topic {topic}")
        except ImageError as exc:
            raise BagError(str(exc)) from exc
        height, width = image.shape[:2]
        cdr = encode_image_cdr(stamp_ns, frame_id, height, width, encoding, step, data)
        self._write(topic, IMAGE_TYPE, stamp_ns if log_time_ns is None else log_time_ns, cdr)

    def write_compressed(
        self,
        topic: str,
        stamp_ns: int,
        image_rgb: np.ndarray,
        fmt: str = "jpeg",
        quality: int = 90,
        frame_id: str = "",
        log_time_ns: int | None = None,
    ) -> None:
        """Write an RGB image as a ``sensor_msgs/CompressedImage`` (jpeg or png).

        The format string follows image_transport's compressed plugin: ``"rgb8; jpeg compressed bgr8"``.
        """
        where = f"{self.path}: topic {topic}"
        try:
            kind = compressed_kind(fmt, where)
            payload = image_to_compressed(image_rgb, kind, quality, where=where)
        except ImageError as exc:
            raise BagError(str(exc)) from exc
        source = "mono8" if image_rgb.ndim == 2 else "rgb8"
        fmt_string = f"{source}; {kind} compressed {'mono8' if source == 'mono8' else 'bgr8'}"
        cdr = encode_compressed_cdr(stamp_ns, frame_id, fmt_string, payload)
        self._write(topic, COMPRESSED_IMAGE_TYPE, stamp_ns if log_time_ns is None else log_time_ns, cdr)

    def write_raw(self, topic: str, msgtype: str, msg: Any, log_time_ns: int) -> None:
        """Write a message object (serialized with the typestore) or ready CDR bytes on ``topic``.

        The topic is added with ``msgtype`` on first use; this is the path of generic recording.
        """
        if topic not in self._topics:
            self.add_topic(topic, msgtype)
        if isinstance(msg, (bytes, bytearray, memoryview)):
            data = bytes(msg)
        else:
            try:
                data = bytes(self._typestore.serialize_cdr(msg, msgtype))
            except Exception as exc:
                raise BagError(f"{self.path}: topic {topic}: could not serialize {msgtype}: {exc}") from exc
        self._write(topic, msgtype, log_time_ns, data)

    @property
    def typestore(self) -> Any:
        """The rosbags typestore (ROS 2 Jazzy + registered definitions), e.g. to build message objects."""
        self._require_open()
        return self._typestore


# ---------------------------------------------------------------------------------------------------
# Reader
# ---------------------------------------------------------------------------------------------------

_IMAGE_TYPES = (IMAGE_TYPE, COMPRESSED_IMAGE_TYPE)


def is_bag_dir(path: str | Path) -> bool:
    """True for a rosbag2 directory (one holding ``metadata.yaml``)."""
    return (Path(path) / "metadata.yaml").is_file()


def bag_duration_s(path: str | Path) -> float:
    """Recorded duration from ``metadata.yaml`` alone (no storage file is opened)."""
    import yaml

    meta_path = Path(path) / "metadata.yaml"
    try:
        meta = yaml.safe_load(meta_path.read_text())
        return int(meta["rosbag2_bagfile_information"]["duration"]["nanoseconds"]) / _NS_PER_S
    except (OSError, yaml.YAMLError, KeyError, TypeError, ValueError) as exc:
        raise BagError(f"Could not read the duration from {meta_path}: {exc}") from exc


def find_bags(paths: Iterable[str | Path]) -> list[Path]:
    """Bag directories among ``paths``: each path is a bag, or a folder searched recursively for bags.

    Hidden directories (``.name``, e.g. a writer's temporary directory) are skipped; symbolic links to
    bags or to folders of bags are followed (a folder of links is a common way to pick recordings), each
    real directory once, so a link cycle ends; the result is sorted within each given folder and free of
    duplicates (the same bag reached twice is listed once).
    """
    found: list[Path] = []
    seen: set[Path] = set()
    for raw in paths:
        path = Path(raw)
        if not path.exists():
            raise BagError(f"{path} does not exist" + (" (a broken symbolic link)" if path.is_symlink() else ""))
        if is_bag_dir(path):
            candidates = [path]
        elif path.is_dir():
            candidates = []
            visited: set[str] = set()
            for root, dirs, _files in os.walk(path, followlinks=True):
                real = os.path.realpath(root)
                if real in visited:  # a link back up the tree, or two links to one folder
                    dirs[:] = []
                    continue
                visited.add(real)
                dirs[:] = sorted(d for d in dirs if not d.startswith("."))
                here = Path(root)
                if here != path and is_bag_dir(here):
                    candidates.append(here)
                    dirs[:] = []  # a bag does not contain bags
            if not candidates:
                raise BagError(f"{path} is neither a rosbag2 directory nor contains one")
        else:
            raise BagError(f"{path} is not a rosbag2 directory (no metadata.yaml)")
        for bag in sorted(candidates):
            key = bag.resolve()
            if key not in seen:
                seen.add(key)
                found.append(bag)
    return found


@dataclass(frozen=True)
class ImageRecord:
    """One image message of a bag: where it is, its stamps, and its still-undecoded bytes.

    ``index`` counts messages of ``topic`` from 0 in log-time order; errors name ``bag``, ``topic``
    and ``index``. :meth:`decode` validates the message completely and returns RGB uint8.
    """

    bag: str
    topic: str
    index: int
    msgtype: str
    stamp_ns: int
    log_time_ns: int
    data: bytes = field(repr=False)

    @property
    def where(self) -> str:
        return f"{self.bag}: topic {self.topic} message {self.index}"

    def message(self) -> RawImageMsg | CompressedImageMsg:
        """The parsed fields (pixels not copied); :class:`BagError` if the CDR is malformed."""
        try:
            if self.msgtype == IMAGE_TYPE:
                return parse_image_cdr(self.data)
            return parse_compressed_cdr(self.data)
        except ValueError as exc:
            raise BagError(f"{self.where}: {exc}") from None

    def decode(self, size: tuple[int, int] | None = None, reduce: int | None = None,
               passthrough: str = DEFAULT_PASSTHROUGH) -> np.ndarray:
        """RGB uint8 ``(H, W, 3)``; with ``size=(W, H)`` resized (INTER_AREA).

        ``reduce`` applies to compressed images only (see :func:`~.images.image_from_compressed`:
        None picks the fastest JPEG decode that still covers ``size``); ``passthrough`` to raw ones
        whose encoding has no channel order (:func:`~.images.resolve_encoding`).
        """
        msg = self.message()
        try:
            if isinstance(msg, RawImageMsg):
                return msg.to_rgb(size=size, passthrough=passthrough)
            return msg.to_rgb(size=size, reduce=reduce)
        except ImageError as exc:
            raise BagError(f"{self.where}: {exc}") from None


def _header_stamp(data: bytes, where: str) -> int:
    """The header stamp at the start of any stamped message, without parsing the rest."""
    if len(data) < 12:
        raise BagError(f"{where}: {len(data)} bytes is too short for a message header (truncated)")
    if data[:2] == _CDR_LE[:2]:
        sec, nanosec = struct.unpack_from("<iI", data, 4)
    elif data[:2] == _CDR_BE[:2]:
        sec, nanosec = struct.unpack_from(">iI", data, 4)
    else:
        raise BagError(f"{where}: unsupported CDR encapsulation {bytes(data[:2]).hex()}")
    if nanosec >= _NS_PER_S:
        raise BagError(f"{where}: header.stamp.nanosec {nanosec} >= 1e9 (corrupt message)")
    return sec * _NS_PER_S + nanosec


def _check_reader_metadata(reader: Any, path: Path) -> None:
    """Refuse metadata that rosbags accepts unchecked (a corrupted metadata.yaml can turn a count into a
    string), so later arithmetic never fails with a bare TypeError / ValueError."""

    def integer(value: Any, what: str) -> None:
        if isinstance(value, bool) or not isinstance(value, int):
            raise BagError(f"Bag {path}: metadata.yaml: {what} must be an integer, got {value!r} (corrupt?)")

    integer(reader.message_count, "message_count")
    integer(reader.start_time, "starting_time")
    integer(reader.end_time, "duration")
    for conn in reader.connections:
        for what, value in (("name", conn.topic), ("type", conn.msgtype)):
            if not isinstance(value, str):
                raise BagError(f"Bag {path}: metadata.yaml: topic {what} must be a string, got {value!r} (corrupt?)")
        integer(conn.msgcount, f"message_count of topic {conn.topic}")


class BagReader:
    """Read a rosbag2 directory (MCAP or sqlite3); use as a context manager.

    ::

        with BagReader(bag_dir) as bag:
            for rec in bag.images(["/camera/camera/color/image_raw"]):
                rgb = rec.decode(size=(64, 48))
    """

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self._reader: Any = None
        self._storage_id: str | None = None

    def __enter__(self) -> "BagReader":
        self.open()
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()

    def open(self) -> None:
        from rosbags.rosbag2 import Reader

        if not self.path.exists():
            raise BagError(f"Bag {self.path} does not exist")
        if not self.path.is_dir():
            raise BagError(f"Bag {self.path} is not a directory (a rosbag2 bag is a folder with metadata.yaml)")
        if not (self.path / "metadata.yaml").is_file():
            raise BagError(f"Bag {self.path} has no metadata.yaml (not a rosbag2 directory, or unfinished)")
        try:
            reader = Reader(self.path)
            reader.open()
        except Exception as exc:  # rosbags raises ReaderError, OSError, KeyError on bad metadata
            raise BagError(f"Could not open bag {self.path}: {exc}") from exc
        try:
            _check_reader_metadata(reader, self.path)
        except BagError:
            reader.close()
            raise
        self._reader = reader

    def close(self) -> None:
        if self._reader is not None:
            try:
                self._reader.close()
            finally:
                self._reader = None

    def _require(self) -> Any:
        if self._reader is None:
            raise BagError(f"Bag {self.path} is not open (use BagReader as a context manager)")
        return self._reader

    # -- metadata ----------------------------------------------------------------------------------
    @property
    def topics(self) -> dict[str, str]:
        """topic -> message type."""
        return {c.topic: c.msgtype for c in self._require().connections}

    @property
    def counts(self) -> dict[str, int]:
        counts: dict[str, int] = {}
        for c in self._require().connections:
            counts[c.topic] = counts.get(c.topic, 0) + c.msgcount
        return counts

    @property
    def storage(self) -> str:
        """The storage plugin named in metadata.yaml ("mcap" or "sqlite3")."""
        self._require()
        if self._storage_id is None:
            import yaml

            try:
                meta = yaml.safe_load((self.path / "metadata.yaml").read_text())
                self._storage_id = str(meta["rosbag2_bagfile_information"]["storage_identifier"])
            except Exception as exc:
                raise BagError(f"Bag {self.path}: could not read storage_identifier from metadata.yaml: {exc}") from exc
        return self._storage_id

    @property
    def start_ns(self) -> int:
        return int(self._require().start_time)

    @property
    def end_ns(self) -> int:
        return int(self._require().end_time)

    @property
    def message_count(self) -> int:
        return int(self._require().message_count)

    def qos(self, topic: str) -> list[Any]:
        """Offered QoS profiles recorded for ``topic`` (rosbags Qos tuples)."""
        return [q for c in self._require().connections if c.topic == topic for q in c.ext.offered_qos_profiles]

    def msgdef(self, topic: str) -> tuple[str, str]:
        """(format, text) of the message definition stored for ``topic``."""
        for c in self._require().connections:
            if c.topic == topic:
                return c.msgdef.format.name.lower(), c.msgdef.data
        raise self._missing(topic)

    def _missing(self, topic: str) -> BagError:
        return BagError(f"Bag {self.path}: topic {topic} not found (topics: {sorted(self.topics)})")

    def check_image_topics(self, topics: Sequence[str]) -> dict[str, str]:
        """topic -> msgtype for ``topics``; :class:`BagError` if one is missing or not an image type."""
        known = self.topics
        result: dict[str, str] = {}
        for topic in topics:
            if topic not in known:
                raise self._missing(topic)
            if known[topic] not in _IMAGE_TYPES:
                raise BagError(
                    f"Bag {self.path}: topic {topic} has type {known[topic]}, expected one of {list(_IMAGE_TYPES)}"
                )
            result[topic] = known[topic]
        return result

    # -- iteration ---------------------------------------------------------------------------------
    @property
    def connections(self) -> list[Any]:
        """The storage's connections (rosbags ``Connection`` records: topic, msgtype, msgcount, ext)."""
        return list(self._require().connections)

    @property
    def start_time_ns(self) -> int:
        """Log time of the first message (any topic); 0 for an empty bag."""
        reader = self._require()
        return int(reader.start_time) if reader.message_count else 0

    @property
    def end_time_ns(self) -> int:
        """Log time of the last message (any topic); 0 for an empty bag."""
        reader = self._require()
        # rosbags reports end_time as last + 1 ns (an exclusive bound); give the last message's time.
        return int(reader.end_time) - 1 if reader.message_count else 0

    def messages(self, topics: Sequence[str] | None = None,
                 start_ns: int | None = None) -> Iterator[tuple[str, str, int, bytes]]:
        """(topic, msgtype, log_time_ns, cdr bytes) in log-time order, optionally for ``topics`` only and
        from log time ``start_ns`` on."""
        reader = self._require()
        if topics is None:
            conns = list(reader.connections)
        else:
            known = self.topics
            for topic in topics:
                if topic not in known:
                    raise self._missing(topic)
            wanted = set(topics)
            conns = [c for c in reader.connections if c.topic in wanted]
        if not conns:
            return
        iterator = reader.messages(connections=conns, start=start_ns)
        while True:
            try:
                conn, log_time_ns, data = next(iterator)
            except StopIteration:
                return
            except Exception as exc:  # truncated chunk, corrupt sqlite page, bad compression ...
                raise BagError(f"Could not read bag {self.path} (truncated or corrupt?): {exc}") from exc
            # A corrupt sqlite3 record can change a column's type (sqlite is dynamically typed).
            if not isinstance(data, (bytes, bytearray, memoryview)):
                raise BagError(f"Could not read bag {self.path}: topic {conn.topic}: message data is "
                               f"{type(data).__name__}, not bytes (corrupt storage file)")
            if isinstance(log_time_ns, bool) or not isinstance(log_time_ns, int):
                raise BagError(f"Could not read bag {self.path}: topic {conn.topic}: log time {log_time_ns!r} "
                               "is not an integer (corrupt storage file)")
            yield conn.topic, conn.msgtype, int(log_time_ns), data

    def images(self, topics: Sequence[str],
               on_bad: Callable[[str, int, str], None] | None = None) -> Iterator[ImageRecord]:
        """Image messages of ``topics`` in log-time (receive) order, as light :class:`ImageRecord` s.

        A message whose header cannot be read (truncated, unknown CDR encapsulation) raises
        :class:`BagError`; with ``on_bad`` it is reported as ``on_bad(topic, index, reason)`` and skipped
        instead (indices still count it, so they stay the message's position in its topic).
        """
        types = self.check_image_topics(topics)
        index = dict.fromkeys(types, 0)
        bag = str(self.path)
        for topic, msgtype, log_time_ns, data in self.messages(list(types)):
            i = index[topic]
            index[topic] = i + 1
            try:
                stamp = _header_stamp(data, f"{bag}: topic {topic} message {i}")
            except BagError as exc:
                if on_bad is None:
                    raise
                on_bad(topic, i, str(exc).split(f"message {i}: ", 1)[-1])
                continue
            yield ImageRecord(bag, topic, i, msgtype, stamp, log_time_ns, data)


def _rate_hz(times: list[int]) -> float | None:
    if len(times) < 2 or times[-1] <= times[0]:
        return None
    return (len(times) - 1) / ((times[-1] - times[0]) / _NS_PER_S)


def _annotation_summary(path: Path) -> dict[str, Any] | None:
    from .annotations import ANNOTATION_FILENAME, load_annotation
    from .errors import AnnotationError

    if not (path / ANNOTATION_FILENAME).is_file():
        return None
    try:
        ann = load_annotation(path)
    except AnnotationError as exc:
        return {"error": str(exc)}
    return {
        "task": ann.task,
        "episode": ann.episode,
        "skills": [
            {
                "skill": s.skill,
                "progress_type": s.progress_type.value,
                "start_ns": s.start_ns,
                "end_ns": s.end_ns,
                "duration_s": (s.end_ns - s.start_ns) / _NS_PER_S,
                "outcome": s.outcome,
            }
            for s in ann.skills
        ],
    }


def bag_info(path: str | Path) -> dict[str, Any]:
    """Summary of a bag: storage, size, duration, and per topic type, count and rates.

    Rates are measured over the log times (receive rate) and, for image topics, over the header stamps
    (capture rate), whose quality is named (``stamps``: zero, frozen, out of order, or ok; a stream with
    zero or frozen stamps has no stamp rate and is synchronized by log time under stamp source ``auto``);
    this scans the bag once without decoding pixels. ``annotation`` summarises
    ``annotations.json`` when present (or holds ``{"error": ...}`` if it is invalid).
    """
    path = Path(path)
    with BagReader(path) as bag:
        topics = bag.topics
        log_times: dict[str, list[int]] = {t: [] for t in topics}
        stamps: dict[str, list[int]] = {t: [] for t in topics if topics[t] in _IMAGE_TYPES}
        index = dict.fromkeys(topics, 0)
        for topic, _msgtype, log_time_ns, data in bag.messages():
            log_times[topic].append(log_time_ns)
            if topic in stamps:
                stamps[topic].append(_header_stamp(data, f"{path}: topic {topic} message {index[topic]}"))
            index[topic] += 1
        storage, start_ns, end_ns = bag.storage, bag.start_ns, bag.end_ns
        count = bag.message_count
    size = sum(f.stat().st_size for f in path.rglob("*") if f.is_file())
    topic_rows = []
    for topic in sorted(topics):
        row: dict[str, Any] = {
            "name": topic,
            "type": topics[topic],
            "count": len(log_times[topic]),
            "rate_hz": _rate_hz(log_times[topic]),
        }
        if topic in stamps:
            from .stamps import stamp_quality

            ordered = stamps[topic]
            quality = stamp_quality(ordered)
            # Zero or frozen stamps have no rate: say what they are instead of a number from one interval.
            row["stamp_rate_hz"] = None if quality.fault is not None else _rate_hz(sorted(ordered))
            row["stamps_monotonic"] = all(b > a for a, b in zip(ordered, ordered[1:]))
            row["stamps"] = quality.label  # "ok", "zero stamps (all 0 ...)", "frozen stamps (...)", "out of order (...)"
            row["stamp_fault"] = None if quality.fault is None else quality.fault.value
        topic_rows.append(row)
    return {
        "path": str(path),
        "storage": storage,
        "size_bytes": size,
        "message_count": count,
        "start_ns": start_ns if count else None,
        "end_ns": end_ns if count else None,
        "duration_s": (end_ns - start_ns) / _NS_PER_S if count else 0.0,
        "topics": topic_rows,
        "annotation": _annotation_summary(path),
    }
