"""The sensor-input options ``export`` and ``eval`` share with the nodes: topics, stamp sources, encodings.

``--drivers config/drivers/gsrobotics.yaml`` reads a driver preset (the file the nodes take as a second
``--params-file``); the single flags override it. Defaults are the nodes' defaults, so a recording is
turned into the sets the live nodes would have formed from the same drivers.
"""

from __future__ import annotations

import argparse
from typing import Any

from skillformer_core.images import RAW_ENCODINGS
from skillformer_core.live.node_config import (
    DEFAULT_RGB_TOPIC,
    DEFAULT_TACTILE_LEFT_TOPIC,
    DEFAULT_TACTILE_RIGHT_TOPIC,
    load_driver_preset,
)
from skillformer_core.sync.stamps import STAMP_SOURCES

__all__ = ["add_input_options", "input_options"]

#: flag dest -> (ExportConfig field, the nodes' default)
_OPTIONS = {
    "rgb_topic": DEFAULT_RGB_TOPIC,
    "tactile_left_topic": DEFAULT_TACTILE_LEFT_TOPIC,
    "tactile_right_topic": DEFAULT_TACTILE_RIGHT_TOPIC,
    "rgb_stamp_source": "auto",
    "tactile_stamp_source": "auto",
    "rgb_passthrough_encoding": "bgr8",
    "tactile_passthrough_encoding": "bgr8",
}


def add_input_options(p: argparse.ArgumentParser) -> None:
    """``--drivers`` and the per-stream topic / stamp / encoding flags (defaults: the preset's, else the nodes')."""
    g = p.add_argument_group("sensor inputs (as the nodes' parameters of the same names)")
    g.add_argument("--drivers", nargs="+", action="extend", default=[], metavar="PRESET",
                   help="driver presets, e.g. config/drivers/realsense_ros.yaml config/drivers/gsrobotics.yaml "
                        "(topics, stamp sources, encodings; later ones win)")
    g.add_argument("--rgb-topic", default=None,
                   help=f"camera topic (default {DEFAULT_RGB_TOPIC}); '<topic>/compressed' is used when only "
                        "that was recorded")
    g.add_argument("--tactile-left-topic", default=None, help=f"default {DEFAULT_TACTILE_LEFT_TOPIC}")
    g.add_argument("--tactile-right-topic", default=None, help=f"default {DEFAULT_TACTILE_RIGHT_TOPIC}")
    for stream in ("rgb", "tactile"):
        g.add_argument(f"--{stream}-stamp-source", choices=STAMP_SOURCES, default=None,
                       help="header, receipt (the bag's log time) or auto (default: header, log time for a "
                            "stream whose stamps are zero or frozen)")
        g.add_argument(f"--{stream}-passthrough-encoding", choices=sorted(RAW_ENCODINGS), default=None,
                       help="channel order of 'passthrough' / '8UC3' images (default bgr8, as cv_bridge)")


def input_options(args: argparse.Namespace) -> dict[str, Any]:
    """ExportConfig keyword arguments: the nodes' defaults, then the preset's values, then the flags;
    ConfigError for a driver preset that cannot be read or is invalid."""
    values: dict[str, Any] = dict(_OPTIONS)
    for path in getattr(args, "drivers", None) or ():
        preset = load_driver_preset(path)
        values.update({k: v for k, v in preset.items() if k in _OPTIONS})
    for name in _OPTIONS:
        flag = getattr(args, name, None)
        if flag is not None:
            values[name] = flag
    return values
