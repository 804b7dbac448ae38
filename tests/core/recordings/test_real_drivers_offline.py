"""Recordings in exactly the drivers' form (tests/driver_forms.py): GelSight's own ROS 2 example
(/gsmini_rawimg_<i>, passthrough BGR, stamps never set, 20 Hz) beside a realsense-ros camera at 15 Hz.

info names the zero stamps; export synchronizes the GelSight streams on log (receipt) time, decodes the
passthrough frames as BGR, and resamples to a model's 25 Hz when asked; with stamp source header it fails
naming the zero stamps, not the slop.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
import pytest

from skillformer_core.recordings.info import bag_info
from skillformer_core.recordings.dataset import EpisodeData
from skillformer_core.errors import DatasetError
from skillformer_core.recordings.export import ExportConfig, export_bag
from skillformer_core.images import resize
from skillformer_core.recordings.pattern_bags import pattern_frame

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))
from driver_forms import GS_TOPICS, RGB_TOPIC, write_driver_bag  # noqa: E402

GS = dict(tactile_left_topic=GS_TOPICS[0], tactile_right_topic=GS_TOPICS[1])
SIZE = (32, 24)


@pytest.fixture(scope="module")
def gs_bag(tmp_path_factory):
    return write_driver_bag(tmp_path_factory.mktemp("drivers") / "ep_gs")


def test_info_names_zero_stamps_not_out_of_order(gs_bag) -> None:
    from skillformer_ros.cli.info_cmd import format_info

    info = bag_info(gs_bag.path)
    rows = {t["name"]: t for t in info["topics"]}
    for topic in GS_TOPICS:
        assert rows[topic]["stamps"] == "zero stamps (all of 60 are 0)"
        assert rows[topic]["stamp_fault"] == "zero stamps" and rows[topic]["stamp_rate_hz"] is None
        assert rows[topic]["rate_hz"] == pytest.approx(20.0, rel=1e-3)  # the log (receipt) rate
    assert rows[RGB_TOPIC]["stamps"] == "ok" and rows[RGB_TOPIC]["stamp_rate_hz"] == pytest.approx(15.0, rel=1e-3)
    text = format_info(info)
    assert "out of order" not in text
    assert text.count("zero stamps (all of 60 are 0): synchronized by log time (stamp source auto)") == 2


def test_export_syncs_on_log_time_and_decodes_passthrough_as_bgr(gs_bag, tmp_path: Path) -> None:
    config = ExportConfig(rgb_size=SIZE, tactile_size=SIZE, **GS)
    episode = EpisodeData.open(export_bag(gs_bag.path, tmp_path / "out", config=config))
    sync = episode.meta["sync"]
    assert sync["stamps"] == {"rgb": "header", "tactile_left": "receipt", "tactile_right": "receipt"}
    assert sync["stamp_faults"] == {"tactile_left": "zero stamps", "tactile_right": "zero stamps"}
    # One set per camera frame (the slowest stream), all but the ends: 15 Hz over 3 s.
    assert 42 <= episode.num_ticks <= 45 and episode.meta["tick_rate_hz"] == pytest.approx(15.0, rel=0.02)
    stamps = np.asarray(episode.stamps_ns)
    logs = {log: index for index, _stamp, log in gs_bag.frames[1]}
    for t in (0, episode.num_ticks // 2, episode.num_ticks - 1):
        index = logs[int(stamps[t, 1])]  # the member stamp is the log time of that GelSight frame
        expected = resize(pattern_frame(1, index, (80, 60)), SIZE)
        assert np.array_equal(np.asarray(episode.tactile_left[t]), expected)  # BGR passthrough -> RGB exactly


def test_export_resampled_to_a_25hz_model(gs_bag, tmp_path: Path) -> None:
    config = ExportConfig(rgb_size=SIZE, tactile_size=SIZE, tick_rate_hz=25.0, **GS)
    episode = EpisodeData.open(export_bag(gs_bag.path, tmp_path / "out", config=config))
    resampled = episode.meta["sync"]["resampled"]
    assert resampled["state"] == "resampling" and resampled["input_rate_hz"] == pytest.approx(15.0, rel=0.01)
    # The first 8 sets measure the rate (one tick each); then 5 ticks per 3 sets.
    sets = resampled["sets"]
    assert resampled["ticks"] == episode.num_ticks == pytest.approx(8 + (sets - 8) * 25 / 15, abs=2)
    ticks = np.asarray(episode.tick_stamps_ns)
    assert np.all(np.diff(ticks) > 0)  # held ticks are 1 ns apart, never equal
    held = np.flatnonzero(np.diff(ticks) == 1)
    assert len(held) == resampled["repeated"] > 0
    assert np.array_equal(np.asarray(episode.rgb[held[0]]), np.asarray(episode.rgb[held[0] + 1]))


def test_header_stamp_source_fails_naming_the_zero_stamps(gs_bag, tmp_path: Path) -> None:
    config = ExportConfig(rgb_size=SIZE, tactile_size=SIZE, tactile_stamp_source="header", **GS)
    with pytest.raises(DatasetError) as info:
        export_bag(gs_bag.path, tmp_path / "out", config=config)
    text = str(info.value)
    assert f"{GS_TOPICS[0]} has zero stamps (all of 60 are 0) and its stamp source is 'header'" in text
    assert "slop" not in text


def test_export_and_eval_flags_read_the_driver_presets() -> None:
    from skillformer_ros.cli.inputs import add_input_options, input_options

    parser = argparse.ArgumentParser()
    add_input_options(parser)
    root = Path(__file__).resolve().parents[3]
    args = parser.parse_args(["--drivers", str(root / "config/drivers/realsense_ros.yaml"),
                              str(root / "config/drivers/gsrobotics.yaml"), "--rgb-stamp-source", "header"])
    assert input_options(args) == {
        "rgb_topic": RGB_TOPIC, "tactile_left_topic": GS_TOPICS[0], "tactile_right_topic": GS_TOPICS[1],
        "rgb_stamp_source": "header", "tactile_stamp_source": "receipt",
        "rgb_passthrough_encoding": "rgb8", "tactile_passthrough_encoding": "bgr8"}
