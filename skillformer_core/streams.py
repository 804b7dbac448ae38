"""The three sensor streams of a UMI-Tac recording, named and ordered as every part of the project uses them.

The wrist camera and the two GelSight sensors: a synchronized set, an exported episode's image arrays, a
model's window tokens and a SyncedObservation's members are all in this order.
"""

from __future__ import annotations

__all__ = ["STREAMS", "RGB", "TACTILE_LEFT", "TACTILE_RIGHT", "TACTILE_STREAMS"]

STREAMS = ("rgb", "tactile_left", "tactile_right")
RGB, TACTILE_LEFT, TACTILE_RIGHT = STREAMS
TACTILE_STREAMS = (TACTILE_LEFT, TACTILE_RIGHT)
