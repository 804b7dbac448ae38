"""The alpha rule of skill queries, uniform tick draws, per-epoch determinism and rank sharding."""

from __future__ import annotations

import numpy as np
import pytest

from skillformer_core.errors import ConfigError
from skillformer_core.training.sampler import (TickSampler, epoch_rng, post_terminal_tick_weights, shard_indices,
                                               terminal_tick_weights, threshold_tick_weights)

S = 5


def _sampler(alpha: float = 0.8) -> TickSampler:
    # Episode 0: skill 2 active everywhere; episode 1: ticks 0..9 none, 10..29 skill 4 (three times longer).
    return TickSampler([np.full(10, 2), np.concatenate([np.full(10, -1), np.full(20, 4)])], S, alpha)


def test_alpha_fraction_and_uniform_inactive_queries() -> None:
    samples = _sampler().sample(40_000, np.random.default_rng(0))
    active = np.where(samples.episode == 0, 2, np.where(samples.tick >= 10, 4, -1))
    has_active = active >= 0
    assert samples.queried_active[has_active].mean() == pytest.approx(0.8, abs=0.01)
    assert (samples.skill[samples.queried_active] == active[samples.queried_active]).all()
    inactive = has_active & ~samples.queried_active
    assert (samples.skill[inactive] != active[inactive]).all()
    # The other S-1 skills, uniformly.
    for skill_active in (2, 4):
        rows = inactive & (active == skill_active)
        counts = np.bincount(samples.skill[rows], minlength=S)
        others = np.delete(counts, skill_active) / rows.sum()
        assert counts[skill_active] == 0 and np.allclose(others, 1 / (S - 1), atol=0.02)
    # No active skill: uniform over the whole vocabulary, never flagged as the active query.
    none = ~has_active
    assert np.allclose(np.bincount(samples.skill[none], minlength=S) / none.sum(), 1 / S, atol=0.02)
    assert not samples.queried_active[none].any()


def test_ticks_are_uniform_over_all_training_ticks() -> None:
    samples = _sampler().sample(40_000, np.random.default_rng(1))
    assert (samples.episode == 0).mean() == pytest.approx(10 / 40, abs=0.01)  # longer episodes count more
    assert samples.tick[samples.episode == 0].max() == 9 and samples.tick[samples.episode == 1].max() == 29
    assert samples.tick.min() == 0


def test_alpha_extremes_and_single_skill() -> None:
    all_active = _sampler(1.0).sample(2000, np.random.default_rng(2))
    assert all_active.queried_active[(all_active.episode == 0)].all()
    never = _sampler(0.0).sample(2000, np.random.default_rng(2))
    assert not never.queried_active.any()
    single = TickSampler([np.zeros(5, dtype=np.int64)], 1, 0.8).sample(100, np.random.default_rng(3))
    assert (single.skill == 0).all()


def test_epoch_draws_depend_on_seed_and_epoch_only() -> None:
    a = _sampler().sample(64, epoch_rng(7, 3))
    b = _sampler().sample(64, epoch_rng(7, 3))
    c = _sampler().sample(64, epoch_rng(7, 4))
    assert np.array_equal(a.tick, b.tick) and np.array_equal(a.skill, b.skill)
    assert not np.array_equal(a.tick, c.tick)
    assert not np.array_equal(epoch_rng(7, 3, stream=1).integers(0, 1000, 8), epoch_rng(7, 3).integers(0, 1000, 8))


@pytest.mark.parametrize("num, world", [(10, 1), (10, 3), (7, 4), (4, 4)])
def test_shards_match_torch_distributed_sampler(num: int, world: int) -> None:
    from torch.utils.data import DistributedSampler

    shards = [shard_indices(num, rank, world) for rank in range(world)]
    for rank, shard in enumerate(shards):
        reference = list(DistributedSampler(range(num), num_replicas=world, rank=rank, shuffle=False))
        assert shard.tolist() == reference
    assert len({len(s) for s in shards}) == 1  # equal step counts on every rank
    assert set(np.concatenate(shards).tolist()) == set(range(num))


def test_invalid_inputs() -> None:
    with pytest.raises(ConfigError, match="alpha must be in"):
        TickSampler([np.zeros(3, dtype=np.int64)], 2, 1.2)
    with pytest.raises(ConfigError, match=r"episode 0: active skill indices must be in \[-1, 2\)"):
        TickSampler([np.array([0, 5])], 2, 0.8)
    with pytest.raises(ConfigError, match="rank 3 is not in"):
        shard_indices(10, 3, 2)



def test_several_queries_are_unbiased_for_the_alpha_rule() -> None:
    """Per tick: the active skill first at weight alpha, distinct inactive ones at (1 - alpha) / (q - 1); the
    expected weight of every skill equals the probability that the one-query rule queries it."""
    active = [np.array([2] * 50 + [-1] * 50)]
    sampler = TickSampler(active, 5, 0.8)
    samples = sampler.with_queries(sampler.sample(40_000, np.random.default_rng(0)), 3, np.random.default_rng(1))
    on = active[0][samples.tick] == 2
    assert np.all(samples.queries[on, 0] == 2)
    np.testing.assert_allclose(samples.query_weights[on], np.tile([0.8, 0.1, 0.1], (on.sum(), 1)), rtol=1e-6)
    np.testing.assert_allclose(samples.query_weights[~on], 1 / 3, rtol=1e-6)
    assert all(len(set(row)) == 3 for row in samples.queries[:500])  # distinct skills per tick
    one_rule = {2: [0.05, 0.05, 0.8, 0.05, 0.05], -1: [0.2] * 5}
    for tick_active, mask in ((2, on), (-1, ~on)):
        mass = np.zeros(5)
        np.add.at(mass, samples.queries[mask].ravel(), samples.query_weights[mask].ravel())
        np.testing.assert_allclose(mass / mask.sum(), one_rule[tick_active], atol=0.005)
    every = sampler.with_queries(samples.take(slice(0, 10)), 9, np.random.default_rng(2))
    assert every.queries.shape == (10, 5)  # capped at the vocabulary
    single = sampler.with_queries(samples.take(slice(0, 10)), 1, np.random.default_rng(2))
    np.testing.assert_array_equal(single.queries[:, 0], samples.skill[:10])
    with pytest.raises(ConfigError, match="queries per tick"):
        sampler.with_queries(samples, 0, np.random.default_rng(2))


def test_terminal_tick_weights_mark_discrete_ramps_and_conditional_outcomes() -> None:
    # Ticks 0-3 skill 0 (continuous), 4-8 skill 1 (discrete, ramp on 7-8), 9-12 skill 2 (conditional,
    # outcome -1 at 12), 13 none.
    active = np.array([0] * 4 + [1] * 5 + [2] * 4 + [-1])
    targets = np.zeros((14, 3), dtype=np.float32)
    targets[:4, 0] = np.linspace(0.25, 1.0, 4)
    targets[7:, 1] = [0.5, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0]
    targets[12:, 2] = -1.0
    weights = terminal_tick_weights(active, targets, terminal_skills=[1, 2], weight=10.0)
    expected = np.ones(14)
    expected[[7, 8, 12]] = 10.0  # not tick 13 (no active skill) and not the continuous skill's ticks
    assert np.array_equal(weights, expected)
    assert np.array_equal(terminal_tick_weights(active, targets, [1, 2], 1.0), np.ones(14))
    for bad in (0.0, -1.0, float("nan"), True):
        with pytest.raises(ConfigError, match="terminal weight"):
            terminal_tick_weights(active, targets, [1, 2], bad)
    with pytest.raises(ConfigError, match="targets must be"):
        terminal_tick_weights(active, targets[:5], [1, 2], 2.0)


def test_post_terminal_tick_weights_mark_the_ticks_after_each_discrete_or_conditional_end() -> None:
    # Ticks 0-2 skill 0 (continuous), 3-5 skill 1 (discrete), 6-7 none, 8-9 skill 1 again, 10-12 skill 2
    # (conditional), which ends the episode.
    active = np.array([0] * 3 + [1] * 3 + [-1] * 2 + [1] * 2 + [2] * 3)
    weights = post_terminal_tick_weights(active, terminal_skills=[1, 2], weight=4.0, ticks=3)
    expected = np.ones(13)
    expected[[6, 7, 8]] = 4.0  # after the first instance of skill 1 (its second instance's first tick too)
    expected[[10, 11, 12]] = 4.0  # after the second; skill 2 ends at the episode's end: nothing after it
    assert np.array_equal(weights, expected)
    # The continuous skill's end (tick 2) is not marked; one tick each.
    expected = np.ones(13)
    expected[[6, 10]] = 2.0
    assert np.array_equal(post_terminal_tick_weights(active, [1, 2], 2.0, 1), expected)
    assert np.array_equal(post_terminal_tick_weights(active, [1, 2], 1.0, 5), np.ones(13))
    assert np.array_equal(post_terminal_tick_weights(active, [], 4.0, 5), np.ones(13))
    assert np.array_equal(post_terminal_tick_weights(np.array([1]), [1], 4.0, 5), np.ones(1))
    for bad in (0.0, -1.0, float("nan"), True):
        with pytest.raises(ConfigError, match="terminal weight"):
            post_terminal_tick_weights(active, [1, 2], bad, 3)
    for bad in (0, -2, 1.5, True):
        with pytest.raises(ConfigError, match="post-terminal ticks"):
            post_terminal_tick_weights(active, [1, 2], 2.0, bad)


def test_threshold_tick_weights_mark_where_a_continuous_target_reaches_its_threshold() -> None:
    # Ticks 0-4 skill 0 (continuous, threshold 0.95), 5-9 skill 1 (continuous, threshold 0.7), 10-11
    # skill 2 (discrete), 12 none; targets stay at 1 after each skill.
    active = np.array([0] * 5 + [1] * 5 + [2] * 2 + [-1])
    targets = np.zeros((13, 3), dtype=np.float32)
    targets[:5, 0] = [0.2, 0.4, 0.6, 0.8, 0.96]
    targets[5:, 0] = 1.0
    targets[5:10, 1] = [0.2, 0.4, 0.6, 0.8, 1.0]
    targets[10:, 1] = 1.0
    targets[11:, 2] = 1.0
    weights = threshold_tick_weights(active, targets, [0, 1], [0.95, 0.7, 0.25], 6.0)
    expected = np.ones(13)
    expected[[4, 8, 9]] = 6.0  # skill 0's last tick, skill 1's last two; never the discrete skill's or tick 12
    assert np.array_equal(weights, expected)
    assert np.array_equal(threshold_tick_weights(active, targets, [0, 1], [0.95, 0.7, 0.25], 1.0), np.ones(13))
    with pytest.raises(ConfigError, match="terminal weight"):
        threshold_tick_weights(active, targets, [0, 1], [0.95, 0.7, 0.25], 0.0)
    with pytest.raises(ConfigError, match="thresholds must be one per skill"):
        threshold_tick_weights(active, targets, [0, 1], [0.95, 0.7], 2.0)


def test_weighted_ticks_are_drawn_in_proportion_to_their_weights() -> None:
    active = [np.full(10, 2), np.concatenate([np.full(10, -1), np.full(20, 4)])]
    weights = [np.ones(10), np.ones(30)]
    weights[1][25] = 41.0  # one tick as likely as the other 39 + 40 ... half of all draws
    sampler = TickSampler(active, S, 0.8, weights=weights)
    samples = sampler.sample(40_000, np.random.default_rng(4))
    hit = (samples.episode == 1) & (samples.tick == 25)
    assert hit.mean() == pytest.approx(41 / 80, abs=0.01)
    assert (samples.episode == 0).mean() == pytest.approx(10 / 80, abs=0.01)
    assert samples.tick[samples.episode == 1].max() == 29 and samples.tick.min() == 0
    # Zero-weight ticks are never drawn; the alpha rule is unchanged.
    zero = [np.zeros(10), np.ones(30)]
    drawn = TickSampler(active, S, 0.8, weights=zero).sample(5000, np.random.default_rng(5))
    assert (drawn.episode == 1).all()
    act = np.where(drawn.tick >= 10, 4, -1)
    assert drawn.queried_active[act >= 0].mean() == pytest.approx(0.8, abs=0.02)
    # Uniform weights draw like no weights (in distribution).
    flat = TickSampler(active, S, 0.8, weights=[np.ones(10), np.ones(30)]).sample(40_000, np.random.default_rng(6))
    assert (flat.episode == 0).mean() == pytest.approx(10 / 40, abs=0.01)


@pytest.mark.parametrize("weights,match", [
    ([np.ones(10)], "2 episodes"),
    ([np.ones(9), np.ones(30)], "shape"),
    ([np.ones(10), np.full(30, -1.0)], ">= 0"),
    ([np.ones(10), np.full(30, np.inf)], "finite"),
    ([np.zeros(10), np.zeros(30)], "all zero"),
])
def test_invalid_weights(weights: list, match: str) -> None:
    active = [np.full(10, 2), np.concatenate([np.full(10, -1), np.full(20, 4)])]
    with pytest.raises(ConfigError, match=match):
        TickSampler(active, S, 0.8, weights=weights)
