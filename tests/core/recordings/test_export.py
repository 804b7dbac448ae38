"""Bag -> episode export: frames and targets against ground truth, atomicity, resume, parallel runs."""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import pytest

from skillformer_core.recordings import export as export_module
from skillformer_core.recordings.annotations import active_skill_indices, progress_targets
from skillformer_core.bag import BagReader, ImageRecord
from skillformer_core.recordings.dataset import EpisodeData, open_dataset, read_index, split_of
from skillformer_core.errors import AnnotationError, BagError, ConfigError, DatasetError
from skillformer_core.recordings.export import ExportConfig, export_bag, export_bags
from skillformer_core.images import resize
from skillformer_core.recordings.pattern_bags import PatternBagSpec, write_pattern_bag
from skillformer_core.sync.policy import SyncConfig
from skillformer_core.tasks import builtin_task

SMALL = dict(duration_s=1.6, rgb_size=(160, 120), tactile_size=(80, 60))


def make_bag(root: Path, name: str, **kwargs):
    spec = PatternBagSpec(episode=name, **{**SMALL, **kwargs})
    return write_pattern_bag(root / "bags" / name, spec)


def expected_sets(bag, config: ExportConfig) -> list[tuple[int, ...]]:
    """The synchronizer run directly on the ground-truth stamps, in the bag's log-time order."""
    sync = config.sync.make(3)
    out = []
    with BagReader(bag.path) as reader:
        for rec in reader.images(list(bag.topics)):
            out += sync.add(bag.topics.index(rec.topic), rec.stamp_ns, None)
    out += sync.flush()
    return [s.stamps_ns for s in out]


@pytest.mark.parametrize(
    "kwargs, exact",
    [
        ({"rgb_encoding": "rgb8", "tactile_encoding": "bgr8"}, True),
        ({"rgb_encoding": "bgra8", "tactile_encoding": "rgb8", "storage": "sqlite3"}, True),
        ({"rgb_compressed": "png"}, True),
        ({"rgb_compressed": "jpeg", "jpeg_quality": 95}, False),
    ],
)
def test_round_trip_frames_and_targets(tmp_path: Path, kwargs: dict, exact: bool) -> None:
    bag = make_bag(tmp_path, "ep_rt", **kwargs)
    config = ExportConfig(rgb_size=(32, 24), tactile_size=(16, 12))
    path = export_bag(bag.path, tmp_path / "out", config=config)
    data = EpisodeData.open(path)
    assert data.num_ticks > 30
    assert [tuple(s) for s in data.stamps_ns.tolist()] == expected_sets(bag, config)
    np.testing.assert_array_equal(data.tick_stamps_ns, data.stamps_ns.max(axis=1))
    sizes = [config.rgb_size, config.tactile_size, config.tactile_size]
    for stream, frames in enumerate([data.rgb, data.tactile_left, data.tactile_right]):
        for t in range(data.num_ticks):
            truth = resize(bag.frame(stream, int(data.stamps_ns[t, stream])), sizes[stream])
            if exact or stream > 0:
                np.testing.assert_array_equal(frames[t], truth)
            else:
                assert np.abs(frames[t].astype(int) - truth).mean() < 3.0
    task = builtin_task("lamp_replacement")
    np.testing.assert_array_equal(data.targets, progress_targets(bag.annotation, task, data.tick_stamps_ns, 5))
    np.testing.assert_array_equal(data.active, active_skill_indices(bag.annotation, task, data.tick_stamps_ns))
    assert data.targets.max() == 1.0 and (data.active >= 0).any() and (data.active == -1).any()
    meta = data.meta
    assert meta["task"] == "lamp_replacement" and meta["episode"] == "ep_rt"
    assert meta["source_bag"] == str(bag.path.resolve())
    assert meta["skill_names"] == list(task.skill_names)
    assert meta["rgb_size"] == [32, 24] and meta["tactile_size"] == [16, 12] and meta["ramp_frames"] == 5
    assert meta["annotation"] == bag.annotation.to_dict()
    stats = meta["sync"]["stats"]
    assert stats["emitted"] == data.num_ticks
    assert [r - d for r, d in zip(stats["received"], stats["dropped"])] == [data.num_ticks] * 3
    assert meta["sync"]["spread"]["max_ms"] <= 40.0
    assert 15.0 < meta["tick_rate_hz"] < 26.0  # 25 Hz tactile minus dropped frames


def test_decoding_only_happens_for_synced_frames(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    bag = make_bag(tmp_path, "ep_lazy")
    decoded = []
    real = ImageRecord.decode

    def counting(self, *args, **kwargs):
        decoded.append((self.topic, self.index))
        return real(self, *args, **kwargs)

    monkeypatch.setattr(ImageRecord, "decode", counting)
    data = EpisodeData.open(export_bag(bag.path, tmp_path / "out"))
    assert len(decoded) == 3 * data.num_ticks
    assert len(decoded) < sum(len(f) for f in bag.frames)  # some RGB frames are never used


def test_raw_stream_is_not_deserialized_by_rosbags(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from rosbags.typesys.store import Typestore

    def forbidden(*args, **kwargs):
        raise AssertionError("image payloads must be parsed by skillformer_core.bag.cdr, not deserialized by rosbags")

    bag = make_bag(tmp_path, "ep_fast")
    monkeypatch.setattr(Typestore, "deserialize_cdr", forbidden)
    export_bag(bag.path, tmp_path / "out")


@pytest.mark.parametrize("when", ["decode", "write"])
def test_failure_mid_export_leaves_no_partial_episode(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                                      when: str) -> None:
    bag = make_bag(tmp_path, "ep_fail")
    calls = []
    if when == "decode":
        real = ImageRecord.decode

        def interrupted(self, *args, **kwargs):
            calls.append(1)
            if len(calls) == 40:
                raise KeyboardInterrupt
            return real(self, *args, **kwargs)

        monkeypatch.setattr(ImageRecord, "decode", interrupted)
    else:
        real_save = np.save

        def failing_save(file, arr, **kwargs):
            calls.append(file)
            if str(file).endswith("targets.npy"):
                raise OSError(28, "No space left on device")
            real_save(file, arr, **kwargs)

        monkeypatch.setattr(np, "save", failing_save)
    out = tmp_path / "out"
    with pytest.raises((KeyboardInterrupt, OSError)):
        export_bag(bag.path, out)
    assert not out.exists() or list(out.iterdir()) == []


def test_export_bags_resume_and_reexport(tmp_path: Path) -> None:
    bags = [make_bag(tmp_path, f"ep_{i}") for i in range(3)]
    out = tmp_path / "out"
    report = export_bags([tmp_path / "bags"], out, workers=1, progress=False)
    assert [r["episode"] for r in report.exported] == ["ep_0", "ep_1", "ep_2"] and report.skipped == []
    assert report.recording_s > 4.0 and report.realtime_factor > 0
    index = read_index(out)
    assert index["task"] == "lamp_replacement"
    assert [(e["episode"], e["split"]) for e in index["episodes"]] == [(f"ep_{i}", split_of(f"ep_{i}")) for i in range(3)]
    mtimes = {p: p.stat().st_mtime_ns for p in out.glob("ep_*/*.npy")}

    again = export_bags([tmp_path / "bags"], out, workers=1, progress=False)
    assert again.exported == [] and again.skipped == ["ep_0", "ep_1", "ep_2"]
    assert {p: p.stat().st_mtime_ns for p in out.glob("ep_*/*.npy")} == mtimes

    (out / "ep_1" / "targets.npy").unlink()  # damaged episode: exported again
    redo = export_bags([b.path for b in bags], out, workers=1, progress=False)
    assert [r["episode"] for r in redo.exported] == ["ep_1"]

    bigger = export_bags([tmp_path / "bags"], out, workers=1, progress=False,
                         config=ExportConfig(rgb_size=(32, 24)))  # other settings: all exported again
    assert len(bigger.exported) == 3
    assert all(d.rgb.shape[1:] == (24, 32, 3) for d in open_dataset(out))
    assert sorted(p.name for p in out.iterdir()) == ["ep_0", "ep_1", "ep_2", "index.json"]


def test_export_bags_in_parallel_matches_serial(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    for i in range(3):
        make_bag(tmp_path, f"par_{i}", seed=i)
    pools = []
    real_pool = export_module.ProcessPoolExecutor

    def recording_pool(*args, **kwargs):
        pools.append(args)
        return real_pool(*args, **kwargs)

    monkeypatch.setattr(export_module, "ProcessPoolExecutor", recording_pool)
    serial = export_bags([tmp_path / "bags"], tmp_path / "serial", workers=2, progress=False)
    assert pools == []  # 5 s of recording: not worth starting processes
    parallel = export_bags([tmp_path / "bags"], tmp_path / "parallel", workers=2, progress=False,
                           parallel_min_recording_s=0.0)
    assert pools == [(2,)]
    assert [r["episode"] for r in parallel.exported] == [r["episode"] for r in serial.exported]
    for a, b in zip(open_dataset(tmp_path / "serial"), open_dataset(tmp_path / "parallel")):
        np.testing.assert_array_equal(a.rgb, b.rgb)
        np.testing.assert_array_equal(a.targets, b.targets)


def test_failing_bag_is_reported_and_others_exported(tmp_path: Path) -> None:
    make_bag(tmp_path, "good")
    bad = make_bag(tmp_path, "bad")
    data_file = next(p for p in bad.path.iterdir() if p.suffix == ".mcap")
    os.truncate(data_file, data_file.stat().st_size // 3)
    out = tmp_path / "out"
    with pytest.raises(DatasetError, match=r"1 of 2 bags failed to export: .*bad.*(truncated|magic)"):
        export_bags([tmp_path / "bags"], out, workers=1, progress=False)
    assert [e["episode"] for e in read_index(out)["episodes"]] == ["good"]


def test_duplicate_episode_ids_are_refused(tmp_path: Path) -> None:
    a = make_bag(tmp_path, "one")
    b = write_pattern_bag(tmp_path / "bags" / "copy", PatternBagSpec(episode="one", **SMALL))
    with pytest.raises(DatasetError, match="episode id 'one' appears in both"):
        export_bags([a.path, b.path], tmp_path / "out", workers=1, progress=False)


def test_missing_annotation_and_topic(tmp_path: Path) -> None:
    bag = make_bag(tmp_path, "ep_x")
    with pytest.raises(BagError, match="topic /nope/image not found"):
        export_bag(bag.path, tmp_path / "out", config=ExportConfig(rgb_topic="/nope/image"))
    (bag.path / "annotations.json").unlink()
    with pytest.raises(AnnotationError, match="annotations.json"):
        export_bag(bag.path, tmp_path / "out")
    assert not (tmp_path / "out").exists() or list((tmp_path / "out").iterdir()) == []


def test_no_synchronized_sets_is_an_error(tmp_path: Path) -> None:
    bag = make_bag(tmp_path, "ep_none")
    config = ExportConfig(sync=SyncConfig(max_interval_ns=0))
    with pytest.raises(DatasetError, match="no synchronized sets"):
        export_bag(bag.path, tmp_path / "out", config=config)


def test_task_override_must_match_annotation(tmp_path: Path) -> None:
    bag = make_bag(tmp_path, "ep_task")
    with pytest.raises(AnnotationError, match="expected 'bottle_capping'"):
        export_bag(bag.path, tmp_path / "out", task="bottle_capping")


@pytest.mark.parametrize(
    "kwargs, field",
    [
        ({"rgb_size": (0, 48)}, "rgb_size"),
        ({"tactile_size": (64,)}, "tactile_size"),
        ({"ramp_frames": 0}, "ramp_frames"),
        ({"conditional_targets": "soft"}, "conditional_targets must be terminal or ramp"),
        ({"rgb_topic": "camera"}, "rgb_topic"),
        ({"tactile_left_topic": "/same", "tactile_right_topic": "/same"}, "three different topics"),
        ({"test_fraction": 2.0}, "test_fraction"),
        ({"sync": SyncConfig(min_interval_ns=(1, 2))}, "min_interval_ns"),
    ],
)
def test_config_validation(kwargs: dict, field: str) -> None:
    with pytest.raises(ConfigError, match=field):
        ExportConfig(**kwargs)


def test_episode_json_records_settings(tmp_path: Path) -> None:
    bag = make_bag(tmp_path, "ep_meta", rgb_compressed="jpeg")
    path = export_bag(bag.path, tmp_path / "out")
    meta = json.loads((path / "episode.json").read_text())
    assert meta["sync"]["topics"]["rgb"] == "/camera/camera/color/image_raw/compressed"
    assert meta["sync"]["types"]["rgb"] == "sensor_msgs/msg/CompressedImage"
    assert meta["export_config"] == ExportConfig().fingerprint()
    assert meta["sync"]["config"]["max_interval_ns"] == 40_000_000
    assert export_module.DEFAULT_EXPORT_SYNC.queue_size == 30
