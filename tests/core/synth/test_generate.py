"""Generator: bags with the drivers' topics, types, rates, stamps and encodings; annotations; determinism."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from skillformer_core.recordings.annotations import load_annotation
from skillformer_core.bag import BagReader
from skillformer_core.errors import BagError, ConfigError
from skillformer_core.synth import (
    DEFAULT_RGB_TOPIC,
    DEFAULT_TACTILE_LEFT_TOPIC,
    DEFAULT_TACTILE_RIGHT_TOPIC,
    MANIFEST_FILENAME,
    SynthOptions,
    generate_dataset,
    generate_episode,
    render_episode,
    rgb_schedule,
    tactile_schedule,
)
from skillformer_core.tasks import builtin_task

from ._measures import mean_abs_diff

TINY = dict(rgb_size=(64, 48), tactile_size=(64, 48), motion_time_scale=0.4, max_repeats=2)
TOPICS = (DEFAULT_RGB_TOPIC, DEFAULT_TACTILE_LEFT_TOPIC, DEFAULT_TACTILE_RIGHT_TOPIC)


def _read(bag: Path) -> dict[str, list]:
    """topic -> [(stamp_ns, log_time_ns, record)] in log-time order."""
    out: dict[str, list] = {}
    with BagReader(bag) as reader:
        for rec in reader.images(sorted(reader.topics)):
            out.setdefault(rec.topic, []).append((rec.stamp_ns, rec.log_time_ns, rec))
    return out


def _raw_messages(bag: Path) -> list[tuple[str, int, bytes]]:
    with BagReader(bag) as reader:
        return [(topic, log, bytes(data)) for topic, _, log, data in reader.messages()]


@pytest.fixture(scope="module")
def raw_bag(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return generate_episode("lamp_replacement", 0, 3, tmp_path_factory.mktemp("raw"), SynthOptions(**TINY))


def test_default_topics_types_and_encodings(raw_bag: Path) -> None:
    assert raw_bag.name == "lamp_replacement_0000"
    with BagReader(raw_bag) as reader:
        assert reader.topics == {t: "sensor_msgs/msg/Image" for t in TOPICS}
        assert reader.storage == "mcap"
    msgs = _read(raw_bag)
    rgb = msgs[DEFAULT_RGB_TOPIC][0][2].message()
    left = msgs[DEFAULT_TACTILE_LEFT_TOPIC][0][2].message()
    assert (rgb.encoding, rgb.width, rgb.height, rgb.frame_id) == ("rgb8", 64, 48, "camera_color_optical_frame")
    assert (left.encoding, left.width, left.height) == ("bgr8", 64, 48)
    # Decoded pixels are exactly the rendered RGB frames (raw topics are lossless, bgr8 swapped back).
    episode = render_episode("lamp_replacement", 0, 3, SynthOptions(**TINY))
    for topic, stream in zip(TOPICS, ("rgb", "tactile_left", "tactile_right")):
        for i in (0, len(msgs[topic]) // 2):
            assert np.array_equal(msgs[topic][i][2].decode(), episode.image(stream, i))


def test_rates_measured_from_stamps(raw_bag: Path) -> None:
    msgs = _read(raw_bag)
    for topic, rate in zip(TOPICS, (30.0, 25.0, 25.0)):
        stamps = np.array([m[0] for m in msgs[topic]], np.int64)
        assert np.all(np.diff(stamps) > 0)
        assert 1e9 / np.median(np.diff(stamps)) == pytest.approx(rate, rel=0.01)


def test_camera_stamped_at_capture_tactile_at_publish(raw_bag: Path) -> None:
    msgs = _read(raw_bag)
    episode = render_episode("lamp_replacement", 0, 3, SynthOptions(**TINY))
    rgb = np.array([(m[0], m[1]) for m in msgs[DEFAULT_RGB_TOPIC]], np.int64)
    capture = episode.t0_ns + np.round(episode.schedules["rgb"].capture_s * 1e9).astype(np.int64)
    assert np.array_equal(rgb[:, 0], capture)  # header.stamp = capture time
    transport_ms = (rgb[:, 1] - rgb[:, 0]) / 1e6
    assert transport_ms.min() >= 3.0 and np.median(transport_ms) < 15.0  # received a few ms later
    for topic, stream in ((DEFAULT_TACTILE_LEFT_TOPIC, "tactile_left"), (DEFAULT_TACTILE_RIGHT_TOPIC, "tactile_right")):
        tac = np.array([(m[0], m[1]) for m in msgs[topic]], np.int64)
        capture = episode.t0_ns + np.round(episode.schedules[stream].capture_s * 1e9).astype(np.int64)
        lag_ms = (tac[:, 0] - capture) / 1e6
        assert lag_ms.min() >= 10.0 - 1e-3 and lag_ms.max() <= 40.0 + 1e-3  # stamped when published
        assert lag_ms.std() > 1.0  # with jitter
        assert np.all(tac[:, 1] >= tac[:, 0]) and np.all(tac[:, 1] - tac[:, 0] < 3_000_000)
    # The two drivers are not phase-locked to each other.
    left = episode.schedules["tactile_left"].capture_s
    right = episode.schedules["tactile_right"].capture_s
    assert abs(left[0] - right[0]) > 1e-4 or episode.schedules["tactile_left"].driver != episode.schedules["tactile_right"].driver


def test_bag_log_order_is_receive_order(raw_bag: Path) -> None:
    logs = [log for _, log, _ in _raw_messages(raw_bag)]
    assert logs == sorted(logs)


def test_tactile_drop_rate_and_lag_range() -> None:
    rng = np.random.default_rng(0)
    schedule = tactile_schedule("tactile_left", 400.0, 10**18, 25.0, (10.0, 40.0), 0.01, rng)
    captured = len(schedule) + schedule.dropped
    assert captured == pytest.approx(400.0 * 25.0, rel=0.01)
    assert 0.006 < schedule.dropped / captured < 0.014
    gaps = np.diff(schedule.capture_s)
    assert (gaps > 1.5 / 25.0).sum() == pytest.approx(schedule.dropped, abs=3)  # a drop leaves a double gap
    none = tactile_schedule("tactile_left", 40.0, 10**18, 25.0, (10.0, 40.0), 0.0, rng)
    assert none.dropped == 0
    rgb = rgb_schedule(10.0, 10**18, 30.0, rng)
    assert len(rgb) == 301 and rgb.dropped == 0


def test_compressed_topics_and_rgb8_tactile(tmp_path: Path) -> None:
    options = SynthOptions(**TINY, compressed_rgb=True, tactile_encoding="rgb8", jpeg_quality=95)
    bag = generate_episode("bottle_capping", 1, 3, tmp_path, options)
    with BagReader(bag) as reader:
        assert reader.topics == {
            DEFAULT_RGB_TOPIC + "/compressed": "sensor_msgs/msg/CompressedImage",
            DEFAULT_TACTILE_LEFT_TOPIC: "sensor_msgs/msg/Image",
            DEFAULT_TACTILE_RIGHT_TOPIC: "sensor_msgs/msg/Image",
        }
    msgs = _read(bag)
    episode = render_episode("bottle_capping", 1, 3, options)
    rec = msgs[DEFAULT_RGB_TOPIC + "/compressed"][40][2]
    assert "jpeg" in rec.message().format
    # Lossy, but it is this frame: the JPEG error is far below the difference to another frame.
    error = mean_abs_diff(rec.decode(), episode.image("rgb", 40))
    assert error < 5.0 and error < 0.3 * mean_abs_diff(rec.decode(), episode.image("rgb", 160))
    left = msgs[DEFAULT_TACTILE_LEFT_TOPIC][10][2]
    assert left.message().encoding == "rgb8"
    assert np.array_equal(left.decode(), episode.image("tactile_left", 10))
    both = SynthOptions(**TINY, compressed_tactile=True)
    assert both.topic("tactile_right") == DEFAULT_TACTILE_RIGHT_TOPIC + "/compressed"


def test_sqlite3_storage(tmp_path: Path) -> None:
    bag = generate_episode("blind_cube_search", 0, 3, tmp_path, SynthOptions(**TINY, storage="sqlite3"))
    with BagReader(bag) as reader:
        assert reader.storage == "sqlite3" and set(reader.topics) == set(TOPICS)
    assert list(bag.glob("*.db3"))


@pytest.mark.parametrize("task", ["lamp_replacement", "bottle_capping", "blind_cube_search"])
def test_annotation_is_consistent(tmp_path: Path, task: str) -> None:
    bag = generate_episode(task, 2, 4, tmp_path, SynthOptions(**TINY))
    spec = builtin_task(task)
    ann = load_annotation(bag, spec)  # validates: known skills, types, order, no overlap
    assert ann.episode == bag.name and ann.clock == "rgb"
    manifest = json.loads((bag / MANIFEST_FILENAME).read_text())
    assert manifest["facts"] and manifest["seed"] == 4 and manifest["index"] == 2
    with BagReader(bag) as reader:
        start, end = reader.start_ns, reader.end_ns
    assert start <= ann.skills[0].start_ns and ann.skills[-1].end_ns <= end  # inside the recording
    if task == "blind_cube_search":
        cube = manifest["facts"]["cube_box"]
        outcomes = {s.skill: s.outcome for s in ann.skills if s.skill.startswith("inspect")}
        assert outcomes == {f"inspect box {k}": (1 if k == cube else -1) for k in range(1, cube + 1)}


def test_same_seed_same_bytes_any_order(tmp_path: Path) -> None:
    options = SynthOptions(**TINY)
    alone = generate_episode("bottle_capping", 1, 9, tmp_path / "alone", options)
    together = generate_dataset(["bottle_capping"], 2, 9, tmp_path / "pool", options, workers=2, progress=False)
    assert [p.name for p in together] == ["bottle_capping_0000", "bottle_capping_0001"]
    assert _raw_messages(alone) == _raw_messages(together[1])
    assert (alone / "annotations.json").read_bytes() == (together[1] / "annotations.json").read_bytes()
    assert _raw_messages(together[0]) != _raw_messages(together[1])
    other_seed = generate_episode("bottle_capping", 1, 10, tmp_path / "other", options)
    assert _raw_messages(other_seed) != _raw_messages(alone)


def test_existing_bags_are_kept_or_refused(tmp_path: Path) -> None:
    options = SynthOptions(**TINY)
    [bag] = generate_dataset(["lamp_replacement"], 1, 5, tmp_path, options, workers=1, progress=False)
    stamp = (bag / "metadata.yaml").stat().st_mtime_ns
    generate_dataset(["lamp_replacement"], 1, 5, tmp_path, options, workers=1, progress=False)
    assert (bag / "metadata.yaml").stat().st_mtime_ns == stamp  # same settings: resumed, not rewritten
    with pytest.raises(BagError, match="exists already"):
        generate_dataset(["lamp_replacement"], 1, 6, tmp_path, options, workers=1, progress=False)
    generate_episode("lamp_replacement", 0, 6, tmp_path, SynthOptions(**TINY, overwrite=True))
    assert json.loads((bag / MANIFEST_FILENAME).read_text())["seed"] == 6


def test_options_validation_names_the_field() -> None:
    assert SynthOptions(rgb_size="320x240").rgb_size == (320, 240)
    for kwargs, field in [({"storage": "rosbag1"}, "storage"), ({"rgb_size": "640-480"}, "rgb_size"),
                          ({"tactile_size": (8, 6)}, "tactile_size"), ({"rgb_rate_hz": 0}, "rgb_rate_hz"),
                          ({"tactile_encoding": "mono8"}, "tactile_encoding"), ({"rgb_topic": "camera"}, "rgb_topic"),
                          ({"jpeg_quality": 101}, "jpeg_quality"), ({"tactile_drop_rate": 0.9}, "tactile_drop_rate"),
                          ({"tactile_lag_ms": (30.0, 10.0)}, "tactile_lag_ms"), ({"max_repeats": 0}, "max_repeats"),
                          ({"tactile_left_topic": DEFAULT_RGB_TOPIC}, "topics must differ")]:
        with pytest.raises(ConfigError, match=field):
            SynthOptions(**kwargs)
    with pytest.raises(ConfigError, match="juggling"):
        generate_dataset(["juggling"], 1, 0, "/nonexistent", progress=False)
    assert SynthOptions.from_dict(SynthOptions.sample().to_dict()) == SynthOptions.sample()
