"""The three sensor streams of a UMI-Tac recording, named and ordered as every part of the project uses them.

The wrist camera and the two GelSight sensors: a synchronized set, an exported episode's image arrays, a
model's window tokens and a SyncedObservation's members are all in this order. A setting given once for
the camera and once for both tactile sensors becomes one value per stream by :func:`per_stream`.
"""

from __future__ import annotations

from typing import TypeVar

__all__ = ["STREAMS", "RGB", "TACTILE_LEFT", "TACTILE_RIGHT", "TACTILE_STREAMS", "DEFAULT_RGB_TOPIC",
           "DEFAULT_TACTILE_LEFT_TOPIC", "DEFAULT_TACTILE_RIGHT_TOPIC", "per_stream", "PerStreamSettings"]

_T = TypeVar("_T")

STREAMS = ("rgb", "tactile_left", "tactile_right")
RGB, TACTILE_LEFT, TACTILE_RIGHT = STREAMS
TACTILE_STREAMS = (TACTILE_LEFT, TACTILE_RIGHT)

#: The UMI-Tac drivers' topics (RealSense D455 color, the two GelSight Minis): the nodes' and the bag
#: tools' defaults.
DEFAULT_RGB_TOPIC = "/camera/camera/color/image_raw"
DEFAULT_TACTILE_LEFT_TOPIC = "/gsmini_left/image_raw"
DEFAULT_TACTILE_RIGHT_TOPIC = "/gsmini_right/image_raw"


def per_stream(rgb: _T, tactile: _T) -> tuple[_T, _T, _T]:
    """One value per stream, in :data:`STREAMS` order: the camera's, then the tactile one for both sensors."""
    return (rgb, tactile, tactile)


class PerStreamSettings:
    """The per-stream view of a config's ``rgb_*`` / ``tactile_*`` stamp source and passthrough encoding.

    Mixed into the dataclasses that have the fields ``rgb_stamp_source``, ``tactile_stamp_source``,
    ``rgb_passthrough_encoding`` and ``tactile_passthrough_encoding`` (the live nodes' and the exporter's).
    """

    # Fields of the dataclass this is mixed into (annotations only: not fields of their own).
    rgb_stamp_source: str
    tactile_stamp_source: str
    rgb_passthrough_encoding: str
    tactile_passthrough_encoding: str

    @property
    def stamp_sources(self) -> tuple[str, str, str]:
        """Stamp source of the (rgb, left, right) streams."""
        return per_stream(self.rgb_stamp_source, self.tactile_stamp_source)

    @property
    def passthrough_encodings(self) -> tuple[str, str, str]:
        """Declared channel order of passthrough images of the (rgb, left, right) streams."""
        return per_stream(self.rgb_passthrough_encoding, self.tactile_passthrough_encoding)
