"""Both engines give the same progress (to 1e-4, every tick) and the same events on the sample recordings.

Most cases use tiny random checkpoints (one per encoder and fusion kind the shipped checkpoints use:
conv RGB, conv tactile with and without background subtraction, no tactile, no memory, FiLM, the
skill-independent context attention, and the shipped ablation's EfficientNet-Lite0 touch); one runs the shipped lamp model on its sample bag.
"""

from __future__ import annotations

import dataclasses
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from skillformer_core.recordings.dataset import EpisodeData
from skillformer_core.engine import make_engine
from skillformer_core.engine.onnxruntime_engine import OnnxRuntimeEngine
from skillformer_core.errors import ConfigError, EngineError
from skillformer_core.recordings.export import export_bag
from skillformer_core.model import EncoderConfig, load_checkpoint
from skillformer_core.estimator.online import EpisodeRun, OnlineEstimator, run_episode
from skillformer_core.live.runtime import InferenceRuntime
from skillformer_core.tasks import TaskSpec, builtin_task

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))
from factories import tiny_checkpoint  # noqa: E402

pytest.importorskip("onnxruntime")

ROOT = Path(__file__).resolve().parents[3]
BAGS = ("lamp_replacement_0000", "bottle_capping_0000", "blind_cube_search_0000")
CONV = dict(kind="conv", image_size=(64, 48), channels=(8, 16), norm_groups=4)
KINDS = {
    "conv": {},
    "conv_background_subtraction": {"tactile_encoder": EncoderConfig(**CONV, background_subtraction=True)},
    "two_layers": {"n_layers": 2},
    "vision_only": {"use_tactile": False},
    "no_events": {"use_memory": False},
    "film": {"fusion": "film"},
    "skill_independent": {"context_attention": "skill_independent", "n_layers": 2},
}


@pytest.fixture(scope="module")
def sample_episodes(tmp_path_factory) -> dict[str, EpisodeData]:
    """The three sample recordings exported at 64x48 (as the CPU models take them)."""
    out = tmp_path_factory.mktemp("export")
    return {bag.rsplit("_", 1)[0]: EpisodeData.open(export_bag(ROOT / "bags" / bag, out)) for bag in BAGS}


def _eager(task: TaskSpec, threshold: float = 0.005) -> TaskSpec:
    """``task`` with low event thresholds, so a random model's outputs fire events (and fill memory)."""
    return dataclasses.replace(task, skills=tuple(dataclasses.replace(s, event_threshold=threshold)
                                                  for s in task.skills))


def _both(path: Path, task: TaskSpec, episode: EpisodeData, cache: Path) -> tuple[EpisodeRun, EpisodeRun]:
    loaded = load_checkpoint(path)
    embeddings = loaded.embeddings_for(builtin_task(task.name))
    reference = run_episode(OnlineEstimator(loaded.model, task, embeddings), episode)
    engine = OnnxRuntimeEngine.for_checkpoint(path, loaded.model, cache, num_threads=1)
    return reference, run_episode(OnlineEstimator(loaded.model, task, embeddings, engine=engine), episode)


def _assert_same(reference: EpisodeRun, other: EpisodeRun) -> None:
    assert other.num_ticks == reference.num_ticks
    np.testing.assert_allclose(other.progress, reference.progress, rtol=0, atol=1e-4)
    # The same events: every field equal, the progress that triggered each to the same 1e-4.
    def fields(run: EpisodeRun) -> list[dict]:
        return [{k: v for k, v in e.to_dict().items() if k != "progress"} for e in run.events]

    assert fields(other) == fields(reference)
    np.testing.assert_allclose([e.progress for e in other.events], [e.progress for e in reference.events],
                               rtol=0, atol=1e-4)
    np.testing.assert_array_equal(other.active, reference.active)
    np.testing.assert_array_equal(other.memory_size, reference.memory_size)


#: The kind run on all three recordings (the shipped full models' encoders); the others on the lamp one.
ALL_RECORDINGS = ("conv_background_subtraction", "skill_independent")


@pytest.mark.parametrize("kind", sorted(KINDS))
def test_engines_agree_on_the_sample_recordings(kind, sample_episodes, tmp_path) -> None:
    path = tiny_checkpoint(tmp_path / "ckpt", seed=2, **KINDS[kind])
    events = 0
    names = list(sample_episodes) if kind in ALL_RECORDINGS else ["lamp_replacement"]
    for name in names:
        episode = sample_episodes[name]
        reference, onnx = _both(path, _eager(builtin_task(name)), episode, tmp_path / "onnx")
        _assert_same(reference, onnx)
        events += len(reference.events)
    assert events > 0 or kind == "film"  # the event memory really took part (FiLM has none)


def test_frames_encoded_ahead_give_the_same_run_on_onnxruntime(sample_episodes, tmp_path) -> None:
    """The live in-process path: members encoded as they arrive (every combination of members) give the
    torch engine's tick-by-tick run, events included, with the background-subtracting tactile encoder."""
    path = tiny_checkpoint(tmp_path / "ckpt", seed=2, **KINDS["conv_background_subtraction"])
    loaded = load_checkpoint(path)
    task = _eager(builtin_task("blind_cube_search"))
    episode = sample_episodes["blind_cube_search"]
    embeddings = loaded.embeddings_for(builtin_task(task.name))
    reference = run_episode(OnlineEstimator(loaded.model, task, embeddings), episode)
    engine = OnnxRuntimeEngine.for_checkpoint(path, loaded.model, tmp_path / "onnx", num_threads=1)
    estimator = OnlineEstimator(loaded.model, task, embeddings, engine=engine)
    estimator.reset()
    progress, events, used = [], [], 0
    stamps = np.asarray(episode.stamps_ns, dtype=np.int64)
    for t in range(episode.num_ticks):
        members = (np.array(episode.rgb[t]), np.array(episode.tactile_left[t]), np.array(episode.tactile_right[t]))
        for k, (name, frame) in enumerate(zip(("rgb", "tactile_left", "tactile_right"), members)):
            if (t + k) % 3:  # two of every three frames arrive before their set completes
                estimator.encode_ahead(name, frame)
        result = estimator.step(*members, tuple(int(s) for s in stamps[t]))
        used += result.encoded_ahead
        progress.append(result.progress)
        events.extend([result.event] if result.event is not None else [])
    assert used >= 2 * episode.num_ticks - 3  # all but the first tick's tactile frames (no background yet)
    np.testing.assert_allclose(np.stack(progress), reference.progress, rtol=0, atol=1e-4)
    assert len(reference.events) > 0
    assert [e.tick for e in events] == [e.tick for e in reference.events]
    assert [e.skill_index for e in events] == [e.skill_index for e in reference.events]


@pytest.mark.slow
def test_efficientnet_tactile_encoder_of_the_no_faf_ablation(sample_episodes, tmp_path) -> None:
    pytest.importorskip("efficientnet_lite_pytorch")
    lite = EncoderConfig(kind="efficientnet_lite0", image_size=(64, 48), freeze=True)
    path = tiny_checkpoint(tmp_path / "ckpt", seed=1, tactile_encoder=lite)
    episode = sample_episodes["lamp_replacement"]
    reference, onnx = _both(path, _eager(builtin_task("lamp_replacement")), episode, tmp_path / "onnx")
    _assert_same(reference, onnx)


def test_shipped_lamp_model_on_its_sample_recording(sample_episodes, tmp_path) -> None:
    path = ROOT / "checkpoints" / "cpu_lamp_replacement"
    reference, onnx = _both(path, builtin_task("lamp_replacement"), sample_episodes["lamp_replacement"],
                            tmp_path / "onnx")
    assert len(reference.events) >= 3  # a trained model: its own detections fill the memory
    _assert_same(reference, onnx)


def test_runtime_runs_the_engine_and_adds_a_graph_per_task(tmp_path) -> None:
    path = tiny_checkpoint(tmp_path / "ckpt")
    runtime = InferenceRuntime.load(path, "lamp_replacement", engine="onnxruntime", onnx_cache_dir=tmp_path / "onnx")
    reference = InferenceRuntime.load(path, "lamp_replacement", engine="torch")
    assert runtime.estimator.engine.name == "onnxruntime" and reference.estimator.engine.name == "torch"
    rng = np.random.default_rng(0)
    for t in range(6):
        frames = [rng.integers(0, 256, (48, 64, 3), dtype=np.uint8) for _ in range(3)]
        stamps = (t * 40_000_000,) * 3
        np.testing.assert_allclose(runtime.process(*frames, stamps).progress,
                                   reference.process(*frames, stamps).progress, atol=1e-4)
    runtime.set_task("blind_cube_search")
    assert [r.name for r in runtime.engine.records][-1] == "fusion_s10_k3"


def test_engine_errors_are_typed(tmp_path, monkeypatch) -> None:
    path = tiny_checkpoint(tmp_path / "ckpt")
    loaded = load_checkpoint(path)
    task = builtin_task("lamp_replacement")
    with pytest.raises(ConfigError, match="engine must be one of"):
        make_engine("tensorrt", loaded.model, path)
    assert make_engine("torch", loaded.model, path) is None  # the estimator's own
    with pytest.raises(ConfigError, match="needs a cache directory"):
        make_engine("onnxruntime", loaded.model)
    engine = make_engine("onnxruntime", loaded.model, path, tmp_path / "onnx")
    with pytest.raises(ConfigError, match="CPU in float32"):
        OnlineEstimator(loaded.model, task, loaded.embeddings_for(task), engine=engine, dtype=torch.bfloat16)
    with pytest.raises(ConfigError, match="precision 'mixed' needs engine: torch"):
        InferenceRuntime.load(path, "lamp_replacement", engine="onnxruntime", precision="mixed")
    monkeypatch.setitem(sys.modules, "onnxruntime", None)  # as if the package were not installed
    with pytest.raises(EngineError, match=r"needs the onnxruntime package .* or set engine: torch"):
        make_engine("onnxruntime", loaded.model, path, tmp_path / "onnx")
