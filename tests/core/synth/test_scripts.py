"""Episode scripts: skill timelines follow the task graphs and the designed cues exist in the state."""

from __future__ import annotations

import math
from collections import Counter

import numpy as np
import pytest

from skillformer_core.recordings.annotations import validate_annotation
from skillformer_core.errors import ConfigError
from skillformer_core.synth.scripts import TASK_NAMES, ScriptConfig, Track, build_script
from skillformer_core.tasks import builtin_task


def _script(task: str, seed: int, **config):
    return build_script(task, np.random.default_rng(seed), ScriptConfig(**config))


@pytest.mark.parametrize("task", TASK_NAMES)
def test_skills_walk_the_task_graph_in_order(task: str) -> None:
    spec = builtin_task(task)
    for seed in range(8):
        script = _script(task, seed)
        names = [s.name for s in script.skills]
        assert names[0] == spec.start
        for prev, nxt in zip(script.skills, script.skills[1:]):
            assert spec.skill(prev.name).successor(prev.outcome) == nxt.name
            assert nxt.start_s >= prev.end_s  # chronological, no overlap
        assert spec.skill(names[-1]).successor(script.skills[-1].outcome) is None  # the task is completed
        for s in script.skills:
            assert s.end_s > s.start_s
        assert script.skills[-1].end_s < script.duration_s
        validate_annotation(script.to_annotation(f"{task}_{seed:04d}", 10**18), spec)


@pytest.mark.parametrize("task", TASK_NAMES)
def test_episode_durations_are_tractable_and_vary(task: str) -> None:
    durations = [_script(task, seed).duration_s for seed in range(12)]
    assert min(durations) >= 7.0 and max(durations) <= 25.0
    assert np.std(durations) > 0.5  # episodes differ
    reaches = [_script(task, seed).skills[0] for seed in range(12)]
    assert all(1.5 <= r.end_s - r.start_s <= 4.0 for r in reaches)


def test_motion_time_scale_shortens_free_motion_only() -> None:
    full = _script("lamp_replacement", 3)
    short = _script("lamp_replacement", 3, motion_time_scale=0.5)
    assert short.skills[0].end_s - short.skills[0].start_s == pytest.approx(
        0.5 * (full.skills[0].end_s - full.skills[0].start_s))
    # Contact timing is not scaled: the final twist build-up keeps its physical duration.
    assert short.facts["final_build_s"] == full.facts["final_build_s"]


def test_twist_strokes_repeat_identically_and_only_the_last_builds_force() -> None:
    counts = Counter()
    for seed in range(16):
        script = _script("lamp_replacement", seed)
        strokes = script.facts["twist_strokes"]
        n = script.facts["n_twists"]
        counts[n] += 1
        assert len(strokes) == n and 2 <= n <= 6
        twist = script.skill("twist bulb")
        assert twist.start_s == pytest.approx(strokes[0][0]) and twist.end_s == pytest.approx(strokes[-1][1])
        lengths = [e - s for s, e in strokes]
        assert max(lengths) - min(lengths) < 2e-6  # facts are rounded to the microsecond
        tracks = script.tracks
        build = script.facts["final_build_s"]
        for phase in np.linspace(0.0, lengths[0], 9):
            # The camera motion (what the RGB shows) is the same in every stroke, the last one included.
            values = [(tracks["roll"](s + phase), tracks["cam_x"](s + phase), tracks["cam_y"](s + phase),
                       tracks["cam_z"](s + phase), tracks["gap"](s + phase)) for s, _ in strokes]
            # Stroke times in the facts are rounded to 1 us: that is all the tolerance allows for.
            np.testing.assert_allclose(values, [values[0]] * n, atol=1e-5)
        force = tracks["force"]
        for k, (s, e) in enumerate(strokes):
            rise = force(e) - force(e - build)
            if k == n - 1:
                assert rise >= 0.14 - 1e-9  # resistance builds at the end of the thread
            else:
                assert abs(rise) < 1e-9  # normal twisting: a stable grip (the wobble comes on top)
    assert len(counts) >= 3  # the number of twists varies


def test_after_the_last_twist_the_hand_does_what_it_does_between_strokes() -> None:
    """Ease off, turn back, pause: the same camera and contact after the last stroke as after the others,
    until the hand grips again (between strokes) or lets go (after the last)."""
    finals, pauses = [], []
    for seed in range(16):
        script = _script("lamp_replacement", seed)
        f, tracks = script.facts, script.tracks
        twist = script.skill("twist bulb")
        returns = f["twist_returns"] + [f["final_return"]]
        assert len(returns) == f["n_twists"]
        assert f["final_return"][0] == pytest.approx(twist.end_s)
        for (start, _), (_, end) in zip(returns, f["twist_strokes"]):
            assert start == pytest.approx(end, abs=2e-6)  # each return follows its stroke
        common = min(end - start for start, end in returns)
        pauses += [end - start for start, end in returns]
        finals.append(f["final_return"][1] - f["final_return"][0])
        names = ("roll", "cam_x", "cam_y", "cam_z", "gap", "twist", "shear_x")
        # The grip eases from each stroke's own force, so force matches once the ease-off is done.
        for phase in np.linspace(0.2, common, 7):
            values = [[tracks[k](start + phase) for k in names + ("force",)] for start, _ in returns]
            np.testing.assert_allclose(values, [values[0]] * len(values), atol=1e-5)
        # The final pause ends with the fingers opening; an earlier one with the grip closing again.
        release_at = f["final_return"][1]
        assert tracks["gap"](release_at + 0.3) > tracks["gap"](release_at) + 0.1
        for _, end in f["twist_returns"]:
            assert tracks["force"](end + 0.15) > tracks["force"](end) + 0.1
    # The pause after the last stroke is drawn like any other, so its length does not give it away.
    assert min(pauses) >= 0.5 and max(pauses) <= 0.7 + 0.9 + 1e-6
    assert np.std(finals) > 0.15


def test_slide_ends_once_a_brief_slip_in_the_last_stroke_settles() -> None:
    for seed in range(12):
        script = _script("bottle_capping", seed)
        f = script.facts
        slide = script.skill("slide cap")
        assert 2 <= f["n_slides"] <= 6
        last_start, last_end = f["slide_strokes"][-1]
        assert last_start < f["slip_start_s"] < f["slip_peak_s"] < f["slip_end_s"] == pytest.approx(slide.end_s)
        assert 3 <= f["slip_frames"] <= 6
        assert f["slip_end_s"] - f["slip_start_s"] == pytest.approx(f["slip_frames"] / 25.0)
        before = script.contact_state(f["slip_start_s"] - 0.01)
        peak = script.contact_state(f["slip_peak_s"])
        jump = math.dist(before.shear_px, peak.shear_px)
        assert jump > 6.0  # px of a 320x240 frame: the marker field jumps


def test_blind_search_branches_follow_the_cube() -> None:
    boxes = Counter()
    for seed in range(45):
        script = _script("blind_cube_search", seed)
        f = script.facts
        cube = f["cube_box"]
        boxes[cube] += 1
        assert sorted(f["box_contents"].values()) == ["cube", "cylinder", "pentagonal_prism"]
        assert f["box_contents"][str(cube)] == "cube"
        names = [s.name for s in script.skills]
        for k in (1, 2, 3):
            if k < cube:
                assert script.skill(f"inspect box {k}").outcome == -1
                assert f"withdraw box {k}" in names
            elif k == cube:
                assert script.skill(f"inspect box {k}").outcome == 1
                assert f"withdraw box {k}" not in names
            else:
                assert f"reach box {k}" not in names and f"inspect box {k}" not in names
        assert names[-2:] == ["reach puzzle box", "insert cube"]
        assert [i[0] for i in f["inspections"]] == list(range(1, cube + 1))
    assert set(boxes) == {1, 2, 3} and min(boxes.values()) >= 8  # uniform over the boxes


def test_inspection_force_reaches_identification_level_at_the_end() -> None:
    script = _script("blind_cube_search", 5)
    for k, shape, start, end, _ in script.facts["inspections"]:
        assert script.contact_state(start).shape is None
        mid, final = script.contact_state(0.5 * (start + end) + 0.25 * (end - start)), script.contact_state(end - 1e-3)
        assert final.shape == shape and mid.shape == shape
        assert final.force > mid.force and final.force >= 0.6


def test_scripts_are_deterministic_per_seed() -> None:
    a, b, c = _script("bottle_capping", 11), _script("bottle_capping", 11), _script("bottle_capping", 12)
    assert a.facts == b.facts and a.skills == b.skills
    assert a.scene_state(3.3) == b.scene_state(3.3)
    assert a.skills != c.skills


def test_track_interpolates_and_refuses_overlaps() -> None:
    track = Track("x", 1.0)
    track.move_to(3.0, 1.0, 2.0, "linear")
    assert track(0.5) == 1.0 and track(1.5) == pytest.approx(2.0) and track(5.0) == 3.0
    with pytest.raises(ConfigError, match="track 'x'.*overlaps"):
        track.move_to(0.0, 1.5, 2.5)
    with pytest.raises(ConfigError, match="unknown ease"):
        track.move_to(0.0, 3.0, 4.0, "bouncy")


def test_config_and_task_validation_name_the_field() -> None:
    with pytest.raises(ConfigError, match="motion_time_scale"):
        ScriptConfig(motion_time_scale=0.0)
    with pytest.raises(ConfigError, match="min_repeats=4, max_repeats=3"):
        ScriptConfig(min_repeats=4, max_repeats=3)
    with pytest.raises(ConfigError, match="no synthetic episodes for task 'juggling'"):
        build_script("juggling", np.random.default_rng(0))
