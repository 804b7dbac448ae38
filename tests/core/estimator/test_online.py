"""Tests of the online estimator: token cache, batched fusion, event rule, tracking, perturbation hooks.

Two models are used: the real tiny SkillFormer (encode-once and "the cache equals re-encoding"), and a
scripted stand-in with the same API whose progress is written into the frames' pixels, so a test can
say exactly when an event must fire and inspect what the fusion received.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch
from torch import nn

from skillformer_core.errors import ConfigError, ModelError
from skillformer_core.estimator.memory import EventMemory
from skillformer_core.model import EncoderConfig, ModelConfig, WindowFrames, WindowTokens, build_model
from skillformer_core.estimator.online import OnlineEstimator
from skillformer_core.estimator.perturbations import EventJitter, FrameReversal, MemoryBlackout, SamplingSpeed, TactileBlackout
from skillformer_core.tasks import builtin_task
from skillformer_core.estimator.windows import window_indices

LAMP = builtin_task("lamp_replacement")  # 5 skills, K = 1
# 10 skills, K = 3, conditional inspections; the paper's event rule alone (the shipped file adds the plateau
# rule and an entry guard)
BLIND = dataclasses.replace(builtin_task("blind_cube_search"), plateau_level=None, entry_guard_ticks=None,
                            confirm_level=None)
W, H = 64, 48


def tiny_config(**changes) -> ModelConfig:
    enc = EncoderConfig(channels=(8, 8, 8, 8))
    base = ModelConfig(d_model=16, n_heads=2, n_layers=1, ff_mult=2, dropout=0.0, rgb_horizon=2, rgb_stride=3,
                       tactile_horizon=3, tactile_stride=2, rgb_encoder=enc, tactile_encoder=enc)
    return dataclasses.replace(base, **changes)


# ------------------------------------------------------------------------------ scripted stand-in

class ScriptedModel(nn.Module):
    """Same API as the model package. RGB pixel (row 0, col s, red) carries the progress of skill s;
    pixel (row 1, col 0, green) of every frame carries its tick, so windows can be read back."""

    def __init__(self, config: ModelConfig, num_skills: int) -> None:
        super().__init__()
        self.config = config
        self.num_skills = num_skills
        self.anchor = nn.Parameter(torch.zeros(1))  # something for .to() to move
        self.rgb_frames = 0
        self.tactile_frames = 0
        self.fuse_calls: list[tuple[WindowTokens, WindowTokens | None, int]] = []

    def _tick_of(self, frames: torch.Tensor) -> torch.Tensor:
        return torch.round(frames[:, 1, 1, 0] * 255.0)  # (N,)

    def encode_rgb(self, frames: torch.Tensor) -> torch.Tensor:
        self.rgb_frames += frames.shape[0]
        tokens = torch.zeros(frames.shape[0], self.config.d_model)
        s = self.num_skills
        tokens[:, :s] = torch.round(frames[:, 0, 0, :s] * 255.0) / 127.5 - 1.0  # (N, S) progress in [-1, 1]
        tokens[:, s] = self._tick_of(frames)
        return tokens

    def encode_tactile(self, frames: torch.Tensor) -> torch.Tensor:
        self.tactile_frames += frames.shape[0]
        tokens = torch.zeros(frames.shape[0], self.config.d_model)
        tokens[:, 0] = self._tick_of(frames)
        tokens[:, 1] = frames[:, :, 2:, :].mean(dim=(1, 2, 3))  # brightness away from the marker pixels
        return tokens

    def fuse(self, current: WindowTokens, memory: WindowTokens | None, skill_embedding: torch.Tensor) -> torch.Tensor:
        copy = lambda w: None if w is None else WindowTokens(*(None if t is None else t.clone() for t in  # noqa: E731
                                                               (w.rgb, w.tactile_left, w.tactile_right)))
        self.fuse_calls.append((copy(current), copy(memory), skill_embedding.shape[0]))
        newest = current.rgb[:, -1, : self.num_skills]  # (1, S)
        return (newest * skill_embedding).sum(dim=-1)  # (S,), one-hot skill embeddings pick skill s


def encode_pixel(value: float) -> int:
    return int(round((value + 1.0) * 127.5))


def frames_for(tick: int, progress: dict[int, float] | None = None, num_skills: int = 5):
    rgb = np.full((H, W, 3), 127, dtype=np.uint8)
    for s in range(num_skills):
        rgb[0, s, 0] = encode_pixel((progress or {}).get(s, 0.0))
    rgb[1, 0, 1] = tick
    left = np.full((H, W, 3), 90, dtype=np.uint8)
    right = np.full((H, W, 3), 160, dtype=np.uint8)
    left[1, 0, 1] = right[1, 0, 1] = tick
    return rgb, left, right


def scripted(task=LAMP, **config_changes) -> tuple[OnlineEstimator, ScriptedModel]:
    model = ScriptedModel(tiny_config(**config_changes), task.num_skills)
    estimator = OnlineEstimator(model, task, torch.eye(task.num_skills))
    return estimator, model


def run(estimator, schedule: dict[int, dict[int, float]], num_ticks: int, num_skills: int = 5, oracle=None):
    results = []
    for t in range(num_ticks):
        rgb, left, right = frames_for(t, schedule.get(t), num_skills)
        stamp = 1_000_000_000 + t * 40_000_000
        results.append(estimator.step(rgb, left, right, (stamp - 3_000_000, stamp - 1_000_000, stamp),
                                      oracle_active=None if oracle is None else oracle[t]))
    return results


# ------------------------------------------------------------------------------ real tiny model

def random_episode(num_ticks: int, seed: int = 0):
    rng = np.random.default_rng(seed)
    return (rng.integers(0, 256, (num_ticks, H, W, 3), dtype=np.uint8),
            rng.integers(0, 256, (num_ticks, H, W, 3), dtype=np.uint8),
            rng.integers(0, 256, (num_ticks, H, W, 3), dtype=np.uint8))


def test_each_frame_is_encoded_exactly_once_and_one_fuse_per_tick() -> None:
    torch.manual_seed(0)
    model = build_model(tiny_config())
    counts = {"rgb": 0, "tactile": 0, "fuse": 0, "fuse_batch": []}
    encode_rgb, encode_tactile, fuse = model.encode_rgb, model.encode_tactile, model.fuse

    def counting_rgb(frames):
        counts["rgb"] += frames.shape[0]
        return encode_rgb(frames)

    def counting_tactile(frames, **kw):
        counts["tactile"] += frames.shape[0]
        return encode_tactile(frames, **kw)

    def counting_fuse(current, memory, emb):
        counts["fuse"] += 1
        counts["fuse_batch"].append(emb.shape[0])
        return fuse(current, memory, emb)

    model.encode_rgb, model.encode_tactile, model.fuse = counting_rgb, counting_tactile, counting_fuse
    estimator = OnlineEstimator(model, LAMP, torch.randn(LAMP.num_skills, 384))
    rgb, left, right = random_episode(9)
    for t in range(9):
        estimator.step(rgb[t], left[t], right[t], (t, t, t))
    assert counts["rgb"] == 9 and counts["tactile"] == 18 and counts["fuse"] == 9
    assert counts["fuse_batch"] == [LAMP.num_skills] * 9


def test_token_cache_equals_reencoding_and_batched_equals_per_skill_fuse() -> None:
    torch.manual_seed(1)
    config = tiny_config()
    model = build_model(config).eval()
    embeddings = torch.randn(BLIND.num_skills, 384)
    estimator = OnlineEstimator(model, BLIND, embeddings)
    rgb, left, right = random_episode(12, seed=3)
    to_t = lambda a: torch.from_numpy(a).permute(0, 3, 1, 2).float() / 255.0  # noqa: E731  (N, 3, H, W)
    for t in range(12):
        result = estimator.step(rgb[t], left[t], right[t], (t, t, t))
        assert result.event is None  # an untrained model stays far below every threshold
        rgb_idx = window_indices(t, config.rgb_horizon, config.rgb_stride)
        tac_idx = window_indices(t, config.tactile_horizon, config.tactile_stride)
        frames = WindowFrames(rgb=to_t(rgb[rgb_idx])[None], tactile_left=to_t(left[tac_idx])[None],
                              tactile_right=to_t(right[tac_idx])[None])
        with torch.no_grad():
            tokens = model.encode_window(frames)
            memory = EventMemory(BLIND.memory_slots).tokens(like=tokens)
            expected = [float(model.fuse(tokens, memory, embeddings[s : s + 1])) for s in range(BLIND.num_skills)]
        np.testing.assert_allclose(result.progress, expected, atol=2e-5)
        assert result.progress.dtype == np.float32 and result.progress.shape == (BLIND.num_skills,)


def test_frames_at_another_size_are_resized_like_the_exporter() -> None:
    from skillformer_core.images import resize

    torch.manual_seed(2)
    model = build_model(tiny_config())
    embeddings = torch.randn(LAMP.num_skills, 384)
    big = random_episode(3, seed=5)
    small = [np.stack([resize(f, (W, H)) for f in stream]) for stream in big]
    big_rgb = np.stack([np.kron(f, np.ones((2, 2, 1), dtype=np.uint8)) for f in big[0]])  # (T, 96, 128, 3)
    a = OnlineEstimator(model, LAMP, embeddings)
    b = OnlineEstimator(model, LAMP, embeddings)
    for t in range(3):
        ra = a.step(big_rgb[t], big[1][t], big[2][t], (t, t, t))
        rb = b.step(resize(big_rgb[t], (W, H)), small[1][t], small[2][t], (t, t, t))
        np.testing.assert_array_equal(ra.progress, rb.progress)


def test_vision_only_model_never_encodes_tactile() -> None:
    torch.manual_seed(0)
    model = build_model(tiny_config(use_tactile=False))
    estimator = OnlineEstimator(model, LAMP, torch.randn(LAMP.num_skills, 384))
    rgb, left, right = random_episode(4)
    for t in range(4):
        assert estimator.step(rgb[t], left[t], right[t], (t, t, t)).progress.shape == (5,)


def test_film_model_runs_without_memory() -> None:
    torch.manual_seed(0)
    model = build_model(tiny_config(fusion="film", use_memory=False))
    estimator = OnlineEstimator(model, LAMP, torch.randn(LAMP.num_skills, 384))
    assert estimator.memory.capacity == 0
    rgb, left, right = random_episode(3)
    for t in range(3):
        assert estimator.step(rgb[t], left[t], right[t], (t, t, t)).memory_size == 0


# ------------------------------------------------------------------------------ event rule (scripted)

def test_windows_follow_window_indices_with_clamping() -> None:
    estimator, model = scripted()
    run(estimator, {}, 8)
    for t, (current, _, _) in enumerate(model.fuse_calls):
        rgb_ticks = current.rgb[0, :, LAMP.num_skills].tolist()
        tac_ticks = current.tactile_left[0, :, 0].tolist()
        assert rgb_ticks == window_indices(t, 2, 3).tolist()
        assert tac_ticks == window_indices(t, 3, 2).tolist()
        assert current.tactile_right[0, :, 0].tolist() == tac_ticks


def test_event_fires_on_threshold_and_memory_grows_at_the_next_tick() -> None:
    estimator, model = scripted()
    # reach bulb (continuous, tau 0.95): 0.94 at tick 3 is not an event, 1.0 at tick 5 is.
    results = run(estimator, {3: {0: 0.94}, 5: {0: 1.0}, 6: {0: 1.0}}, 8)
    events = [r.event for r in results if r.event is not None]
    assert len(events) == 1
    event = events[0]
    assert (event.tick, event.skill, event.outcome, event.next_skill) == (5, "reach bulb", 1, "grasp bulb")
    assert event.progress == pytest.approx(1.0) and event.threshold == 0.95
    assert event.memory_slot == 0 and event.memory_size == 1 and event.retained_tick == 5
    assert event.stamp_ns == 1_000_000_000 + 5 * 40_000_000
    # Window span: the oldest member of any modality is the left tactile frame of tick 1 (tactile
    # window [1, 3, 5]; the RGB window [2, 5] starts later).
    assert event.window_start_ns == 1_000_000_000 + 1 * 40_000_000 - 1_000_000
    assert event.window_end_ns == event.stamp_ns
    assert [r.memory_size for r in results] == [0, 0, 0, 0, 0, 0, 1, 1]
    assert [r.active_skill_index for r in results] == [0] * 6 + [1, 1]
    # Detection at t=5 used M_5 (empty); t=6 sees the window ending at 5.
    mem5, mem6 = model.fuse_calls[5][1], model.fuse_calls[6][1]
    assert not mem5.rgb.any()
    assert mem6.rgb[0, 0, :, LAMP.num_skills].tolist() == window_indices(5, 2, 3).tolist()
    assert mem6.tactile_left[0, 0, :, 0].tolist() == window_indices(5, 3, 2).tolist()


def test_only_the_active_skill_triggers_events() -> None:
    estimator, _ = scripted()
    results = run(estimator, {2: {3: 1.0, 4: 1.0}}, 4)  # align / twist high while reach bulb is active
    assert all(r.event is None for r in results)
    np.testing.assert_allclose(results[2].progress[3:], [1.0, 1.0])


def test_discrete_threshold_and_task_end() -> None:
    estimator, _ = scripted()
    estimator.set_active("twist bulb")
    assert LAMP.skill("twist bulb").event_threshold == 0.4  # lamp's task file (the paper: 0.25)
    results = run(estimator, {1: {4: 0.45}}, 3)
    assert results[0].active_source == "planner"
    event = results[1].event
    assert event is not None and event.skill == "twist bulb" and event.next_skill is None
    assert event.source == "planner"
    assert results[2].active_skill_index == -1 and results[2].active_source == "tracker"


def test_conditional_outcome_sign_picks_the_branch_and_lastk() -> None:
    estimator, model = scripted(BLIND)
    schedule = {1: {0: 1.0}, 3: {1: -0.5}, 5: {2: 1.0}, 7: {3: 1.0}, 9: {4: 0.6}}
    results = run(estimator, schedule, 11, num_skills=10)
    events = [r.event for r in results if r.event is not None]
    assert [(e.skill, e.outcome, e.next_skill) for e in events] == [
        ("reach box 1", 1, "inspect box 1"),
        ("inspect box 1", -1, "withdraw box 1"),
        ("withdraw box 1", 1, "reach box 2"),
        ("reach box 2", 1, "inspect box 2"),
        ("inspect box 2", 1, "reach puzzle box"),
    ]
    assert [e.memory_slot for e in events] == [0, 1, 2, 2, 2]
    assert [e.tick for e in estimator.memory.events] == [5, 7, 9]
    assert results[10].active_skill_index == BLIND.index("reach puzzle box")
    memory = model.fuse_calls[10][1]
    assert memory.rgb.shape == (1, 3, 2, 16)
    assert [memory.rgb[0, k, -1, 10].item() for k in range(3)] == [5.0, 7.0, 9.0]


def test_a_held_inspection_is_announced_at_its_confirmation_with_the_window_of_its_event() -> None:
    task = dataclasses.replace(BLIND, confirm_level=0.8, confirm_ticks=4)
    inspect = task.index("inspect box 1")
    estimator, model = scripted(task)
    # reach box 1 ends at 1; inspect box 1 crosses 0.25 at 3 (failure), reads -0.9 at 5.
    results = run(estimator, {1: {0: 1.0}, 3: {inspect: -0.5}, 4: {inspect: -0.6}, 5: {inspect: -0.9}}, 7,
                  num_skills=10)
    events = [r.event for r in results if r.event is not None]
    assert [(e.skill, e.tick, e.retained_tick, e.outcome, e.next_skill) for e in events] == [
        ("reach box 1", 1, 1, 1, "inspect box 1"), ("inspect box 1", 5, 3, -1, "withdraw box 1")]
    assert events[1].progress == pytest.approx(-0.9, abs=0.01) and events[1].memory_slot == 1
    # The window entered the memory at 3 (seen from 4 on); the tracker stayed in the skill until 5.
    assert [r.memory_size for r in results] == [0, 0, 1, 1, 2, 2, 2]
    assert [r.active_skill_index for r in results[2:]] == [inspect] * 4 + [task.index("withdraw box 1")]
    assert [m.tick for m in estimator.memory.events] == [1, 3]
    assert model.fuse_calls[4][1].rgb[0, 1, -1, 10].item() == 3.0

    # Confirmed the other way: the outcome is the confirming tick's, and so is the window.
    estimator.reset()
    results = run(estimator, {1: {0: 1.0}, 3: {inspect: -0.5}, 4: {inspect: 0.95}}, 6, num_skills=10)
    events = [r.event for r in results if r.event is not None]
    assert [(e.tick, e.retained_tick, e.outcome, e.next_skill) for e in events[1:]] == [
        (4, 4, 1, "reach puzzle box")]
    assert [(m.tick, m.outcome) for m in estimator.memory.events] == [(1, 1), (4, 1)]

    # Never confirmed: announced with the outcome of its event confirm_ticks ticks later.
    estimator.reset()
    results = run(estimator, {1: {0: 1.0}, 3: {inspect: -0.5}}, 9, num_skills=10)
    events = [r.event for r in results if r.event is not None]
    assert [(e.tick, e.retained_tick, e.outcome) for e in events[1:]] == [(7, 3, -1)]
    assert results[8].active_skill_index == task.index("withdraw box 1")


def test_reset_clears_memory_tracker_and_tick() -> None:
    estimator, model = scripted()
    run(estimator, {1: {0: 1.0}}, 3)
    assert len(estimator.memory) == 1 and estimator.tracker.active_index == 1 and estimator.tick == 3
    estimator.reset()
    assert len(estimator.memory) == 0 and estimator.tracker.active_index == 0 and estimator.tick == 0
    results = run(estimator, {}, 1)
    assert results[0].tick == 0 and results[0].memory_size == 0
    # The ring buffers restart too: the first window is the new frame repeated.
    assert model.fuse_calls[-1][0].rgb[0, :, 5].tolist() == [0.0, 0.0]
    estimator.reset("align bulb")
    assert estimator.tracker.active_name == "align bulb"


def test_oracle_mode_fires_once_per_annotated_run() -> None:
    model = ScriptedModel(tiny_config(), LAMP.num_skills)
    estimator = OnlineEstimator(model, LAMP, torch.eye(5), active_source="oracle")
    oracle = [0, 0, 0, 0, -1, 1, 1]
    results = run(estimator, {1: {0: 1.0}, 2: {0: 1.0}, 4: {0: 1.0}, 6: {1: 1.0}}, 7, oracle=oracle)
    ticks = [r.tick for r in results if r.event is not None]
    assert ticks == [1, 6]  # tick 2: same run already fired; tick 4: no annotated skill
    assert results[1].event.source == "oracle" and results[1].event.next_skill == "grasp bulb"
    assert [r.active_skill_index for r in results] == oracle
    with pytest.raises(ModelError, match="oracle_active"):
        estimator.step(*frames_for(7), (10**10,) * 3)


# ------------------------------------------------------------------------------ perturbation hooks

def test_memory_blackout_hides_memory_but_keeps_events() -> None:
    estimator, model = scripted()
    estimator.reset(perturbation=MemoryBlackout())
    results = run(estimator, {1: {0: 1.0}}, 3)
    assert results[1].event is not None and len(estimator.memory) == 1 and results[2].memory_size == 1
    assert not model.fuse_calls[2][1].rgb.any()


def test_event_jitter_earlier_retains_an_older_window() -> None:
    estimator, model = scripted()
    estimator.reset(perturbation=EventJitter(-5))
    results = run(estimator, {8: {0: 1.0}}, 10)
    event = results[8].event
    assert event.retained_tick == 3 and event.memory_slot == 0
    assert model.fuse_calls[9][1].rgb[0, 0, :, 5].tolist() == window_indices(3, 2, 3).tolist()
    estimator.reset(perturbation=EventJitter(-5))
    early = run(estimator, {2: {0: 1.0}}, 3)
    assert early[2].event.retained_tick == 0  # clamped at the episode start


def test_event_jitter_later_delays_the_insertion() -> None:
    estimator, model = scripted()
    estimator.reset(perturbation=EventJitter(5))
    results = run(estimator, {2: {0: 1.0}}, 10)
    event = results[2].event
    assert event.retained_tick == 7 and event.memory_slot is None and event.memory_size == 0
    assert results[3].active_skill_index == 1  # the tracker advances at detection
    assert [r.memory_size for r in results] == [0] * 8 + [1, 1]
    assert model.fuse_calls[8][1].rgb[0, 0, -1, 5].item() == 7.0


def test_speed_and_reversal_change_the_windows() -> None:
    estimator, model = scripted()
    estimator.reset(perturbation=SamplingSpeed(2.0))
    run(estimator, {}, 14)
    assert model.fuse_calls[-1][0].rgb[0, :, 5].tolist() == window_indices(13, 2, 6).tolist()
    assert model.fuse_calls[-1][0].tactile_left[0, :, 0].tolist() == window_indices(13, 3, 4).tolist()
    estimator.reset(perturbation=FrameReversal())
    run(estimator, {}, 10)
    assert model.fuse_calls[-1][0].tactile_left[0, :, 0].tolist() == window_indices(9, 3, 2)[::-1].tolist()
    estimator.reset()  # back to clean
    run(estimator, {}, 10)
    assert model.fuse_calls[-1][0].tactile_left[0, :, 0].tolist() == window_indices(9, 3, 2).tolist()


def test_tactile_blackout_reaches_the_encoder() -> None:
    estimator, model = scripted()
    estimator.reset(perturbation=TactileBlackout())
    run(estimator, {}, 2)
    assert model.fuse_calls[-1][0].tactile_left[0, :, 1].abs().max().item() == 0.0
    estimator.reset()
    run(estimator, {}, 2)
    assert model.fuse_calls[-1][0].tactile_left[0, -1, 1].item() == pytest.approx(90 / 255, abs=1e-3)


# ------------------------------------------------------------------------------ validation

def test_invalid_configuration_and_inputs() -> None:
    model = ScriptedModel(tiny_config(), 5)
    with pytest.raises(ModelError, match="rows"):
        OnlineEstimator(model, LAMP, torch.eye(4))
    with pytest.raises(ConfigError, match="memory_slots"):
        OnlineEstimator(model, LAMP, torch.eye(5), memory_capacity=4)
    with pytest.raises(ConfigError, match="active_source"):
        OnlineEstimator(model, LAMP, torch.eye(5), active_source="magic")
    no_memory = ScriptedModel(tiny_config(use_memory=False), 5)
    assert OnlineEstimator(no_memory, LAMP, torch.eye(5)).memory.capacity == 0
    with pytest.raises(ConfigError, match="no event memory"):
        OnlineEstimator(no_memory, LAMP, torch.eye(5), memory_capacity=1)
    estimator = OnlineEstimator(model, LAMP, torch.eye(5))
    rgb, left, right = frames_for(0)
    estimator.step(rgb, left, right, (100, 100, 100))
    with pytest.raises(ModelError, match="older"):
        estimator.step(rgb, left, right, (50, 50, 50))
    with pytest.raises(ModelError, match="3 stamps"):
        estimator.step(rgb, left, right, (200, 200))
    from skillformer_core.errors import ImageError
    with pytest.raises(ImageError, match="tactile_left"):
        estimator.step(rgb, left[..., :2], right, (300, 300, 300))


@pytest.mark.parametrize("fusion", ["attention", "film"])
def test_mixed_precision_runs_encoders_in_fp32_and_fusion_in_bf16(fusion: str) -> None:
    from skillformer_core.estimator.online import precision_dtypes

    torch.manual_seed(4)
    config = tiny_config(fusion=fusion, use_memory=fusion == "attention")
    reference = build_model(config).eval()
    mixed_model = build_model(config).eval()
    mixed_model.load_state_dict(reference.state_dict())
    embeddings = torch.randn(BLIND.num_skills, 384)
    fp32 = OnlineEstimator(reference, BLIND, embeddings)
    fusion_dtype, encoder_dtype = precision_dtypes("mixed")
    mixed = OnlineEstimator(mixed_model, BLIND, embeddings, dtype=fusion_dtype, encoder_dtype=encoder_dtype)
    assert all(p.dtype == torch.float32 for p in mixed_model.rgb_encoder.parameters())
    assert all(p.dtype == torch.float32 for p in mixed_model.tactile_proj.parameters())
    assert mixed_model.skill_proj.weight.dtype == torch.bfloat16
    rgb, left, right = random_episode(10, seed=5)
    for t in range(10):
        a = fp32.step(rgb[t], left[t], right[t], (t, t, t))
        b = mixed.step(rgb[t], left[t], right[t], (t, t, t))
        assert b.progress.dtype == np.float32
        np.testing.assert_allclose(b.progress, a.progress, atol=3e-2)  # bf16 fusion: ~3 significant digits
    assert mixed._rings["rgb"].tokens.dtype == torch.bfloat16  # the cache holds fusion-precision tokens
    with pytest.raises(ConfigError, match="precision must be one of fp32, bf16, mixed"):
        precision_dtypes("fp16")


def test_background_subtracting_tactile_encoder_uses_the_episode_first_frames() -> None:
    torch.manual_seed(2)
    enc = EncoderConfig(channels=(8, 8, 8, 8), background_subtraction=True)
    config = tiny_config(tactile_encoder=enc)
    model = build_model(config).eval()
    assert model.tactile_needs_background
    embeddings = torch.randn(LAMP.num_skills, 384)
    estimator = OnlineEstimator(model, LAMP, embeddings)
    rgb, left, right = random_episode(8, seed=4)
    to_t = lambda a: torch.from_numpy(a).permute(0, 3, 1, 2).float() / 255.0  # noqa: E731  (N, 3, H, W)
    for episode in range(2):  # a reset takes the new episode's first frames as backgrounds
        if episode:
            estimator.reset()
            left, right = left[::-1].copy(), right[::-1].copy()
        for t in range(8):
            result = estimator.step(rgb[t], left[t], right[t], (t, t, t))
        tac_idx = window_indices(7, config.tactile_horizon, config.tactile_stride)
        rgb_idx = window_indices(7, config.rgb_horizon, config.rgb_stride)
        frames = WindowFrames(rgb=to_t(rgb[rgb_idx])[None], tactile_left=to_t(left[tac_idx])[None],
                              tactile_right=to_t(right[tac_idx])[None])
        with torch.no_grad():
            tokens = model.encode_window(frames, background_left=to_t(left[:1]), background_right=to_t(right[:1]))
            memory = EventMemory(LAMP.memory_slots).tokens(like=tokens)
            expected = model.fuse(tokens, memory, embeddings).numpy()
            other = model.encode_window(frames, background_left=to_t(left[3:4]), background_right=to_t(right[3:4]))
        np.testing.assert_allclose(result.progress, expected, atol=2e-5)
        assert not torch.allclose(other.tactile_left, tokens.tactile_left)  # the background matters


# ------------------------------------------------------------------------------ missed-event recovery

def test_successor_evidence_recovers_a_stalled_tracker_and_marks_the_event() -> None:
    task = dataclasses.replace(BLIND, successor_evidence=0.6, successor_ticks=2)
    # reach box 1 plateaus at 0.9 (< 0.95: the paper's rule never fires); inspect box 1 ends (-0.3,
    # past its 0.25 threshold) on ticks 4-6.
    schedule = {t: {0: 0.9} for t in range(1, 8)}
    for t in (4, 5, 6):
        schedule[t][1] = -0.3
    estimator, model = scripted(task)
    results = run(estimator, schedule, 8, num_skills=10)
    events = [r.event for r in results if r.event is not None]
    assert [(e.tick, e.skill, e.outcome, e.trigger, e.next_skill) for e in events] == [
        (5, "reach box 1", 1, "successor", "inspect box 1"),  # two ticks of evidence: 4 and 5
        (6, "inspect box 1", -1, "threshold", "withdraw box 1"),  # then the paper's rule, next tick
    ]
    recovered = events[0]
    assert recovered.progress == pytest.approx(0.9, abs=1e-2) and recovered.threshold == 0.95
    assert recovered.to_dict()["trigger"] == "successor" and recovered.retained_tick == 5
    assert [r.memory_size for r in results] == [0] * 6 + [1, 2]  # the recovered window is retained too
    # The same schedule under the paper's rule stalls at reach box 1; oracle mode never recovers.
    paper, _ = scripted(BLIND)
    stalled = run(paper, schedule, 8, num_skills=10)
    assert all(r.event is None for r in stalled) and [r.active_skill_index for r in stalled] == [0] * 8
    oracle = OnlineEstimator(ScriptedModel(tiny_config(), 10), task, torch.eye(10), active_source="oracle")
    oracle_events = [r.event for r in run(oracle, schedule, 8, num_skills=10, oracle=[0] * 8) if r.event]
    assert oracle_events == []


def test_entry_guard_waits_for_a_discrete_skill_to_cross_its_threshold() -> None:
    """Align bulb's prediction spikes to 0.5 as the tracker enters it (tick 3): the paper's rule ends it at
    once; with the entry guard its event waits for the real crossing (down to 0.1, up to 0.4 at tick 7),
    and a prediction that never falls back fires once the guard's ticks have passed."""
    def schedule(align: dict[int, float]) -> dict[int, dict[int, float]]:
        steps = {0: {0: 0.96}, 1: {1: 0.96}, 2: {2: 0.96}}  # reach bulb, grasp bulb, reach lamp socket end
        return steps | {t: {3: v} for t, v in align.items()}

    spike = schedule({3: 0.5, 4: 0.5, 5: 0.1, 6: 0.1, 7: 0.4, 8: 0.4})
    flat = schedule({t: 0.5 for t in range(3, 9)})

    def align_event(task, sched):
        estimator, _ = scripted(task)
        events = [r.event for r in run(estimator, sched, 9) if r.event is not None]
        return [(e.tick, e.trigger) for e in events if e.skill == "align bulb"]

    plain = dataclasses.replace(LAMP, successor_evidence=None, plateau_level=None, entry_guard_ticks=None)
    assert align_event(plain, spike) == [(3, "threshold")]
    guarded = dataclasses.replace(plain, entry_guard_ticks=10)
    assert align_event(guarded, spike) == [(7, "threshold")]
    assert align_event(dataclasses.replace(plain, entry_guard_ticks=2), flat) == [(5, "threshold")]
    # oracle mode is the paper's protocol: the guard is a tracker setting only
    oracle = OnlineEstimator(ScriptedModel(tiny_config(), 5), guarded, torch.eye(5), active_source="oracle")
    events = [r.event for r in run(oracle, spike, 9, oracle=[0, 1, 2] + [3] * 6) if r.event is not None]
    assert [(e.tick, e.skill) for e in events][-1] == (3, "align bulb")


# ------------------------------------------------------------------------------ frames encoded ahead

def _ahead_pattern(t: int) -> tuple[bool, bool, bool]:
    """Which members of tick ``t`` arrive before its set completes: every combination appears."""
    return ((t % 2 == 0), (t % 3 != 1), (t % 4 in (0, 3)))


@pytest.mark.parametrize("background", [False, True], ids=["plain", "background_subtraction"])
def test_frames_encoded_ahead_give_the_ticks_own_progress(background: bool) -> None:
    """encode_ahead tokens are the tick's own to float rounding, for any subset of members; a
    background-subtracting encoder encodes no tactile frame ahead before the episode's first tick."""
    torch.manual_seed(5)
    enc = EncoderConfig(channels=(8, 8, 8, 8), background_subtraction=background)
    model = build_model(tiny_config(tactile_encoder=enc)).eval()
    embeddings = torch.randn(BLIND.num_skills, 384)
    plain = OnlineEstimator(model, BLIND, embeddings)
    ahead = OnlineEstimator(model, BLIND, embeddings)
    rgb, left, right = random_episode(14, seed=6)
    used = []
    for t in range(14):
        expected = plain.step(rgb[t], left[t], right[t], (t, t, t))
        members = (rgb[t], left[t], right[t])
        done = [ahead.encode_ahead(name, frame) if early else False
                for name, frame, early in zip(("rgb", "tactile_left", "tactile_right"), members, _ahead_pattern(t))]
        if t == 0:
            assert done[1:] == [not background and e for e in _ahead_pattern(0)[1:]]
        result = ahead.step(*members, (t, t, t))
        assert result.encoded_ahead == sum(done)
        used.append(result.encoded_ahead)
        np.testing.assert_allclose(result.progress, expected.progress, atol=1e-5)
    assert sum(used) >= 14  # the tokens encoded ahead were the ones used


def test_a_frame_encoded_ahead_is_used_only_for_that_very_array_and_not_after_a_reset() -> None:
    torch.manual_seed(7)
    model = build_model(tiny_config()).eval()
    counts = {"rgb": 0}
    encode_rgb = model.encode_rgb

    def counting_rgb(frames):
        counts["rgb"] += frames.shape[0]
        return encode_rgb(frames)

    model.encode_rgb = counting_rgb
    estimator = OnlineEstimator(model, LAMP, torch.randn(LAMP.num_skills, 384))
    rgb, left, right = random_episode(4, seed=8)
    assert estimator.encode_ahead("rgb", rgb[0]) and counts["rgb"] == 1
    # An equal copy is another frame: encoded again (the cache keys on the object the caller passed).
    assert estimator.step(rgb[0].copy(), left[0], right[0], (0, 0, 0)).encoded_ahead == 0 and counts["rgb"] == 2
    frame = rgb[1].copy()
    assert estimator.encode_ahead("rgb", frame)
    assert estimator.step(frame, left[1], right[1], (1, 1, 1)).encoded_ahead == 1 and counts["rgb"] == 3
    # A held set's repeated tick passes the same array again: still no second encoding.
    assert estimator.step(frame, left[1], right[1], (2, 2, 2)).encoded_ahead == 1 and counts["rgb"] == 3
    frame = rgb[2].copy()
    assert estimator.encode_ahead("rgb", frame)
    estimator.reset()  # a new episode forgets what was encoded ahead
    assert estimator.step(frame, left[2], right[2], (3, 3, 3)).encoded_ahead == 0 and counts["rgb"] == 5
    # Only the last AHEAD_PER_STREAM frames of a stream are kept.
    from skillformer_core.estimator.online import AHEAD_PER_STREAM
    frames = [rgb[3].copy() for _ in range(AHEAD_PER_STREAM + 1)]
    for f in frames:
        assert estimator.encode_ahead("rgb", f)
    assert estimator.step(frames[0], left[3], right[3], (4, 4, 4)).encoded_ahead == 0
    assert estimator.step(frames[-1], left[3], right[3], (5, 5, 5)).encoded_ahead == 1


def test_encode_ahead_refuses_what_it_cannot_encode_like_the_tick() -> None:
    torch.manual_seed(9)
    estimator = OnlineEstimator(build_model(tiny_config()).eval(), LAMP, torch.randn(LAMP.num_skills, 384))
    rgb, left, right = random_episode(2, seed=10)
    with pytest.raises(ConfigError, match="stream must be one of"):
        estimator.encode_ahead("depth", rgb[0])
    estimator.reset(perturbation=TactileBlackout())  # evaluation perturbs frames: the tick encodes them itself
    assert not estimator.encode_ahead("rgb", rgb[0])
    estimator.reset()
    assert estimator.encode_ahead("tactile_left", left[0])
    vision = OnlineEstimator(build_model(tiny_config(use_tactile=False)).eval(), LAMP, torch.randn(LAMP.num_skills, 384))
    assert not vision.encode_ahead("tactile_right", right[0]) and vision.encode_ahead("rgb", rgb[0])
    from skillformer_core.errors import ImageError
    with pytest.raises(ImageError):
        estimator.encode_ahead("rgb", np.zeros((4, 4), dtype=np.uint8))


@pytest.mark.parametrize("perturbation", [None, "blur", "flip_swap", "tactile_blackout", "memory_blackout"])
def test_run_episode_encoding_coming_ticks_in_batches_gives_the_tick_by_tick_run(perturbation) -> None:
    """run_episode encodes the frames of ``ahead_ticks`` coming ticks in one call per stream: the same
    progress (to float rounding), events, memory and active skills as tick by tick, under perturbations
    too, with a background-subtracting tactile encoder (its background is the first tick's)."""
    from types import SimpleNamespace

    from skillformer_core.estimator.perturbations import FlipSwap, GaussianBlur
    from skillformer_core.estimator.online import run_episode

    torch.manual_seed(11)
    enc = EncoderConfig(channels=(8, 8, 8, 8), background_subtraction=True)
    model = build_model(tiny_config(tactile_encoder=enc)).eval()
    task = dataclasses.replace(BLIND, skills=tuple(dataclasses.replace(s, event_threshold=0.02) for s in BLIND.skills))
    estimator = OnlineEstimator(model, task, torch.randn(BLIND.num_skills, 384))
    rgb, left, right = random_episode(41, seed=12)
    stamps = np.arange(41, dtype=np.int64)[:, None].repeat(3, axis=1) * 40_000_000
    episode = SimpleNamespace(rgb=rgb, tactile_left=left, tactile_right=right, stamps_ns=stamps, num_ticks=41,
                              active=np.zeros(41, dtype=np.int64), episode="ep")
    chosen = {None: None, "blur": GaussianBlur(5), "flip_swap": FlipSwap(), "tactile_blackout": TactileBlackout(),
              "memory_blackout": MemoryBlackout()}[perturbation]
    tick_by_tick = run_episode(estimator, episode, perturbation=chosen, ahead_ticks=1)
    calls = []
    encode_rgb = estimator.engine.encode_rgb
    estimator.engine.encode_rgb = lambda frames: calls.append(len(frames)) or encode_rgb(frames)
    batched = run_episode(estimator, episode, perturbation=chosen, ahead_ticks=16)
    assert calls == [1, 16, 16, 8]  # tick 0 alone, then the coming ticks in batches: no frame encoded twice
    np.testing.assert_allclose(batched.progress, tick_by_tick.progress, rtol=0, atol=1e-5)
    assert [(e.tick, e.skill_index, e.outcome) for e in batched.events] == \
        [(e.tick, e.skill_index, e.outcome) for e in tick_by_tick.events]
    np.testing.assert_array_equal(batched.active, tick_by_tick.active)
    np.testing.assert_array_equal(batched.memory_size, tick_by_tick.memory_size)
    assert (batched.latency_ms > 0).all()
    if perturbation is None:
        assert len(tick_by_tick.events) > 0  # the memory took part
    with pytest.raises(ConfigError, match="ahead_ticks"):
        run_episode(estimator, episode, ahead_ticks=0)
