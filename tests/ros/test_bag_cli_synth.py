"""``skillformer-bag synth`` through the dispatcher's main(), and the shipped sample bags under bags/."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import pytest

from skillformer_core.bag import BagReader
from skillformer_core.synth import SynthOptions
from skillformer_ros.bag_cli import build_parser, main
from skillformer_ros.cli.synth_cmd import options_from_args

REPO = Path(__file__).resolve().parents[2]
TINY = ["--rgb-size", "64x48", "--tactile-size", "64x48", "--workers", "1", "--no-progress"]


def _args(argv: list[str]) -> argparse.Namespace:
    return build_parser().parse_args(["synth", "--task", "all", "--out", "x", *argv])


def test_sample_preset_with_explicit_overrides(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["synth", "--task", "bottle_capping", "--episodes", "1", "--seed", "3", "--out", str(tmp_path),
                 "--sample", *TINY]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["bags"] == 1 and summary["size_mb"] > 0
    bag = tmp_path / "bottle_capping_0000"
    with BagReader(bag) as reader:
        assert reader.topics == {
            "/camera/camera/color/image_raw/compressed": "sensor_msgs/msg/CompressedImage",
            "/gsmini_left/image_raw/compressed": "sensor_msgs/msg/CompressedImage",
            "/gsmini_right/image_raw/compressed": "sensor_msgs/msg/CompressedImage",
        }
        first = next(reader.images(["/camera/camera/color/image_raw/compressed"]))
        assert first.decode().shape == (48, 64, 3)  # the explicit size beat the preset's
    options = json.loads((bag / "synth.json").read_text())["options"]
    assert options["motion_time_scale"] == SynthOptions.sample().motion_time_scale


def test_raw_topics_all_tasks_sqlite(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["synth", "--task", "all", "--episodes", "1", "--seed", "1", "--out", str(tmp_path),
                 "--storage", "sqlite3", "--tactile-encoding", "rgb8", "--rgb-rate", "15", *TINY]) == 0
    assert json.loads(capsys.readouterr().out)["bags"] == 3
    names = sorted(p.name for p in tmp_path.iterdir())
    assert names == ["blind_cube_search_0000", "bottle_capping_0000", "lamp_replacement_0000"]
    with BagReader(tmp_path / "lamp_replacement_0000") as reader:
        assert reader.storage == "sqlite3"
        rec = next(reader.images(["/gsmini_left/image_raw"]))
        assert rec.message().encoding == "rgb8"
        stamps = [r.stamp_ns for r in reader.images(["/camera/camera/color/image_raw"])]
    assert 1e9 * (len(stamps) - 1) / (stamps[-1] - stamps[0]) == pytest.approx(15.0, rel=0.01)


def test_presets_and_overrides() -> None:
    paper = options_from_args(_args(["--paper-scale"]))
    assert paper.compressed_rgb and paper.compressed_tactile and paper.rgb_size == (640, 480)
    raw_tactile = options_from_args(_args(["--paper-scale", "--jpeg-quality", "80", "--tactile-rate", "24"]))
    assert raw_tactile.jpeg_quality == 80 and raw_tactile.tactile_rate_hz == 24.0
    assert options_from_args(_args([])) == SynthOptions()
    assert options_from_args(_args(["--compressed-rgb", "--rgb-topic", "/cam/image"])).topic("rgb") == "/cam/image/compressed"
    with pytest.raises(SystemExit):
        _args(["--sample", "--paper-scale"])


def test_errors_are_one_line_with_status_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["synth", "--task", "all", "--paper-scale", "--episodes", "2", "--out", str(tmp_path)]) == 2
    assert "--paper-scale sets the episode counts" in capsys.readouterr().err
    assert main(["synth", "--task", "lamp_replacement", "--out", str(tmp_path), "--rgb-size", "640by480"]) == 2
    assert "rgb_size" in capsys.readouterr().err
    assert not any(tmp_path.iterdir())


def test_shipped_sample_bags_match_make_bags(tmp_path: Path) -> None:
    """bags/ holds exactly what ``make bags`` generates (regenerating one episode gives the same bytes)."""
    shipped = REPO / "bags"
    names = sorted(p.name for p in shipped.iterdir() if p.is_dir())
    assert names == ["blind_cube_search_0000", "bottle_capping_0000", "lamp_replacement_0000"]
    assert main(["synth", "--task", "lamp_replacement", "--episodes", "1", "--seed", "7", "--out", str(tmp_path),
                 "--sample", "--workers", "1", "--no-progress"]) == 0

    def messages(bag: Path) -> list[tuple[str, int, bytes]]:
        with BagReader(bag) as reader:
            return [(topic, log, bytes(data)) for topic, _, log, data in reader.messages()]

    fresh, ship = tmp_path / "lamp_replacement_0000", shipped / "lamp_replacement_0000"
    assert messages(fresh) == messages(ship)
    assert (fresh / "annotations.json").read_bytes() == (ship / "annotations.json").read_bytes()
