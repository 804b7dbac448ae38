"""Reading a rosbag2 recording (MCAP or sqlite3) without a ROS install.

:class:`BagReader` iterates image messages in log-time order as light :class:`ImageRecord` objects whose
pixels are decoded only on demand. Every failure is a :class:`~skillformer_core.errors.BagError` naming
the bag, and where it applies the topic and the message index within that topic.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterator, Sequence

import numpy as np

from ..errors import BagError, ImageError
from ..images import DEFAULT_PASSTHROUGH
from .cdr import (
    IMAGE_TYPE,
    IMAGE_TYPES,
    CompressedImageMsg,
    RawImageMsg,
    header_stamp,
    parse_compressed_cdr,
    parse_image_cdr,
)

__all__ = ["ImageRecord", "BagReader"]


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
    #: The parsed message, once :meth:`message` has parsed it (the export checks a record on arrival and
    #: decodes it later: one parse serves both).
    _parsed: RawImageMsg | CompressedImageMsg | None = field(default=None, repr=False, compare=False)

    @property
    def where(self) -> str:
        return f"{self.bag}: topic {self.topic} message {self.index}"

    def message(self) -> RawImageMsg | CompressedImageMsg:
        """The parsed fields (pixels not copied); :class:`BagError` if the CDR is malformed."""
        if self._parsed is not None:
            return self._parsed
        try:
            if self.msgtype == IMAGE_TYPE:
                parsed = parse_image_cdr(self.data)
            else:
                parsed = parse_compressed_cdr(self.data)
        except ValueError as exc:
            raise BagError(f"{self.where}: {exc}") from None
        object.__setattr__(self, "_parsed", parsed)  # frozen: a cache, not a change of the record
        return parsed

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
            if known[topic] not in IMAGE_TYPES:
                raise BagError(
                    f"Bag {self.path}: topic {topic} has type {known[topic]}, expected one of {list(IMAGE_TYPES)}"
                )
            result[topic] = known[topic]
        return result

    # -- iteration ---------------------------------------------------------------------------------
    @property
    def connections(self) -> list[Any]:
        """The storage's connections (rosbags ``Connection`` records: topic, msgtype, msgcount, ext)."""
        return list(self._require().connections)

    @property
    def start_ns(self) -> int:
        """Log time of the first message (any topic); 0 for an empty bag."""
        reader = self._require()
        return int(reader.start_time) if reader.message_count else 0

    @property
    def end_ns(self) -> int:
        """Log time of the last message (any topic), inclusive; 0 for an empty bag."""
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
                stamp = header_stamp(data, f"{bag}: topic {topic} message {i}")
            except BagError as exc:
                if on_bad is None:
                    raise
                on_bad(topic, i, str(exc).split(f"message {i}: ", 1)[-1])
                continue
            yield ImageRecord(bag, topic, i, msgtype, stamp, log_time_ns, data)
