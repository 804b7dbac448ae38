"""Reading and writing rosbag2 recordings (MCAP or sqlite3) without a ROS install, built on rosbags.

One module per job:

- :mod:`.cdr`: the CDR layout of the two image messages, read and written directly (zero-copy pixels);
- :mod:`.typestore`: the rosbags type store with the project's message definitions;
- :mod:`.writer`: :class:`BagWriter`, atomic (a crash never leaves a half-written bag);
- :mod:`.reader`: :class:`BagReader` and its lazily decoded :class:`ImageRecord`;
- :mod:`.info`: finding bags on disk (a recording's summary is
  :func:`skillformer_core.recordings.info.bag_info`).

Every failure is a :class:`~skillformer_core.errors.BagError` naming the bag, and where it applies the
topic and the message index within that topic. The exceptions are the bare :mod:`.cdr` functions: its
parsers raise ValueError and the ``to_rgb`` of a parsed message ImageError, which
:class:`~.reader.ImageRecord` turns into BagError.
"""

from __future__ import annotations

# The package exports exactly what each module exports (its ``__all__``).
from . import cdr, info, reader, typestore, writer
from .cdr import *
from .info import *
from .reader import *
from .typestore import *
from .writer import *

__all__ = [*cdr.__all__, *typestore.__all__, *writer.__all__, *reader.__all__, *info.__all__]
