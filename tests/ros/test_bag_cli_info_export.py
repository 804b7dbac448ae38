"""``skillformer-bag info`` and ``skillformer-bag export`` through the dispatcher's main()."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from skillformer_core.recordings.dataset import open_dataset, read_index
from skillformer_core.recordings.pattern_bags import PatternBagSpec, write_pattern_bag
from skillformer_ros.bag_cli import main
from skillformer_ros.cli.export_cmd import parse_size

SMALL = dict(duration_s=1.2, rgb_size=(160, 120), tactile_size=(80, 60))


@pytest.fixture(scope="module")
def bags(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("cli") / "bags"
    write_pattern_bag(root / "lamp_a", PatternBagSpec("lamp_a", **SMALL))
    write_pattern_bag(root / "nested" / "lamp_b", PatternBagSpec("lamp_b", rgb_compressed="jpeg", storage="sqlite3",
                                                                  **SMALL))
    return root


def test_info_text(bags: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["info", str(bags / "lamp_a")]) == 0
    out = capsys.readouterr().out
    assert "storage:   mcap" in out
    assert "/camera/camera/color/image_raw  sensor_msgs/msg/Image" in out
    assert "/gsmini_left/image_raw" in out and "30.00" in out
    assert "annotation: task lamp_replacement, episode lamp_a, 5 skills" in out
    assert "twist bulb" in out and "success" in out


def test_info_json(bags: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["info", str(bags / "nested" / "lamp_b"), "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["storage"] == "sqlite3"
    rows = {r["name"]: r for r in info["topics"]}
    assert rows["/camera/camera/color/image_raw/compressed"]["count"] == 36
    assert rows["/camera/camera/color/image_raw/compressed"]["type"] == "sensor_msgs/msg/CompressedImage"
    assert info["annotation"]["episode"] == "lamp_b"


def test_info_missing_bag(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["info", str(tmp_path / "none")]) == 2
    assert f"skillformer-bag info: error: Bag {tmp_path / 'none'} does not exist" in capsys.readouterr().err


def test_export_then_resume(bags: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "data"
    argv = ["export", str(bags), "--out", str(out), "--workers", "1", "--rgb-size", "32x24",
            "--tactile-size", "16x12", "--test-fraction", "0.5", "--slop-ms", "35", "--no-progress"]
    assert main(argv) == 0
    assert "exported 2 episode(s)" in capsys.readouterr().err
    episodes = open_dataset(out)
    assert [e.episode for e in episodes] == ["lamp_a", "lamp_b"]
    assert episodes[0].rgb.shape[1:] == (24, 32, 3) and episodes[1].tactile_left.shape[1:] == (12, 16, 3)
    assert all(e.meta["sync"]["config"]["max_interval_ns"] == 35_000_000 for e in episodes)
    assert all(float(e.meta["sync"]["spread"]["max_ms"]) <= 35.0 for e in episodes)
    assert read_index(out)["test_fraction"] == 0.5

    assert main(argv + ["--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["exported"] == 0 and report["skipped"] == 2
    # The decode threads change only the speed: the same episodes, so the same frames.
    again = tmp_path / "again"
    assert main([*argv[:3], str(again), *argv[4:], "--decode-threads", "1"]) == 0
    for a, b in zip(open_dataset(out), open_dataset(again)):
        np.testing.assert_array_equal(a.rgb, b.rgb)
        np.testing.assert_array_equal(a.tactile_right, b.tactile_right)
    assert main([*argv[:3], str(tmp_path / "none"), *argv[4:], "--decode-threads", "0"]) == 2
    assert "decode_threads must be an integer >= 1, got 0" in capsys.readouterr().err


def test_export_json_report(bags: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["export", str(bags / "lamp_a"), "--out", str(tmp_path / "d"), "--workers", "1", "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["exported"] == 1 and report["ticks"] > 20 and report["recording_s"] > 1.0
    (episode,) = open_dataset(tmp_path / "d")
    assert episode.rgb.shape[1:] == (48, 64, 3)  # default export size
    assert np.all(np.diff(episode.tick_stamps_ns) > 0)


@pytest.mark.parametrize(
    "extra, message",
    [
        (["--rgb-topic", "/other/image"], "topic /other/image not found"),
        (["--slop-ms", "0"], "no synchronized sets"),
        (["--queue-size", "0"], "queue_size must be an integer >= 1"),
        (["--test-fraction", "3"], "test_fraction must be in"),
    ],
)
def test_export_errors_exit_2(bags: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str],
                              extra: list[str], message: str) -> None:
    argv = ["export", str(bags / "lamp_a"), "--out", str(tmp_path / "d"), "--workers", "1", "--no-progress"]
    assert main(argv + extra) == 2
    err = capsys.readouterr().err
    assert err.startswith("skillformer-bag export: error:") and message in err


def test_bad_size_is_a_usage_error(bags: Path, tmp_path: Path) -> None:
    with pytest.raises(SystemExit) as exc:
        main(["export", str(bags), "--out", str(tmp_path / "d"), "--rgb-size", "64-48"])
    assert exc.value.code == 2
    assert parse_size("640X480") == (640, 480)


def test_info_checks_annotations_against_the_task(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    # Issue 15: an unknown skill, a wrong progress type and end < start all passed `info` with exit 0.
    bag = tmp_path / "lamp_bad"
    write_pattern_bag(bag, PatternBagSpec("lamp_bad", **SMALL))
    annotation = json.loads((bag / "annotations.json").read_text())
    annotation["skills"][0]["skill"] = "reach moon"
    annotation["skills"][1]["progress_type"] = "discrete"
    annotation["skills"][2]["end_ns"] = annotation["skills"][2]["start_ns"] - 1
    (bag / "annotations.json").write_text(json.dumps(annotation))
    assert main(["info", str(bag)]) == 2
    captured = capsys.readouterr()
    assert "annotation: invalid (3 problem(s)):" in captured.out
    assert "skills[0] ('reach moon'): unknown skill; task 'lamp_replacement' has" in captured.out
    assert "skills[1] ('grasp bulb'): progress_type 'discrete' but the task says 'continuous'" in captured.out
    assert "skills[2] ('reach lamp socket'): end_ns" in captured.out
    assert "skillformer-bag info: error: invalid annotation in 1 of 1 recording(s)" in captured.err
    assert main(["info", str(bag), "--json"]) == 2
    info = json.loads(capsys.readouterr().out)
    assert info["annotation"]["valid"] is False and len(info["annotation"]["problems"]) == 3


def test_info_flags_intervals_outside_the_recording(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    # An annotation on another clock (here: shifted by 10 s) passes every skill-graph check but would give
    # targets from ticks the recording does not have.
    bag = tmp_path / "lamp_shifted"
    write_pattern_bag(bag, PatternBagSpec("lamp_shifted", **SMALL))
    assert main(["info", str(bag), "--json"]) == 0  # as written: inside
    info = json.loads(capsys.readouterr().out)
    first = min(t["stamp_range_ns"][0] for t in info["topics"] if t.get("stamp_range_ns"))
    annotation = json.loads((bag / "annotations.json").read_text())
    last = annotation["skills"][-1]
    last["start_ns"], last["end_ns"] = last["start_ns"] + 10_000_000_000, last["end_ns"] + 10_000_000_000
    annotation["skills"][0]["start_ns"] = first - 100_000_000  # 0.1 s before: within the tolerance
    (bag / "annotations.json").write_text(json.dumps(annotation))
    assert main(["info", str(bag)]) == 2
    out = capsys.readouterr().out
    assert "annotation: invalid (1 problem(s)):" in out
    assert f"skills[{len(annotation['skills']) - 1}] ('{last['skill']}'):" in out
    assert "s after the last image stamp" in out and "another clock than the sensor stamps" in out


def test_info_on_a_folder_with_a_task_yaml(bags: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["info", str(bags), "--task", "lamp_replacement", "--json"]) == 0
    infos = json.loads(capsys.readouterr().out)
    assert [i["annotation"]["episode"] for i in infos] == ["lamp_a", "lamp_b"]
    assert all(i["annotation"]["valid"] and i["annotation"]["checked_against"] == "lamp_replacement" for i in infos)
    assert main(["info", str(bags / "lamp_a"), "--task", "bottle_capping"]) == 2
    assert "annotation is for task 'lamp_replacement', expected 'bottle_capping'" in capsys.readouterr().out


def test_export_named_test_episodes_and_keeps_them(bags: Path, tmp_path: Path, capsys) -> None:
    out = tmp_path / "data"
    base = ["export", str(bags), "--out", str(out), "--workers", "1", "--no-progress", "--rgb-size", "16x12",
            "--tactile-size", "16x12"]
    assert main(base + ["--test-episodes", "lamp_b", "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert (summary["split"]["train"], summary["split"]["test"]) == (1, 1)
    assert {e["episode"]: e["split"] for e in read_index(out)["episodes"]} == {"lamp_a": "train", "lamp_b": "test"}
    assert main(base) == 0  # no split option: the root's named split stays
    err = capsys.readouterr().err
    assert "split: 1 train, 1 test episode(s) by the test episodes named: lamp_b" in err
    split_file = tmp_path / "held_out.txt"
    split_file.write_text("lamp_a\n")
    assert main(base + ["--split-file", str(split_file)]) == 0
    capsys.readouterr()
    assert {e["episode"]: e["split"] for e in read_index(out)["episodes"]} == {"lamp_a": "test", "lamp_b": "train"}
    assert main(base + ["--test-fraction", "0.0"]) == 0
    assert "note: the 'test' split is empty; choose the held-out episodes with --test-episodes" in capsys.readouterr().err
    assert main(base + ["--test-episodes", "lamp_z"]) == 2
    assert "test episode name(s) ['lamp_z'] match no episode" in capsys.readouterr().err
    assert main(base + ["--test-episodes", "lamp_a", "--test-fraction", "0.5"]) == 2
    assert "--test-fraction and --test-episodes exclude each other" in capsys.readouterr().err
