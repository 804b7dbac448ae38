"""Reading and writing rosbag2 recordings (MCAP or sqlite3) without a ROS install, built on rosbags.

One module per job:

- :mod:`.cdr`: the CDR layout of the two image messages, read and written directly (zero-copy pixels);
- :mod:`.typestore`: the rosbags type store with the project's message definitions;
- :mod:`.writer`: :class:`BagWriter`, atomic (a crash never leaves a half-written bag);
- :mod:`.reader`: :class:`BagReader` and its lazily decoded :class:`ImageRecord`;
- :mod:`.info`: finding bags on disk (a recording's summary is
  :func:`skillformer_core.recordings.info.bag_info`).

Every failure is a :class:`~skillformer_core.errors.BagError` naming the bag, and where it applies the
topic and the message index within that topic.
"""

from __future__ import annotations

from .cdr import (
    COMPRESSED_IMAGE_TYPE,
    IMAGE_TYPE,
    IMAGE_TYPES,
    CompressedImageMsg,
    RawImageMsg,
    encode_compressed_cdr,
    encode_image_cdr,
    header_stamp,
    parse_compressed_cdr,
    parse_image_cdr,
)
from .info import bag_duration_s, find_bags, is_bag_dir
from .reader import BagReader, ImageRecord
from .typestore import load_msg_definitions, make_typestore, project_msg_dir
from .writer import QOS_PRESETS, STORAGES, BagWriter

__all__ = [
    "IMAGE_TYPE",
    "COMPRESSED_IMAGE_TYPE",
    "IMAGE_TYPES",
    "QOS_PRESETS",
    "STORAGES",
    "RawImageMsg",
    "CompressedImageMsg",
    "encode_image_cdr",
    "encode_compressed_cdr",
    "parse_image_cdr",
    "parse_compressed_cdr",
    "header_stamp",
    "load_msg_definitions",
    "project_msg_dir",
    "make_typestore",
    "BagWriter",
    "ImageRecord",
    "BagReader",
    "is_bag_dir",
    "bag_duration_s",
    "find_bags",
]
