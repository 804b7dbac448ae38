"""Training batches hold exactly the windows, memory slots and targets the samples name."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from skillformer_core.recordings.dataset import open_dataset
from skillformer_core.images import resize
from skillformer_core.estimator.memory import memory_schedule
from skillformer_core.model import ModelConfig, WindowFrames, build_model
from skillformer_core.training.batches import FrameSet, SkillFormerStep, WindowBatcher
from skillformer_core.training.feature_cache import FrozenFeatures
from skillformer_core.model.inputs import frames_to_tensor
from skillformer_core.training.frames import gather_unique, unique_refs
from skillformer_core.training.sampler import TickSampler
from skillformer_core.estimator.windows import window_indices

from .conftest import random_embeddings, tiny_model_dict


@pytest.fixture(scope="module")
def episodes(lamp_export: Path):
    return open_dataset(lamp_export, "train")


def _pixels(array: np.ndarray) -> torch.Tensor:
    return frames_to_tensor(np.asarray(array), torch.device("cpu"))


def test_unique_refs_and_gather(episodes) -> None:
    e = np.array([0, 1, 0, 0])
    f = np.array([[3, 4], [3, 3], [4, 5], [3, 3]])  # (4, 2): shared frames must be read once
    refs, inverse = unique_refs(e[:, None, None], f[:, :, None], 2)
    assert inverse.shape == (4, 2, 2)
    assert len(refs) == len(np.unique(refs, axis=0)) == 8  # (ep 0: frames 3,4,5; ep 1: frame 3) x 2 streams
    frames, inv, refs2 = gather_unique(episodes, ("tactile_left", "tactile_right"), e[:, None, None], f[:, :, None],
                                       (16, 12))
    np.testing.assert_array_equal(refs, refs2)
    for b in range(4):
        for j in range(2):
            np.testing.assert_array_equal(frames[inv[b, j, 0]], episodes[e[b]].tactile_left[f[b, j]])
            np.testing.assert_array_equal(frames[inv[b, j, 1]], episodes[e[b]].tactile_right[f[b, j]])
    # Another encoder input size: frames are resized the way the online estimator resizes them.
    resized, inv, _ = gather_unique(episodes, ("rgb",), e[:, None, None], f[:, :, None], (8, 8))
    np.testing.assert_array_equal(resized[inv[2, 1, 0]], resize(np.asarray(episodes[0].rgb[5]), (8, 8)))


def test_batch_windows_memory_and_targets(episodes, lamp) -> None:
    config = ModelConfig.from_dict(tiny_model_dict())
    capacity = 2
    batcher = WindowBatcher(episodes, config, capacity, torch.device("cpu"), needs_background=False)
    events = [[5, 12, 20], [8], []]
    schedules = [memory_schedule(ev, ep.num_ticks, capacity) for ev, ep in zip(events, episodes)]
    samples = TickSampler([np.asarray(ep.active) for ep in episodes], lamp.num_skills, 0.8).sample(
        24, np.random.default_rng(1))
    batch = batcher.build(samples, schedules)
    for b, (e, t, k) in enumerate(zip(samples.episode, samples.tick, samples.skill)):
        ep = episodes[e]
        rgb_window = window_indices(int(t), config.rgb_horizon, config.rgb_stride)
        tac_window = window_indices(int(t), config.tactile_horizon, config.tactile_stride)
        torch.testing.assert_close(batch.rgb.frames[batch.rgb_index[b]], _pixels(ep.rgb[rgb_window]), rtol=0, atol=0)
        torch.testing.assert_close(batch.tactile.frames[batch.tactile_index[b, :, 0]],
                                   _pixels(ep.tactile_left[tac_window]), rtol=0, atol=0)
        torch.testing.assert_close(batch.tactile.frames[batch.tactile_index[b, :, 1]],
                                   _pixels(ep.tactile_right[tac_window]), rtol=0, atol=0)
        assert batch.target[b].item() == pytest.approx(float(ep.targets[t, k]))
        usable = [x for x in events[e] if x < t][-capacity:]
        for slot in range(capacity):
            index = batch.memory_rgb_index[b, slot]
            if slot >= len(usable):
                assert (index == -1).all() and (batch.memory_tactile_index[b, slot] == -1).all()
                continue
            window = window_indices(usable[slot], config.rgb_horizon, config.rgb_stride)
            torch.testing.assert_close(batch.memory_rgb.frames[index], _pixels(ep.rgb[window]), rtol=0, atol=0)
            tac = window_indices(usable[slot], config.tactile_horizon, config.tactile_stride)
            torch.testing.assert_close(batch.memory_tactile.frames[batch.memory_tactile_index[b, slot, :, 1]],
                                       _pixels(ep.tactile_right[tac]), rtol=0, atol=0)
    # Each distinct (episode, frame) is read and encoded once.
    distinct = {(int(e), int(f)) for e, t in zip(samples.episode, samples.tick)
                for f in window_indices(int(t), config.rgb_horizon, config.rgb_stride)}
    assert batch.rgb.size == len(distinct) < batch.rgb_index.numel()


def _tiny_setup(episodes, capacity: int, events: list[list[int]], **model_changes):
    """A seeded tiny eval-mode model, its batcher with ``capacity`` slots, and the memory schedules of ``events``."""
    torch.manual_seed(0)
    config = ModelConfig.from_dict(tiny_model_dict(dropout=0.0, **model_changes))
    model = build_model(config).eval()
    batcher = WindowBatcher(episodes, config, capacity, torch.device("cpu"), needs_background=False)
    schedules = [memory_schedule(ev, ep.num_ticks, capacity) for ev, ep in zip(events, episodes)]
    return model, batcher, schedules


def test_step_equals_the_models_own_forward(episodes, lamp) -> None:
    """The batched unique-frame encoding + gathers give what SkillFormer.forward gives on window frames."""
    capacity = 2
    model, batcher, schedules = _tiny_setup(episodes, capacity, [[5, 12, 20], [8], [3]])
    samples = TickSampler([np.asarray(ep.active) for ep in episodes], lamp.num_skills, 0.8).sample(
        10, np.random.default_rng(2))
    embeddings = random_embeddings(lamp).embeddings[torch.from_numpy(samples.skill)]
    with torch.no_grad():
        ours = SkillFormerStep(model, capacity, memory_grad=False)(batcher.build(samples, schedules), embeddings)

        def frames_of(ticks, stream, horizon, stride):
            return torch.stack([_pixels(getattr(episodes[e], stream)[window_indices(int(t), horizon, stride)])
                                for e, t in ticks])  # (B, H, 3, h, w)

        pairs = list(zip(samples.episode, samples.tick))
        current = WindowFrames(frames_of(pairs, "rgb", 2, 2), frames_of(pairs, "tactile_left", 3, 1),
                               frames_of(pairs, "tactile_right", 3, 1))
        slots = [list(schedules[e][t]) for e, t in pairs]  # (B, K) event ticks, -1 empty
        valid = torch.tensor([[s >= 0 for s in row] for row in slots])
        memory_ticks = [(e, max(s, 0)) for (e, _), row in zip(pairs, slots) for s in row]

        def memory_of(stream, horizon, stride):
            flat = frames_of(memory_ticks, stream, horizon, stride)  # (B*K, H, 3, h, w)
            return flat.reshape(len(pairs), capacity, *flat.shape[1:])  # (B, K, H, 3, h, w)

        memory = WindowFrames(memory_of("rgb", 2, 2), memory_of("tactile_left", 3, 1),
                              memory_of("tactile_right", 3, 1))
        theirs = model(current, memory, embeddings, memory_valid=valid)
    torch.testing.assert_close(ours, theirs, rtol=1e-5, atol=1e-5)
    assert valid.any() and not valid.all()  # both filled and empty slots were compared


def test_frozen_features_equal_the_encoder_and_are_cached(episodes, lamp, tmp_path: Path) -> None:
    frozen_encoder = {**tiny_model_dict()["tactile_encoder"], "freeze": True}
    config = ModelConfig.from_dict(tiny_model_dict(tactile_encoder=frozen_encoder))
    model = build_model(config).eval()
    def build() -> FrozenFeatures:
        return FrozenFeatures.build(model.tactile_encoder, config.tactile_encoder.to_dict(), episodes,
                                    ("tactile_left", "tactile_right"), (16, 12), tmp_path, torch.device("cpu"),
                                    write=True)

    features = build()
    step = SkillFormerStep(model, 0, False)
    e, stream = 1, "tactile_right"
    frames = _pixels(episodes[e].tactile_right)
    with torch.no_grad():
        cached = step.tokens(FrameSet(features=features.episode(e, stream)), "tactile")
        direct = model.encode_tactile(frames)
    torch.testing.assert_close(cached, direct, rtol=1e-5, atol=1e-5)
    path = tmp_path / f"{episodes[e].episode}__{stream}.npy"
    stamp = path.stat().st_mtime_ns
    again = build()
    assert path.stat().st_mtime_ns == stamp and torch.equal(again.table, features.table)  # served from the cache
    # A different encoder (other weights) must not be served the cached features.
    with torch.no_grad():
        next(model.tactile_encoder.parameters()).add_(0.5)
    changed = build()
    assert path.stat().st_mtime_ns != stamp and not torch.equal(changed.table, features.table)


def test_faf_backgrounds_are_each_sensors_first_frame(episodes, lamp) -> None:
    """An encoder that subtracts a no-contact frame (FAF) gets, per frame, its episode's first frame of the
    same sensor -- what the online estimator uses."""
    config = ModelConfig.from_dict(tiny_model_dict())
    batcher = WindowBatcher(episodes, config, 0, torch.device("cpu"), needs_background=True)
    samples = TickSampler([np.asarray(ep.active) for ep in episodes], lamp.num_skills, 0.8).sample(
        12, np.random.default_rng(4))
    batch = batcher.build(samples, [np.zeros((ep.num_ticks, 0), dtype=np.int64) for ep in episodes])
    assert batch.tactile.background.shape == batch.tactile.frames.shape
    for b, e in enumerate(samples.episode):
        for j in range(config.tactile_horizon):
            for s, stream in enumerate(("tactile_left", "tactile_right")):
                row = batch.tactile_index[b, j, s]
                torch.testing.assert_close(batch.tactile.background[row], _pixels(getattr(episodes[e], stream)[:1])[0],
                                           rtol=0, atol=0)
    assert batch.memory_rgb is None and batch.memory_rgb_index is None  # K = 0: no memory input at all



@pytest.mark.parametrize("attention", ["full", "skill_independent"])
def test_several_queries_step_equals_one_query_at_a_time(episodes, lamp, attention) -> None:
    """``skill_embeddings (B, q, E)``: each sample's windows fused with each of its queries, as q separate calls
    (a skill-independent context computed once per window for its q queries, in training mode too)."""
    capacity = 1
    model, batcher, schedules = _tiny_setup(episodes, capacity, [[5], [8], [3]], context_attention=attention)
    sampler = TickSampler([np.asarray(ep.active) for ep in episodes], lamp.num_skills, 0.8)
    samples = sampler.with_queries(sampler.sample(6, np.random.default_rng(4)), 3, np.random.default_rng(5))
    table = random_embeddings(lamp).embeddings  # (S, E)
    step = SkillFormerStep(model, capacity, memory_grad=False)
    batch = batcher.build(samples, schedules)
    with torch.no_grad():
        several = step(batch, table[batch.queries])  # (B, 3)
        one_by_one = torch.stack([step(batch, table[batch.queries[:, j]]) for j in range(3)], dim=1)
        model.train()  # dropout 0: training's path gives the same numbers
        trained = step(batch, table[batch.queries])
        model.eval()
    assert several.shape == (6, 3)
    torch.testing.assert_close(several, one_by_one, rtol=1e-5, atol=1e-5)
    torch.testing.assert_close(trained, several, rtol=1e-5, atol=1e-5)
    expected = [[episodes[e].targets[t, k] for k in ks] for e, t, ks in zip(samples.episode, samples.tick,
                                                                            samples.queries)]
    np.testing.assert_array_equal(batch.query_targets.numpy(), np.asarray(expected, dtype=np.float32))
    np.testing.assert_array_equal(batch.query_weights.numpy(), samples.query_weights)


def _tagged_model(config_changes: dict | None = None):
    """A seeded tiny eval-mode model with event tags set away from their zero start."""
    torch.manual_seed(0)
    model = build_model(ModelConfig.from_dict(tiny_model_dict(dropout=0.0, memory_event_tags=True,
                                                              **(config_changes or {})))).eval()
    with torch.no_grad():
        model.event_skill.weight.normal_(std=0.5)
        model.event_outcome.normal_(std=0.5)
    return model


def test_step_adds_the_event_tags_the_online_memory_adds_at_retention(episodes, lamp) -> None:
    """A model with event tags: the training step (slots gathered by tick, tags added from the event
    schedule) fuses what the estimator's EventMemory holds after retaining the same events one by one."""
    from skillformer_core.estimator.memory import EventMemory, event_tagger
    from skillformer_core.training.batches import event_code

    capacity = 2
    model = _tagged_model()
    table = random_embeddings(lamp).embeddings  # (S, E)
    events = [[(5, 1, 1), (12, 2, -1), (20, 3, 1)], [(8, 4, -1)], [(3, 0, 1)]]  # (tick, skill, outcome)
    schedules = [memory_schedule([t for t, _, _ in ev], ep.num_ticks, capacity) for ev, ep in zip(events, episodes)]
    codes = [memory_schedule([t for t, _, _ in ev], ep.num_ticks, capacity,
                             values=[event_code(s, o) for _, s, o in ev]) for ev, ep in zip(events, episodes)]
    batcher = WindowBatcher(episodes, model.config, capacity, torch.device("cpu"), needs_background=False)
    samples = TickSampler([np.asarray(ep.active) for ep in episodes], lamp.num_skills, 0.8).sample(
        12, np.random.default_rng(3))
    queried = table[torch.from_numpy(samples.skill)]
    with torch.no_grad():
        ours = SkillFormerStep(model, capacity, False, table)(batcher.build(samples, schedules, codes), queried)

        def window(e: int, t: int) -> WindowFrames:
            cfg = model.config
            def frames(stream, horizon, stride):
                return _pixels(getattr(episodes[e], stream)[window_indices(t, horizon, stride)])[None]
            return WindowFrames(frames("rgb", cfg.rgb_horizon, cfg.rgb_stride),
                                frames("tactile_left", cfg.tactile_horizon, cfg.tactile_stride),
                                frames("tactile_right", cfg.tactile_horizon, cfg.tactile_stride))

        theirs = []
        for b, (e, t) in enumerate(zip(samples.episode, samples.tick)):
            memory = EventMemory(capacity, tagger=event_tagger(model, table))
            for tick, skill, outcome in events[e]:
                if tick < t:
                    memory.add(model.encode_window(window(int(e), tick)), tick, 0, skill, outcome, 0.5)
            current = model.encode_window(window(int(e), int(t)))
            theirs.append(model.fuse(current, memory.tokens(like=current), queried[b:b + 1])[0])
    torch.testing.assert_close(ours, torch.stack(theirs), rtol=1e-5, atol=1e-5)
    # The tags matter: the same batch without them fuses something else.
    with torch.no_grad():
        model.event_skill.weight.zero_()
        model.event_outcome.zero_()
        untagged = SkillFormerStep(model, capacity, False, table)(batcher.build(samples, schedules, codes), queried)
    filled = np.array([(schedules[e][t] >= 0).any() for e, t in zip(samples.episode, samples.tick)])
    assert filled.any()
    assert not torch.allclose(ours[torch.from_numpy(filled)], untagged[torch.from_numpy(filled)], atol=1e-4)


def test_a_step_with_event_tags_needs_the_events_of_its_slots(episodes, lamp) -> None:
    from skillformer_core.errors import ModelError

    model = _tagged_model()
    capacity = 2
    schedules = [memory_schedule([4], ep.num_ticks, capacity) for ep in episodes]
    batcher = WindowBatcher(episodes, model.config, capacity, torch.device("cpu"), needs_background=False)
    samples = TickSampler([np.asarray(ep.active) for ep in episodes], lamp.num_skills, 0.8).sample(
        4, np.random.default_rng(0))
    table = random_embeddings(lamp).embeddings
    with pytest.raises(ModelError, match="memory_event"):
        SkillFormerStep(model, capacity, False, table)(batcher.build(samples, schedules),
                                                       table[torch.from_numpy(samples.skill)])
