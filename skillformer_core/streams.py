"""The three sensor streams of a UMI-Tac recording, named and ordered as every part of the project uses them.

The wrist camera and the two GelSight sensors: a synchronized set, an exported episode's image arrays, a
model's window tokens and a SyncedObservation's members are all in this order.
"""

from __future__ import annotations

__all__ = ["STREAMS", "RGB", "TACTILE_LEFT", "TACTILE_RIGHT", "TACTILE_STREAMS", "DEFAULT_RGB_TOPIC",
           "DEFAULT_TACTILE_LEFT_TOPIC", "DEFAULT_TACTILE_RIGHT_TOPIC"]

STREAMS = ("rgb", "tactile_left", "tactile_right")
RGB, TACTILE_LEFT, TACTILE_RIGHT = STREAMS
TACTILE_STREAMS = (TACTILE_LEFT, TACTILE_RIGHT)

#: The UMI-Tac drivers' topics (RealSense D455 color, the two GelSight Minis): the nodes' and the bag
#: tools' defaults.
DEFAULT_RGB_TOPIC = "/camera/camera/color/image_raw"
DEFAULT_TACTILE_LEFT_TOPIC = "/gsmini_left/image_raw"
DEFAULT_TACTILE_RIGHT_TOPIC = "/gsmini_right/image_raw"
