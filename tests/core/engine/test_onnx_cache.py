"""The ONNX cache: keyed by the checkpoint's hash, reused while valid, rebuilt when stale or corrupted."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from skillformer_core.engine.onnx_cache import CACHE_DIRNAME, checkpoint_key
from skillformer_core.engine.onnxruntime_engine import OnnxRuntimeEngine
from skillformer_core.errors import EngineError
from skillformer_core.model import load_checkpoint

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))
from factories import tiny_checkpoint  # noqa: E402

pytest.importorskip("onnxruntime")


def _engine(path: Path, cache_dir: Path | None = None) -> OnnxRuntimeEngine:
    engine = OnnxRuntimeEngine.for_checkpoint(path, load_checkpoint(path).model, cache_dir, num_threads=1)
    engine.prepare(5, 1)
    return engine


def _states(engine: OnnxRuntimeEngine) -> dict[str, bool]:
    return {r.name: r.exported for r in engine.records}


def _rgb_token(engine: OnnxRuntimeEngine) -> np.ndarray:
    frame = np.random.default_rng(0).integers(0, 256, (1, 48, 64, 3), dtype=np.uint8)
    return engine.encode_rgb(frame).numpy()


def test_key_is_the_hash_of_config_and_weights(tmp_path) -> None:
    a = tiny_checkpoint(tmp_path / "a", seed=0)
    b = tiny_checkpoint(tmp_path / "b", seed=0)
    c = tiny_checkpoint(tmp_path / "c", seed=1)
    assert checkpoint_key(a) == checkpoint_key(b) != checkpoint_key(c)  # same bytes, same key
    config = json.loads((b / "config.json").read_text())
    config["metadata"]["purpose"] = "edited"
    (b / "config.json").write_text(json.dumps(config))
    assert checkpoint_key(b) != checkpoint_key(a)
    with pytest.raises(EngineError, match="Could not hash checkpoint"):
        checkpoint_key(tmp_path / "missing")


def test_graphs_are_exported_once_then_reused(tmp_path) -> None:
    path = tiny_checkpoint(tmp_path / "ckpt")
    first = _engine(path)
    assert _states(first) == {"rgb_encoder": True, "tactile_encoder": True, "fusion_s5_k1": True}
    assert {r.reason for r in first.records} == {"not exported yet"}
    directory = path / CACHE_DIRNAME / checkpoint_key(path)[:16]
    assert sorted(p.name for p in directory.iterdir()) == sorted(
        f"{name}.onnx{ext}" for name in ("rgb_encoder", "tactile_encoder", "fusion_s5_k1") for ext in ("", ".json"))
    record = json.loads((directory / "rgb_encoder.onnx.json").read_text())
    assert record["key"] == checkpoint_key(path) and record["opset"] == 17
    second = _engine(path)
    assert _states(second) == {"rgb_encoder": False, "tactile_encoder": False, "fusion_s5_k1": False}
    np.testing.assert_array_equal(_rgb_token(first), _rgb_token(second))
    assert not list(directory.glob(".*tmp"))  # atomic writes leave no temporary files


@pytest.mark.parametrize("damage, reason", [
    (lambda d: (d / "rgb_encoder.onnx").write_bytes((d / "rgb_encoder.onnx").read_bytes()[:-100]), "corrupted"),
    (lambda d: (d / "rgb_encoder.onnx.json").write_text("{not json"), "unreadable record"),
    (lambda d: (d / "rgb_encoder.onnx.json").unlink(), "not exported yet"),
    (lambda d: (d / "rgb_encoder.onnx.json").write_text(json.dumps(
        {**json.loads((d / "rgb_encoder.onnx.json").read_text()), "torch": "1.0"})), "exported for torch '1.0'"),
])
def test_a_damaged_or_stale_graph_is_exported_again(tmp_path, damage, reason) -> None:
    path = tiny_checkpoint(tmp_path / "ckpt")
    expected = _rgb_token(_engine(path))
    damage(path / CACHE_DIRNAME / checkpoint_key(path)[:16])
    again = _engine(path)
    rgb = next(r for r in again.records if r.name == "rgb_encoder")
    assert rgb.exported and reason in rgb.reason
    assert _states(again)["tactile_encoder"] is False  # the intact graphs are reused
    np.testing.assert_allclose(_rgb_token(again), expected, atol=1e-6)
    assert _states(_engine(path))["rgb_encoder"] is False  # and the rebuilt one is valid from then on


def test_a_changed_checkpoint_never_runs_the_old_graphs(tmp_path) -> None:
    path = tiny_checkpoint(tmp_path / "ckpt", seed=0)
    old = _rgb_token(_engine(path))
    tiny_checkpoint(path, seed=5)  # retrained in place: new weights under the same path
    engine = _engine(path)
    assert all(r.exported for r in engine.records)
    with np.testing.assert_raises(AssertionError):
        np.testing.assert_allclose(_rgb_token(engine), old, atol=1e-3)
    model = load_checkpoint(path).model
    frame = np.random.default_rng(0).integers(0, 256, (1, 48, 64, 3), dtype=np.uint8)
    with torch.no_grad():
        torch_token = model.encode_rgb(torch.from_numpy(frame).permute(0, 3, 1, 2).float() / 255).numpy()
    np.testing.assert_allclose(_rgb_token(engine), torch_token, atol=1e-5)


def test_an_unwritable_cache_names_the_setting_and_a_given_cache_dir_works(tmp_path) -> None:
    path = tiny_checkpoint(tmp_path / "ckpt")
    (path / CACHE_DIRNAME).write_text("a file where the cache directory would go")  # writes there fail
    with pytest.raises(EngineError, match="set onnx_cache_dir to a writable directory"):
        _engine(path)
    engine = _engine(path, cache_dir=tmp_path / "cache")
    assert (tmp_path / "cache" / checkpoint_key(path)[:16] / "rgb_encoder.onnx").is_file()
    assert _states(_engine(path, cache_dir=tmp_path / "cache")) == {k: False for k in _states(engine)}
