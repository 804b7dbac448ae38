"""Fuzzing the bag reader: corrupted and truncated recordings (both storages) give a BagError, never a crash.

Each case writes one tiny pattern bag, then reads a fixed, seeded series of damaged copies (random byte
flips in the storage file, truncations, random characters in metadata.yaml) through everything a caller
uses: open, topic metadata, counts, image iteration and decoding, ``bag_info``. The only exception allowed
out is :class:`BagError`, and it must name the bag. Cases found by the fuzzer are pinned below as
regression tests.
"""

from __future__ import annotations

import random
import shutil
import sqlite3
import sys
from pathlib import Path

import pytest
import yaml

from skillformer_core.bag import BagReader
from skillformer_core.recordings.info import bag_info
from skillformer_core.errors import BagError
from skillformer_core.recordings.pattern_bags import PatternBagSpec, write_pattern_bag

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from fuzzing import mutate  # noqa: E402

TINY = dict(duration_s=0.4, rgb_size=(16, 12), tactile_size=(8, 6), drop_probability=0.0)
ITERATIONS = 60  # per case, ~1 s; seeded, so a failure reproduces exactly


def tiny_bag(root: Path, storage: str, rgb_compressed: str | None = None) -> Path:
    spec = PatternBagSpec(episode="fuzz", storage=storage, rgb_compressed=rgb_compressed, **TINY)
    return write_pattern_bag(root / f"src_{storage}_{rgb_compressed}", spec).path


def storage_file(bag: Path) -> Path:
    return next(p for p in bag.iterdir() if p.suffix in (".mcap", ".db3"))


def read_everything(bag: Path) -> None:
    with BagReader(bag) as reader:
        _ = (reader.topics, reader.counts, reader.start_ns, reader.end_ns, reader.message_count, reader.storage)
        images = [t for t, kind in reader.topics.items() if kind.startswith("sensor_msgs/msg/")]
        for record in reader.images(images):
            record.decode(size=(8, 6))
    bag_info(bag)


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
@pytest.mark.parametrize("rgb_compressed", [None, "jpeg"])
def test_damaged_recordings_raise_only_bag_errors(tmp_path: Path, storage: str, rgb_compressed: str | None) -> None:
    source = tiny_bag(tmp_path, storage, rgb_compressed)
    rng = random.Random(f"{storage}-{rgb_compressed}")
    data_name, meta_name = storage_file(source).name, "metadata.yaml"
    originals = {name: (source / name).read_bytes() for name in (data_name, meta_name, "annotations.json")}
    outcomes = {"read": 0, "refused": 0}
    for iteration in range(ITERATIONS):
        bag = tmp_path / f"damaged_{iteration}"
        shutil.rmtree(tmp_path / f"damaged_{iteration - 1}", ignore_errors=True)
        bag.mkdir()
        damaged = data_name if rng.random() < 0.75 else meta_name
        for name, content in originals.items():
            if name == damaged:
                content = mutate(content, rng, printable=name == meta_name)
            (bag / name).write_bytes(content)
        try:
            read_everything(bag)
            outcomes["read"] += 1  # e.g. flipped pixel bytes: undetectable without checksums, and harmless
        except BagError as exc:
            assert str(bag) in str(exc), f"iteration {iteration} ({damaged}): error does not name the bag: {exc}"
            outcomes["refused"] += 1
        # Anything else (IndexError, struct.error, TypeError, ...) fails the test with its traceback.
    assert outcomes["refused"] >= ITERATIONS // 3, outcomes  # the fuzzer did reach the error paths


# -- regressions found by the fuzzer ------------------------------------------------------------------


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_metadata_count_that_is_not_a_number(tmp_path: Path, storage: str) -> None:
    bag = tiny_bag(tmp_path, storage)
    meta = bag / "metadata.yaml"
    info = yaml.safe_load(meta.read_text())
    # rosbags accepts any YAML scalar here; before the check, counts / message_count raised a bare
    # TypeError / ValueError far from the cause.
    info["rosbag2_bagfile_information"]["topics_with_message_count"][1]["message_count"] = "Y1"
    meta.write_text(yaml.safe_dump(info))
    with pytest.raises(BagError, match=r"metadata.yaml: message_count of topic .* must be an integer, got 'Y1'"):
        BagReader(bag).open()


def test_sqlite_record_whose_data_column_is_not_a_blob(tmp_path: Path) -> None:
    bag = tiny_bag(tmp_path, "sqlite3")
    # A corrupt record header can turn the BLOB column into an integer (sqlite is dynamically typed);
    # before the check, the reader crashed with "object of type 'int' has no len()".
    with sqlite3.connect(storage_file(bag)) as db:
        db.execute("UPDATE messages SET data = 42 WHERE id = 3")
    with BagReader(bag) as reader:
        with pytest.raises(BagError, match=rf"{bag}: topic .*: message data is int, not bytes"):
            list(reader.images(list(reader.topics)))


def test_sqlite_record_whose_timestamp_is_not_an_integer(tmp_path: Path) -> None:
    bag = tiny_bag(tmp_path, "sqlite3")
    with sqlite3.connect(storage_file(bag)) as db:
        db.execute("UPDATE messages SET timestamp = 'late' WHERE id = 2")
    with BagReader(bag) as reader:
        with pytest.raises(BagError, match=rf"{bag}(:| \().*"):
            list(reader.images(list(reader.topics)))
