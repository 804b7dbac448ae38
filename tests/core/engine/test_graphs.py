"""The modules the onnxruntime engine exports compute what the model computes (torch against torch).

The fusion graph rearranges the state-token computation (first-layer context attention shared by all
skills, a last layer that projects no keys or values): it must equal ``SkillFormer.fuse`` to float
rounding for every layer count, memory size and modality set. The encoder graphs take uint8 frames.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from skillformer_core.engine.graphs import EncoderGraph, FiLMFusionGraph, SkillFormerFusionGraph, stream_names
from skillformer_core.errors import EngineError
from skillformer_core.model import EncoderConfig, WindowTokens, build_model

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))
from factories import tiny_model_config  # noqa: E402

from tests.core.model.builders import random_tokens  # noqa: E402

CONV = dict(kind="conv", image_size=(64, 48), channels=(8, 16), norm_groups=4)
BACKGROUND = EncoderConfig(**CONV, background_subtraction=True)


def make_model(seed: int = 0, **changes):
    """A tiny random model in eval mode (two layers unless told otherwise)."""
    torch.manual_seed(seed)
    return build_model(tiny_model_config(**{"n_layers": 2, **changes})).eval()


def _embeddings(count: int, dim: int = 384, seed: int = 3) -> torch.Tensor:
    e = torch.randn(count, dim, generator=torch.Generator().manual_seed(seed))
    return e / e.norm(dim=1, keepdim=True)


def _inputs(model, slots: int | None, num_skills: int) -> tuple[list[torch.Tensor], WindowTokens,
                                                                 WindowTokens | None]:
    current = random_tokens(model, 1, seed=4, scale=2.0)
    memory = random_tokens(model, 1, slots, seed=5, scale=2.0) if slots is not None else None
    names = stream_names(model.tactile_encoder is not None)
    args = [_embeddings(num_skills)] + [getattr(current, n) for n in names]
    if memory is not None:
        args += [getattr(memory, n) for n in names]
    return args, current, memory


@pytest.mark.parametrize("layers", [1, 2, 3])
@pytest.mark.parametrize("slots", [None, 1, 3])
def test_fusion_graph_equals_fuse(layers: int, slots: int | None) -> None:
    model = make_model(n_layers=layers, output_activation="tanh")
    args, current, memory = _inputs(model, slots, num_skills=5)
    with torch.no_grad():
        expected = model.fuse(current, memory, args[0])
        got = SkillFormerFusionGraph(model, slots).eval()(*args)
    assert got.shape == (5,)
    torch.testing.assert_close(got, expected, rtol=0, atol=2e-6)


@pytest.mark.parametrize("changes", [{"use_tactile": False}, {"use_memory": False}, {"output_activation": "clamp"},
                                     {"n_heads": 4}, {"context_attention": "skill_independent"},
                                     {"context_attention": "skill_independent", "n_layers": 1},
                                     {"context_attention": "skill_independent", "n_layers": 3},
                                     {"context_attention": "skill_independent", "use_memory": False}])
def test_fusion_graph_equals_fuse_for_each_variant(changes: dict) -> None:
    model = make_model(**changes)
    slots = 2 if model.num_slots else None
    args, current, memory = _inputs(model, slots, num_skills=10)
    with torch.no_grad():
        torch.testing.assert_close(SkillFormerFusionGraph(model, slots).eval()(*args),
                                   model.fuse(current, memory, args[0]), rtol=0, atol=2e-6)


def test_fusion_graph_equals_fuse_with_an_open_memory_gate() -> None:
    model = make_model(memory_gate=True)
    with torch.no_grad():
        model.memory_gate.fill_(-0.6)
    args, current, memory = _inputs(model, 2, num_skills=4)
    with torch.no_grad():
        torch.testing.assert_close(SkillFormerFusionGraph(model, 2).eval()(*args),
                                   model.fuse(current, memory, args[0]), rtol=0, atol=2e-6)


def test_fusion_graph_keeps_large_scores_finite() -> None:
    # The per-skill key may dominate every context score: the common maximum keeps exp() in range.
    model = make_model(n_layers=2)
    args, current, memory = _inputs(model, 1, num_skills=3)
    args[0] = args[0] * 400.0  # huge query tokens -> huge first-layer scores
    with torch.no_grad():
        got = SkillFormerFusionGraph(model, 1).eval()(*args)
        expected = model.fuse(current, memory, args[0])
    assert torch.isfinite(got).all()
    torch.testing.assert_close(got, expected, rtol=0, atol=1e-5)


def test_film_graph_equals_fuse() -> None:
    model = make_model(fusion="film")
    args, current, _ = _inputs(model, None, num_skills=4)
    with torch.no_grad():
        torch.testing.assert_close(FiLMFusionGraph(model).eval()(*args), model.fuse(current, None, args[0]))


@pytest.mark.parametrize("tactile", [EncoderConfig(**CONV), BACKGROUND])
def test_encoder_graphs_take_uint8_frames(tactile: EncoderConfig) -> None:
    model = make_model(tactile_encoder=tactile)
    rng = np.random.default_rng(0)
    frames = torch.from_numpy(rng.integers(0, 256, (2, 48, 64, 3), dtype=np.uint8))
    background = torch.from_numpy(rng.integers(0, 256, (2, 48, 64, 3), dtype=np.uint8))
    pixels = frames.permute(0, 3, 1, 2).float().div(255.0)
    with torch.no_grad():
        torch.testing.assert_close(EncoderGraph(model, "rgb")(frames), model.encode_rgb(pixels))
        graph = EncoderGraph(model, "tactile")
        assert graph.needs_background == tactile.background_subtraction
        if graph.needs_background:
            expected = model.encode_tactile(pixels, background=background.permute(0, 3, 1, 2).float().div(255.0))
            torch.testing.assert_close(graph(frames, background), expected)
        else:
            torch.testing.assert_close(graph(frames), model.encode_tactile(pixels))


def test_graphs_refuse_what_they_cannot_compute() -> None:
    with pytest.raises(EngineError, match="no tactile encoder"):
        EncoderGraph(make_model(use_tactile=False), "tactile")
    with pytest.raises(EngineError, match="memory_slots=4 outside 0..3"):
        SkillFormerFusionGraph(make_model(), 4)
    with pytest.raises(EngineError, match="needs a SkillFormer"):
        SkillFormerFusionGraph(make_model(fusion="film"), None)
