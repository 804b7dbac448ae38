"""Writing a rosbag2 recording (MCAP or sqlite3) atomically, without a ROS install.

The bag is written in a hidden temporary directory next to the target and renamed into place on a
successful close, so a crash never leaves a half-written bag at its path.
"""

from __future__ import annotations

import json
import shutil
import tempfile
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from ..errors import BagError, ImageError
from ..fsutil import replace_directory
from ..images import DEFAULT_PASSTHROUGH, compressed_kind, image_to_compressed, image_to_raw, resolve_encoding
from .cdr import COMPRESSED_IMAGE_TYPE, IMAGE_TYPE, encode_compressed_cdr, encode_image_cdr
from .typestore import load_msg_definitions, make_typestore

__all__ = ["QOS_PRESETS", "STORAGES", "BagWriter"]

#: rosbag2 storage plugins a bag can be written with.
STORAGES = ("mcap", "sqlite3")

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
        if storage not in STORAGES:
            raise BagError(f"{path}: storage must be one of {STORAGES}, got {storage!r}")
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
