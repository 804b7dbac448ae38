"""Hand-computed values of the progress metrics and their aggregation."""

from __future__ import annotations

import math

import numpy as np
import pytest

from skillformer_core.errors import ConfigError
from skillformer_core.evaluation.metrics import (
    aggregate,
    episode_metrics,
    first_crossing,
    pearson_r,
    skill_metrics,
    summarize,
    summarize_pairs,
    tick_rate_hz,
)

TARGET = np.array([0.0, 0.25, 0.5, 0.75, 1.0])
PRED = np.array([0.0, 0.5, 0.5, 0.5, 1.0])


def test_mse_mae_pearson_by_hand() -> None:
    m = skill_metrics(PRED, TARGET, "reach", rate_hz=25.0)
    assert m.mse == pytest.approx(0.025)  # (0.25^2 + 0.25^2) / 5
    assert m.mae == pytest.approx(0.1)  # (0.25 + 0.25) / 5
    assert m.pearson_r == pytest.approx(2 / math.sqrt(5))  # 0.5 / sqrt(0.5 * 0.625)
    assert m.target_cross_tick == 4 and m.predicted_cross_tick == 4
    assert m.delay_ticks == 0.0 and not m.delay_censored and not m.false_detection


def test_delay_in_ticks_and_seconds() -> None:
    pred = np.array([0.0, 0.2, 0.95, 0.97, 1.0])
    m = skill_metrics(pred, TARGET, "reach", rate_hz=25.0)
    assert m.delay_ticks == 2.0 and m.lag_ticks == -2  # detected two ticks early
    assert m.delay_s == pytest.approx(0.08)


def test_negative_outcome_crosses_by_absolute_value() -> None:
    target = np.array([0, 0, 0, -1, -1], dtype=np.float64)
    pred = np.array([0, 0, 0, 0, -0.92])
    m = skill_metrics(pred, target, "inspect", rate_hz=10.0)
    assert m.target_cross_tick == 3 and m.predicted_cross_tick == 4 and m.delay_ticks == 1.0


def test_never_detected_event_is_censored_at_episode_end() -> None:
    target = np.array([0, 0.3, 0.6, 0.9, 1.0])
    pred = np.array([0, 0.1, 0.2, 0.3, 0.4])
    m = skill_metrics(pred, target, "reach", rate_hz=5.0)
    assert m.delay_censored and m.delay_ticks == 2.0  # T - t_target = 5 - 3
    assert m.delay_s == pytest.approx(0.4)
    assert m.lag_ticks is None


def test_skill_not_executed_delay_undefined_and_false_detection() -> None:
    target = np.zeros(6)
    pred = np.array([0, 0, 0.5, 0.95, 0.2, 0])
    m = skill_metrics(pred, target, "reach box 2", rate_hz=25.0)
    assert math.isnan(m.delay_ticks) and math.isnan(m.pearson_r)  # constant target
    assert m.false_detection and not m.delay_censored
    assert m.mse == pytest.approx((0.25 + 0.9025 + 0.04) / 6)
    quiet = skill_metrics(np.zeros(6), target, "reach box 2", rate_hz=25.0)
    assert not quiet.false_detection and quiet.mse == 0.0
    assert quiet.to_dict()["delay_ticks"] is None and quiet.to_dict()["pearson_r"] is None


def test_pearson_undefined_for_constant_prediction() -> None:
    assert math.isnan(pearson_r(np.full(5, 0.3), TARGET))
    assert pearson_r(TARGET, TARGET) == 1.0
    assert pearson_r(-TARGET, TARGET) == -1.0


def test_first_crossing_and_tick_rate() -> None:
    assert first_crossing(np.array([0.1, 0.89, 0.9, 1.0])) == 2
    assert first_crossing(np.array([0.1, 0.2])) is None
    stamps = np.arange(11, dtype=np.int64) * 40_000_000 + 1_700_000_000_000_000_000
    assert tick_rate_hz(stamps) == pytest.approx(25.0)
    assert math.isnan(tick_rate_hz(stamps[:1]))
    with pytest.raises(ConfigError):
        tick_rate_hz(stamps[::-1])


def test_episode_metrics_uses_stamps_for_seconds() -> None:
    progress = np.stack([PRED, np.zeros(5)], axis=1)
    targets = np.stack([TARGET, np.zeros(5)], axis=1)
    stamps = np.arange(5, dtype=np.int64) * 100_000_000  # 10 Hz
    per_skill = episode_metrics(progress, targets, ["a", "b"], tick_stamps_ns=stamps)
    assert list(per_skill) == ["a", "b"]
    assert per_skill["a"].mse == pytest.approx(0.025)
    with pytest.raises(ConfigError, match="skill_names"):
        episode_metrics(progress, targets, ["a"], tick_stamps_ns=stamps)
    with pytest.raises(ConfigError, match="NaN"):
        episode_metrics(np.full((5, 2), np.nan), targets, ["a", "b"], tick_stamps_ns=stamps)


def test_summaries_exclude_undefined_values_and_use_population_std() -> None:
    s = summarize([1.0, 3.0, math.nan])
    assert (s.mean, s.std, s.count) == (2.0, 1.0, 2)
    assert s.format() == "2.000 ± 1.000" and s.format(scale=1e3, digits=1) == "2000.0 ± 1000.0"
    empty = summarize([math.nan])
    assert empty.count == 0 and empty.format() == "--" and empty.to_dict()["mean"] is None


def test_aggregate_per_skill_and_overall() -> None:
    ramp = np.array([0.0, 0.5, 1.0, 1.0])
    # Episode 1: skill a detected 1 tick late, skill b not executed and quiet.
    e1 = episode_metrics(
        np.stack([[0.0, 0.2, 0.5, 1.0], np.zeros(4)], axis=1),
        np.stack([ramp, np.zeros(4)], axis=1), ["a", "b"], rate_hz=10.0,
    )
    # Episode 2: skill a never detected (censored: 4 - 2 = 2), skill b falsely detected.
    e2 = episode_metrics(
        np.stack([[0.0, 0.2, 0.5, 0.5], [0.0, 0.0, 0.95, 0.0]], axis=1),
        np.stack([ramp, np.zeros(4)], axis=1), ["a", "b"], rate_hz=10.0,
    )
    agg = aggregate([e1, e2], ["a", "b"])
    delay_a = agg.per_skill["a"]["delay_ticks"]
    assert (delay_a.mean, delay_a.std, delay_a.count) == (1.5, 0.5, 2)
    assert agg.per_skill["b"]["delay_ticks"].count == 0
    assert agg.censored == {"a": 1, "b": 0} and agg.overall_censored == 1
    assert math.isnan(agg.false_detection_rate["a"]) and agg.false_detection_rate["b"] == 0.5
    assert agg.overall_false_detection_rate == 0.5
    # Overall MSE is over the four (episode, skill) pairs.
    pair_mse = [e1["a"].mse, e1["b"].mse, e2["a"].mse, e2["b"].mse]
    assert agg.overall["mse"].mean == pytest.approx(np.mean(pair_mse))
    assert agg.overall["mse"].std == pytest.approx(np.std(pair_mse))
    # Pearson r: b's target is constant in both episodes, so only a's two values count.
    assert agg.overall["pearson_r"].count == 2
    summaries, fdr, censored = summarize_pairs([e1["a"], e2["a"], e2["b"]])
    assert summaries["delay_ticks"].count == 2 and fdr == 1.0 and censored == 1
    d = agg.to_dict()
    assert d["false_detection_rate"]["a"] is None and d["per_skill"]["a"]["delay_ticks"]["mean"] == 1.5


def test_error_by_phase_splits_each_skills_squared_error() -> None:
    from skillformer_core.evaluation.metrics import PHASES, error_by_phase

    # 8 ticks, 3 skills: skill 0 active at ticks 0-2, skill 1 at 3-5, skill 2 never executed.
    active = np.array([0, 0, 0, 1, 1, 1, -1, -1])
    targets = np.zeros((8, 3))
    progress = np.zeros((8, 3))
    progress[:, 0] = [0, 0, 0, 0.5, 0.5, 0, 0, 0]  # skill 0: error 0.25 twice, after it ended
    progress[:, 1] = [0.1, 0, 0, 0, 0.2, 0, 0, 0.3]  # before 0.01, active 0.04, after 0.09
    progress[:, 2] = 0.1  # unexecuted: 8 x 0.01
    out = error_by_phase(progress, targets, active)
    assert PHASES == ("before", "active", "after", "unexecuted")
    np.testing.assert_allclose(out, [[0, 0, 0.5, 0], [0.01, 0.04, 0.09, 0], [0, 0, 0, 0.08]], atol=1e-12)
    np.testing.assert_allclose(out.sum(), ((progress - targets) ** 2).sum())
    with pytest.raises(ConfigError, match="annotated_active shape"):
        error_by_phase(progress, targets, active[:5])


def test_a_nearly_constant_prediction_gets_no_pearson_r() -> None:
    # Issue 15: a model stuck at one value wiggled by 2e-4 showed r = 0.58; that measures noise.
    from skillformer_core.evaluation.metrics import NEAR_CONSTANT_STD

    target = np.linspace(0.0, 1.0, 50)
    stuck = 0.3 + 2e-4 * np.sin(np.linspace(0.0, 3.0, 50)) + 1e-4 * target
    assert 0.5 < pearson_r(stuck, target) < 1.0 and stuck.std() < NEAR_CONSTANT_STD
    m = skill_metrics(stuck, target, "s", rate_hz=25.0)
    assert m.near_constant and math.isnan(m.pearson_r) and m.prediction_std == pytest.approx(stuck.std())
    assert m.mse == pytest.approx(np.mean((stuck - target) ** 2))  # the other metrics are as always
    moving = skill_metrics(target * 0.5, target, "s", rate_hz=25.0)
    assert not moving.near_constant and moving.pearson_r == pytest.approx(1.0)
    # A flat prediction of a flat target (a skill never executed) is right, not flagged.
    idle = skill_metrics(np.zeros(50), np.zeros(50), "s", rate_hz=25.0)
    assert not idle.near_constant and math.isnan(idle.pearson_r)
    assert m.to_dict()["near_constant"] is True and m.to_dict()["pearson_r"] is None


def test_tracker_agrees_counts_the_pending_skill_on_idle_ticks() -> None:
    from skillformer_core.evaluation.metrics import tracker_agrees

    # Idle for 2 ticks, skill 0 for 3, a gap of 1, skill 1 for 2, idle for 2 after the last instance.
    annotated = np.array([-1, -1, 0, 0, 0, -1, 1, 1, -1, -1])
    ideal = np.array([0, 0, 0, 0, 0, 1, 1, 1, -1, -1])  # a tracker switching exactly at every end
    assert tracker_agrees(ideal, annotated).all()
    assert tracker_agrees(annotated, annotated).all()  # the annotation itself (oracle mode)
    late = np.array([0, 0, 0, 0, 0, 0, 1, 1, 1, -1])  # skill 0 held through the gap, skill 1 one tick late
    np.testing.assert_array_equal(tracker_agrees(late, annotated),
                                  [True, True, True, True, True, False, True, True, False, True])
    early = np.array([1, 0, 1, 0, 0, -1, 1, -1, -1, -1])  # a wrong skill before the start, none too early
    np.testing.assert_array_equal(tracker_agrees(early, annotated),
                                  [False, True, False, True, True, True, True, False, True, True])
    with pytest.raises(ConfigError, match="must be equal"):
        tracker_agrees(ideal[:-1], annotated)


def test_switch_lags_pair_each_annotated_instance_with_its_event() -> None:
    from skillformer_core.evaluation.metrics import switch_lags

    # skill 0 on ticks 2-4 and again on 8-9 (a loop), skill 1 on 6-7, skill 2 never annotated
    annotated = np.array([-1, -1, 0, 0, 0, -1, 1, 1, 0, 0])
    # skill 0: on its last tick (0), then one early (-1 against tick 9); skill 1: two ticks late; skill 2 fired
    got = switch_lags([[4, 8], [9], [5]], annotated)
    assert got == [[0, -1], [2], []]
    assert switch_lags([[], [7], []], annotated) == [[None, None], [0], []]  # no event: missed
    assert switch_lags([[3]], np.array([0, 0, 0, 0])) == [[0]]  # an instance running to the last tick
    with pytest.raises(ConfigError, match=r"\(T,\)"):
        switch_lags([[1]], annotated.reshape(2, 5))
