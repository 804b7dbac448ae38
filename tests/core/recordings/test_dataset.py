"""Episode format: atomic writing, memory-mapped reading, and validation naming file and mismatch."""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import pytest

from skillformer_core.recordings import dataset
from skillformer_core.recordings.dataset import (
    EpisodeData,
    check_episode_id,
    open_dataset,
    read_index,
    scan_episodes,
    split_of,
    write_episode,
    write_index,
)
from skillformer_core.errors import DatasetError

SKILLS = ["reach", "grasp", "lift"]


def episode_content(episode: str = "ep_000", t: int = 6) -> tuple[dict, dict]:
    rng = np.random.default_rng(0)
    stamps = (np.arange(t, dtype=np.int64)[:, None] * 40_000_000 + np.array([0, 3_000_000, 5_000_000]))
    meta = {
        "task": "demo", "episode": episode, "source_bag": f"/bags/{episode}", "skill_names": SKILLS,
        "num_ticks": t, "tick_rate_hz": 25.0, "rgb_size": [8, 6], "tactile_size": [4, 3], "ramp_frames": 5,
        "annotation": {"format": "skillformer.annotations"}, "sync": {"stats": {}},
    }
    arrays = {
        "rgb": rng.integers(0, 255, (t, 6, 8, 3), dtype=np.uint8),
        "tactile_left": rng.integers(0, 255, (t, 3, 4, 3), dtype=np.uint8),
        "tactile_right": rng.integers(0, 255, (t, 3, 4, 3), dtype=np.uint8),
        "stamps_ns": stamps,
        "tick_stamps_ns": stamps.max(axis=1),
        "targets": rng.random((t, 3), dtype=np.float32),
        "active": np.array([0, 0, 1, 1, -1, 2][:t], dtype=np.int64),
    }
    return meta, arrays


def test_round_trip_is_exact_and_memory_mapped(tmp_path: Path) -> None:
    meta, arrays = episode_content()
    path = write_episode(tmp_path, meta, arrays)
    assert path == tmp_path / "ep_000"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ep_000"]
    data = EpisodeData.open(path)
    for name, value in arrays.items():
        np.testing.assert_array_equal(getattr(data, name), value)
        assert isinstance(getattr(data, name), np.memmap) == (name in ("rgb", "tactile_left", "tactile_right"))
    assert data.episode == "ep_000" and data.skill_names == tuple(SKILLS) and len(data) == 6
    on_disk = json.loads((path / "episode.json").read_text())
    assert on_disk["format"] == "skillformer.episode" and on_disk["version"] == 1


def test_write_validates_before_touching_disk(tmp_path: Path) -> None:
    meta, arrays = episode_content()
    arrays["targets"] = arrays["targets"].astype(np.float64)
    with pytest.raises(DatasetError, match="targets.npy: dtype float64, expected float32"):
        write_episode(tmp_path, meta, arrays)
    assert list(tmp_path.iterdir()) == []


def test_failure_while_writing_leaves_nothing(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    meta, arrays = episode_content()
    real_save = np.save
    calls = []

    def failing_save(file, arr, **kwargs):
        calls.append(file)
        if len(calls) == 4:
            raise KeyboardInterrupt  # Ctrl-C half way through the arrays
        real_save(file, arr, **kwargs)

    monkeypatch.setattr(dataset.np, "save", failing_save)
    with pytest.raises(KeyboardInterrupt):
        write_episode(tmp_path, meta, arrays)
    assert list(tmp_path.iterdir()) == []


def test_stale_tmp_is_replaced_and_overwrite(tmp_path: Path) -> None:
    meta, arrays = episode_content()
    stale = tmp_path / ".ep_000.tmp"
    stale.mkdir()
    (stale / "rgb.npy").write_bytes(b"junk from a killed run")
    write_episode(tmp_path, meta, arrays)
    assert not stale.exists()
    with pytest.raises(DatasetError, match="exists already"):
        write_episode(tmp_path, meta, arrays)
    meta2, arrays2 = episode_content(t=4)
    write_episode(tmp_path, meta2, arrays2, overwrite=True)
    assert EpisodeData.open(tmp_path / "ep_000").num_ticks == 4
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ep_000"]


@pytest.mark.parametrize(
    "damage, message",
    [
        (lambda p: (p / "targets.npy").unlink(), "targets.npy: missing array"),
        (lambda p: (p / "episode.json").unlink(), "episode.json: missing"),
        (lambda p: np.save(p / "active.npy", np.zeros(6, np.int32)), "active.npy: dtype int32, expected int64"),
        (lambda p: np.save(p / "rgb.npy", np.zeros((6, 6, 8, 4), np.uint8)),
         r"rgb.npy: shape \(6, 6, 8, 4\), expected \(6, 6, 8, 3\)"),
        (lambda p: np.save(p / "tactile_left.npy", np.zeros((5, 3, 4, 3), np.uint8)),
         "tactile_left.npy: T mismatch: 5 rows, episode.json num_ticks is 6"),
        (lambda p: np.save(p / "targets.npy", np.zeros((6, 2), np.float32)), r"targets.npy: shape \(6, 2\)"),
        (lambda p: np.save(p / "tick_stamps_ns.npy", np.arange(6, dtype=np.int64)), "not the newest member"),
        (lambda p: np.save(p / "active.npy", np.full(6, 3, np.int64)), r"outside \[-1, 3\)"),
        (lambda p: (p / "episode.json").write_text("{"), "could not read"),
        (lambda p: (p / "episode.json").write_text(json.dumps({"format": "other"})), "'format' must be"),
        (lambda p: (p / "rgb.npy").write_bytes(b"\x93NUMPY garbage"), "rgb.npy: could not load"),
    ],
)
def test_open_names_file_and_mismatch(tmp_path: Path, damage, message: str) -> None:
    meta, arrays = episode_content()
    path = write_episode(tmp_path, meta, arrays)
    damage(path)
    with pytest.raises(DatasetError, match=message):
        EpisodeData.open(path)


def test_split_is_deterministic_and_about_the_fraction() -> None:
    ids = [f"lamp_replacement_{i:04d}" for i in range(4000)]
    splits = [split_of(e) for e in ids]
    assert splits == [split_of(e) for e in ids]
    assert 0.08 < splits.count("test") / len(ids) < 0.12
    assert {split_of(e, 0.0) for e in ids[:50]} == {"train"}
    assert {split_of(e, 1.0) for e in ids[:50]} == {"test"}
    # Raising the fraction only moves episodes from train to test, never back.
    assert all(split_of(e, 0.3) == "test" for e, s in zip(ids, splits) if s == "test")
    with pytest.raises(DatasetError, match="test_fraction"):
        split_of("x", 1.5)


@pytest.mark.parametrize("bad", ["", ".hidden", "../up", "a/b", "with space"])
def test_episode_ids_must_be_safe_directory_names(bad: str) -> None:
    with pytest.raises(DatasetError, match="not usable as a directory name"):
        check_episode_id(bad)


def test_index_and_open_dataset(tmp_path: Path) -> None:
    ids = [f"ep_{i:03d}" for i in range(30)]
    for e in ids:
        write_episode(tmp_path, *episode_content(e, t=3))
    (tmp_path / ".ep_999.tmp").mkdir()  # a killed export's leftovers are not episodes
    metas = scan_episodes(tmp_path)
    assert [m["episode"] for m in metas] == ids
    write_index(tmp_path, metas, test_fraction=0.2)
    index = read_index(tmp_path)
    assert index["task"] == "demo" and len(index["episodes"]) == 30
    assert {e["split"] for e in index["episodes"]} == {"train", "test"}
    test = open_dataset(tmp_path, "test")
    train = open_dataset(tmp_path, "train")
    assert sorted(d.episode for d in test + train) == ids
    assert [d.episode for d in test] == [e for e in ids if split_of(e, 0.2) == "test"]
    assert len(open_dataset(tmp_path)) == 30
    with pytest.raises(DatasetError, match="split must be one of"):
        open_dataset(tmp_path, "val")


def test_index_mismatch_and_missing(tmp_path: Path) -> None:
    with pytest.raises(DatasetError, match="index.json: missing"):
        open_dataset(tmp_path)
    write_episode(tmp_path, *episode_content("ep_a", t=3))
    write_index(tmp_path, scan_episodes(tmp_path))
    index = json.loads((tmp_path / "index.json").read_text())
    index["episodes"][0]["num_ticks"] = 7
    (tmp_path / "index.json").write_text(json.dumps(index))
    with pytest.raises(DatasetError, match="says 'ep_a' with 7 ticks"):
        open_dataset(tmp_path)


def test_truncated_array_is_detected_at_open(tmp_path: Path) -> None:
    path = write_episode(tmp_path, *episode_content())
    rgb = path / "rgb.npy"
    os.truncate(rgb, rgb.stat().st_size - 10)
    with pytest.raises(DatasetError, match="rgb.npy: .* bytes on disk, the header promises"):
        EpisodeData.open(path)


def test_images_are_mapped_only_when_used(tmp_path: Path) -> None:
    for i in range(20):
        write_episode(tmp_path, *episode_content(f"ep_{i:02d}", t=3))
    write_index(tmp_path, scan_episodes(tmp_path))

    def open_fds() -> int:
        return len(os.listdir("/proc/self/fd"))

    before = open_fds()
    episodes = open_dataset(tmp_path)
    assert open_fds() == before  # nothing held open by merely listing the dataset
    assert episodes[0].rgb[2].shape == (6, 8, 3)
    assert open_fds() == before + 1
    episodes[0].close()
    assert open_fds() == before


def test_named_test_episodes_and_split_files(tmp_path: Path) -> None:
    from skillformer_core.recordings.dataset import SplitRule, check_split_nonempty, load_split_file, split_rule_of

    ids = ["day1_ep0", "day1_ep1", "day2_ep0", "day3_ep0", "day3_ep1"]
    for e in ids:
        write_episode(tmp_path, *episode_content(e, t=3))
    rule = SplitRule(test_episodes=("day3_*", "day1_ep1"))
    write_index(tmp_path, scan_episodes(tmp_path), rule=rule)
    index = read_index(tmp_path)
    assert {e["episode"]: e["split"] for e in index["episodes"]} == {
        "day1_ep0": "train", "day1_ep1": "test", "day2_ep0": "train", "day3_ep0": "test", "day3_ep1": "test"}
    assert index["split_rule"] == {"kind": "names", "test_fraction": 0.1, "test_episodes": ["day3_*", "day1_ep1"],
                                   "source": None}
    assert split_rule_of(index) == rule and [d.episode for d in open_dataset(tmp_path, "test")] == [
        "day1_ep1", "day3_ep0", "day3_ep1"]
    assert check_split_nonempty(tmp_path, "train") == 2
    with pytest.raises(DatasetError, match=r"test episode name\(s\) \['day4_\*'\] match no episode; the episodes are: "
                                           r"day1_ep0, day1_ep1"):
        SplitRule(test_episodes=("day1_*", "day4_*")).check_matches(ids)
    # A split file: YAML {test: [...]}, or one name per line.
    text = tmp_path / "held_out.txt"
    text.write_text("# held out: the whole third day\nday3_*\n\n  day1_ep1  # and one more\n")
    assert load_split_file(text).test_episodes == ("day3_*", "day1_ep1")
    as_yaml = tmp_path / "split.yaml"
    as_yaml.write_text("test: [day2_ep0]\n")
    assert load_split_file(as_yaml) == SplitRule(test_episodes=("day2_ep0",), source=str(as_yaml))
    as_yaml.write_text("train: [day2_ep0]\n")
    with pytest.raises(DatasetError, match=r"split\.yaml: a split file holds one key, test:"):
        load_split_file(as_yaml)
    text.write_text("# nothing\n")
    with pytest.raises(DatasetError, match="names no test episode"):
        load_split_file(text)
    # Indexes written before split rules: the hash split at their test_fraction.
    assert split_rule_of({"test_fraction": 0.3}) == SplitRule(0.3)
    assert split_rule_of({"test_fraction": 1}) == SplitRule(1.0)
    # A corrupt index.json: a typed error naming the field, never a bare ValueError from float().
    for bad in ("lots", None, True, [0.1]):
        with pytest.raises(DatasetError, match="test_fraction must be in"):
            split_rule_of({"test_fraction": bad})
        with pytest.raises(DatasetError, match="test_fraction must be in"):
            split_rule_of({"split_rule": {"test_fraction": bad}})


def test_an_empty_split_says_which_and_how_to_choose(tmp_path: Path) -> None:
    from skillformer_core.recordings.dataset import check_split_nonempty

    write_episode(tmp_path, *episode_content("ep_a", t=3))
    assert split_of("ep_a") == "train"
    write_index(tmp_path, scan_episodes(tmp_path))
    with pytest.raises(DatasetError, match=r"eval: the 'test' split of .* is empty: all 1 episode\(s\) \(ep_a\) are in "
                                           r"'train' under the hash split of the episode ids \(test_fraction 0\.1\); name "
                                           r"the held-out episodes when exporting \(skillformer-bag export \.\.\. "
                                           r"--test-episodes NAME_OR_PATTERN"):
        check_split_nonempty(tmp_path, "test", what="eval")
    write_index(tmp_path, [])
    with pytest.raises(DatasetError, match="holds no episodes"):
        check_split_nonempty(tmp_path, "train")
