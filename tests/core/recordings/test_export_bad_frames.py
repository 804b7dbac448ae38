"""Export of real-world recordings: bad frames (fail / skip), folders of symbolic links, named test splits."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))
from own_task import write_recording, write_task  # noqa: E402

from skillformer_core.bag import find_bags  # noqa: E402
from skillformer_core.recordings.dataset import EpisodeData, SplitRule, read_index  # noqa: E402
from skillformer_core.errors import BagError, ConfigError, DatasetError, TaskError  # noqa: E402
from skillformer_core.recordings.export import ExportConfig, export_bag, export_bags  # noqa: E402

SMALL = dict(rgb_size=(16, 12), tactile_size=(16, 12))


@pytest.fixture(scope="module")
def lab(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("lab")
    write_task(root / "grasp_squeeze.yaml")
    write_recording(root / "bags" / "clean", "clean", ticks=30)
    write_recording(root / "bags" / "flaky", "flaky", ticks=30, bad_frames=(3, 17, 18))
    return root


def test_fail_names_every_bad_frame_and_writes_nothing(lab: Path, tmp_path: Path) -> None:
    config = ExportConfig(**SMALL)
    with pytest.raises(BagError) as info:
        export_bag(lab / "bags" / "flaky", tmp_path / "out", task=str(lab / "grasp_squeeze.yaml"), config=config)
    text = str(info.value)
    assert text.startswith(f"{lab / 'bags' / 'flaky'}: 3 bad frame(s), so the episode is not exported")
    for index in (3, 17, 18):
        assert f"/gsmini_left/image_raw message {index}: image encoding 'yuv422' is packed YUV" in text
    assert not (tmp_path / "out").exists() or not any((tmp_path / "out").iterdir())


def test_skip_keeps_the_episode_and_accounts_for_every_dropped_frame(lab: Path, tmp_path: Path) -> None:
    config = ExportConfig(on_bad_frame="skip", **SMALL)
    episode = EpisodeData.open(export_bag(lab / "bags" / "flaky", tmp_path / "out",
                                          task=str(lab / "grasp_squeeze.yaml"), config=config))
    bad = episode.meta["bad_frames"]
    assert (bad["policy"], bad["count"], bad["messages_dropped"], bad["sets_dropped"]) == ("skip", 3, 3, 0)
    assert [(f["topic"], f["index"], f["stream"], f["dropped"]) for f in bad["frames"]] == [
        ("/gsmini_left/image_raw", i, "tactile_left", "message") for i in (3, 17, 18)]
    assert all("yuv422" in f["reason"] for f in bad["frames"])
    # The synchronizer never saw them: 27 left frames, 27 sets, the other streams' partners dropped.
    stats = episode.meta["sync"]["stats"]
    assert stats["received"] == [30, 27, 30] and stats["emitted"] == episode.num_ticks == 27
    clean = EpisodeData.open(export_bag(lab / "bags" / "clean", tmp_path / "out", task=str(lab / "grasp_squeeze.yaml"),
                                        config=config))
    assert clean.num_ticks == 30 and clean.meta["bad_frames"] == {
        "policy": "skip", "count": 0, "messages_dropped": 0, "sets_dropped": 0, "frames": []}


def test_decode_threads_change_nothing_but_speed(lab: Path, tmp_path: Path) -> None:
    """Frames decoded in threads while the bag is read: the same frames, stamps and bad-frame list (in
    message order: sets dropped for an undecodable JPEG between messages refused on arrival)."""
    bag = tmp_path / "bags" / "mixed"
    write_recording(bag, "mixed", ticks=40, bad_frames=(5, 21), corrupt_jpeg=(2, 12, 30))
    config = ExportConfig(on_bad_frame="skip", **SMALL)
    task = str(lab / "grasp_squeeze.yaml")
    runs = {}
    for threads in (1, 2):
        report = export_bags([bag], tmp_path / f"out{threads}", task=task, config=config, workers=1,
                             progress=False, decode_threads=threads)
        runs[threads] = EpisodeData.open(Path(report.exported[0]["dir"]))
    one, two = runs[1], runs[2]
    bad = one.meta["bad_frames"]
    assert (bad["count"], bad["messages_dropped"], bad["sets_dropped"]) == (5, 2, 3)
    assert [(f["index"], f["dropped"]) for f in bad["frames"]] == [
        (2, "set"), (5, "message"), (12, "set"), (21, "message"), (30, "set")]
    assert two.meta["bad_frames"] == bad and two.meta["sync"] == one.meta["sync"]
    assert one.num_ticks == two.num_ticks == 40 - 5
    for name in ("rgb", "tactile_left", "tactile_right", "stamps_ns", "targets"):
        np.testing.assert_array_equal(getattr(one, name), getattr(two, name), err_msg=name)
    with pytest.raises(ConfigError, match="decode_threads must be an integer >= 1, got 0"):
        export_bags([bag], tmp_path / "out0", task=task, config=config, progress=False, decode_threads=0)


def test_resume_under_fail_reexports_an_episode_that_skipped_frames(lab: Path, tmp_path: Path) -> None:
    task = str(lab / "grasp_squeeze.yaml")
    skipped = export_bags([lab / "bags"], tmp_path / "out", task=task, workers=1, progress=False,
                          config=ExportConfig(on_bad_frame="skip", **SMALL))
    assert [r["episode"] for r in skipped.exported] == ["clean", "flaky"]
    assert [len(r["bad_frames"]) for r in skipped.exported] == [0, 3]
    again = export_bags([lab / "bags"], tmp_path / "out", task=task, workers=1, progress=False,
                        config=ExportConfig(on_bad_frame="skip", **SMALL))
    assert again.skipped == ["clean", "flaky"] and again.exported == []
    with pytest.raises(DatasetError, match=r"1 of 2 bags failed to export: .*flaky: 3 bad frame\(s\)"):
        export_bags([lab / "bags"], tmp_path / "out", task=task, workers=1, progress=False, config=ExportConfig(**SMALL))


def test_a_folder_of_symbolic_links_and_a_named_test_split(lab: Path, tmp_path: Path) -> None:
    picked = tmp_path / "picked"
    picked.mkdir()
    (picked / "a").symlink_to(lab / "bags" / "clean")
    (picked / "b").symlink_to(lab / "bags" / "flaky")
    (picked / "again").symlink_to(lab / "bags")  # the same bags once more, through a folder link
    (picked / "loop").symlink_to(picked)  # and a cycle
    # Each real bag once (the first path that reaches it), the cycle walked once.
    assert find_bags([picked]) == [picked / "a", picked / "again" / "flaky"]
    out = tmp_path / "out"
    report = export_bags([picked], out, task=str(lab / "grasp_squeeze.yaml"), workers=1, progress=False,
                         config=ExportConfig(on_bad_frame="skip", **SMALL), split=SplitRule(test_episodes=("fla*",)))
    assert [r["episode"] for r in report.exported] == ["clean", "flaky"]
    index = read_index(out)
    assert {e["episode"]: e["split"] for e in index["episodes"]} == {"clean": "train", "flaky": "test"}
    with pytest.raises(DatasetError, match=r"test episode name\(s\) \['day3'\] match no episode"):
        export_bags([picked], out, task=str(lab / "grasp_squeeze.yaml"), workers=1, progress=False,
                    config=ExportConfig(on_bad_frame="skip", **SMALL), split=SplitRule(test_episodes=("day3",)))
    assert json.loads((out / "index.json").read_text()) == index  # the refused call changed nothing


def test_an_own_task_needs_its_yaml(lab: Path, tmp_path: Path) -> None:
    with pytest.raises(TaskError, match=r"annotation names task 'grasp_squeeze', which is not a built-in task .*--task "
                                        r"path/to/grasp_squeeze\.yaml"):
        export_bag(lab / "bags" / "clean", tmp_path / "out", config=ExportConfig(**SMALL))
    with pytest.raises(ConfigError, match="on_bad_frame must be one of fail, skip, got 'drop'"):
        ExportConfig(on_bad_frame="drop")
