"""Fuzzing export: a damaged recording (storage file, metadata.yaml or annotations.json) is refused with a
typed error naming the bag, and leaves no episode, temporary directory or partial file behind.

Both entry points are driven: :func:`export_bag` (one recording) and :func:`export_bags` (which reports
failed bags in one DatasetError after writing an index of the complete episodes, here none).
"""

from __future__ import annotations

import json
import random
import shutil
import sys
from pathlib import Path

import pytest

from skillformer_core.recordings.annotations import load_annotation
from skillformer_core.errors import AnnotationError, BagError, DatasetError, SkillformerError
from skillformer_core.recordings.export import ExportConfig, export_bag, export_bags
from skillformer_core.recordings.pattern_bags import PatternBagSpec, write_pattern_bag

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))
from fuzzing import mutate  # noqa: E402

TINY = dict(duration_s=0.5, rgb_size=(16, 12), tactile_size=(8, 6), drop_probability=0.0)
CONFIG = ExportConfig(rgb_size=(8, 6), tactile_size=(8, 6))
ITERATIONS = 80  # per storage, ~1-2 s; seeded


def leftovers(out: Path) -> list[str]:
    """Everything under ``out`` but an index.json listing no episode."""
    if not out.exists():
        return []
    found = []
    for path in sorted(out.rglob("*")):
        if path.name == "index.json" and path.parent == out:
            index = json.loads(path.read_text())
            assert not index.get("episodes"), index
            continue
        found.append(str(path.relative_to(out)))
    return found


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_damaged_recording_is_refused_and_leaves_nothing(tmp_path: Path, storage: str) -> None:
    source = write_pattern_bag(tmp_path / "source", PatternBagSpec(episode="ep_fuzz", storage=storage, **TINY)).path
    originals = {p.name: p.read_bytes() for p in source.iterdir()}
    data_name = next(name for name in originals if name.endswith((".mcap", ".db3")))
    rng = random.Random(f"export-{storage}")
    outcomes = {"exported": 0, "refused": 0}
    for iteration in range(ITERATIONS):
        bag, out = tmp_path / "bags" / f"ep_{iteration}", tmp_path / f"out_{iteration}"
        shutil.rmtree(tmp_path / "bags", ignore_errors=True)
        bag.mkdir(parents=True)
        # Mostly the storage file; annotations and metadata are small and fail early, so less often.
        damaged = rng.choices([data_name, "metadata.yaml", "annotations.json"], weights=[6, 2, 1])[0]
        for name, content in originals.items():
            if name == damaged:
                content = mutate(content, rng, printable=name != data_name)
            (bag / name).write_bytes(content)
        many = rng.random() < 0.5
        try:
            if many:
                export_bags([bag], out, workers=1, config=CONFIG, progress=False)
            else:
                export_bag(bag, out, config=CONFIG)
            outcomes["exported"] += 1  # flipped pixel bytes cannot be detected without checksums
            shutil.rmtree(out)
            continue
        except (BagError, AnnotationError, DatasetError) as exc:
            assert str(bag) in str(exc), f"iteration {iteration} ({damaged}): error does not name the bag: {exc}"
            assert not isinstance(exc, DatasetError) or "no synchronized sets" in str(exc) or many, exc
        except SkillformerError as exc:  # any other typed error is acceptable too, if it names the bag
            assert str(bag) in str(exc), exc
        outcomes["refused"] += 1
        assert leftovers(out) == [], f"iteration {iteration} ({damaged}): partial output {leftovers(out)}"
        assert not any(p.name.startswith(".") for p in bag.parent.iterdir())  # nothing written next to the bag
    assert outcomes["refused"] >= ITERATIONS // 3, outcomes


def test_annotation_that_is_not_utf8(tmp_path: Path) -> None:
    # Found by the fuzzer: a flipped byte made annotations.json invalid UTF-8, and export died with a
    # bare UnicodeDecodeError instead of an AnnotationError naming the file.
    bag = write_pattern_bag(tmp_path / "bags" / "ep", PatternBagSpec(episode="ep", **TINY)).path
    raw = bytearray((bag / "annotations.json").read_bytes())
    raw[5] = 0xB0
    (bag / "annotations.json").write_bytes(bytes(raw))
    with pytest.raises(AnnotationError, match=rf"Could not parse annotation {bag}/annotations.json: .*utf-8"):
        load_annotation(bag)
    with pytest.raises(AnnotationError, match="annotations.json"):
        export_bag(bag, tmp_path / "out", config=CONFIG)
    assert leftovers(tmp_path / "out") == []
