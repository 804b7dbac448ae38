"""Annotations: file format, validation errors, and the paper's progress targets."""

from __future__ import annotations

import json

import numpy as np
import pytest

from skillformer_core.recordings.annotations import (
    EpisodeAnnotation,
    SkillInstance,
    active_skill_indices,
    load_annotation,
    progress_targets,
    save_annotation,
    validate_annotation,
)
from skillformer_core.errors import AnnotationError
from skillformer_core.tasks import ProgressType, builtin_task

C, D, K = ProgressType.CONTINUOUS, ProgressType.DISCRETE, ProgressType.CONDITIONAL
S = 1_000_000_000  # ns per second


def _lamp(**overrides) -> EpisodeAnnotation:
    skills = [
        SkillInstance("reach bulb", C, 0 * S, 4 * S),
        SkillInstance("grasp bulb", C, 4 * S, 6 * S),
        SkillInstance("reach lamp socket", C, 6 * S, 9 * S),
        SkillInstance("align bulb", D, 9 * S, 12 * S),
        SkillInstance("twist bulb", D, 12 * S, 19 * S),
    ]
    return EpisodeAnnotation(task="lamp_replacement", episode="ep0", skills=tuple(skills), **overrides)


def test_save_load_round_trip(tmp_path) -> None:
    ann = _lamp()
    save_annotation(ann, tmp_path)
    assert json.loads((tmp_path / "annotations.json").read_text())["format"] == "skillformer.annotations"
    assert load_annotation(tmp_path, builtin_task("lamp_replacement")) == ann
    assert not list(tmp_path.glob(".annotations.*"))  # no temp file left behind


def test_continuous_and_discrete_targets() -> None:
    task = builtin_task("lamp_replacement")
    stamps = np.arange(0, 20 * S + 1, S // 2, dtype=np.int64)  # 2 Hz ticks 0..20 s
    targets = progress_targets(_lamp(), task, stamps, ramp_frames=4)
    reach = targets[:, 0]
    assert reach[0] == 0.0 and reach[4] == pytest.approx(0.5) and reach[8] == 1.0 and reach[20] == 1.0
    twist = targets[:, 4]
    inside = (stamps >= 12 * S) & (stamps <= 19 * S)
    # Discrete: 0 during execution, a ramp over the last 4 ticks up to the end, then 1.
    assert np.all(twist[stamps < 12 * S] == 0)
    ramp = twist[inside][-4:]
    np.testing.assert_allclose(ramp, [0.25, 0.5, 0.75, 1.0])
    assert np.all(twist[inside][:-4] == 0) and np.all(twist[stamps > 19 * S] == 1.0)
    active = active_skill_indices(_lamp(), task, stamps)
    assert active[0] == 0 and active[-1] == -1 and active[stamps.searchsorted(13 * S)] == 4


def test_conditional_targets_and_unexecuted_skills() -> None:
    task = builtin_task("blind_cube_search")
    ann = EpisodeAnnotation(
        task="blind_cube_search",
        episode="e",
        skills=(
            SkillInstance("reach box 1", C, 0, 2 * S),
            SkillInstance("inspect box 1", K, 2 * S, 4 * S, outcome=-1),
            SkillInstance("withdraw box 1", C, 4 * S, 5 * S),
            SkillInstance("reach box 2", C, 5 * S, 7 * S),
            SkillInstance("inspect box 2", K, 7 * S, 9 * S, outcome=1),
            SkillInstance("reach puzzle box", C, 9 * S, 11 * S),
            SkillInstance("insert cube", C, 11 * S, 12 * S),
        ),
    )
    validate_annotation(ann, task)
    stamps = np.arange(0, 13 * S, S, dtype=np.int64)
    targets = progress_targets(ann, task, stamps)
    inspect1 = targets[:, task.index("inspect box 1")]
    np.testing.assert_array_equal(inspect1[:4], [0, 0, 0, 0])
    assert inspect1[4] == -1 and np.all(inspect1[5:] == -1)
    inspect2 = targets[:, task.index("inspect box 2")]
    assert inspect2[8] == 0 and inspect2[9] == 1 and inspect2[12] == 1
    ramped = progress_targets(ann, task, stamps, ramp_frames=2, conditional_ramp=True)
    inspect1 = ramped[:, task.index("inspect box 1")]  # ticks 2, 3, 4 inside; a failure: ramp down to -1
    np.testing.assert_array_equal(inspect1[:5], [0, 0, 0, -0.5, -1])
    assert np.all(inspect1[5:] == -1)
    inspect2 = ramped[:, task.index("inspect box 2")]  # ticks 7, 8, 9 inside; a success: ramp up to +1
    np.testing.assert_array_equal(inspect2[6:10], [0, 0, 0.5, 1])
    assert np.all(inspect2[10:] == 1)
    # Box 3 was never visited: its skills stay at zero for the whole episode.
    assert np.all(targets[:, task.index("reach box 3")] == 0)
    assert np.all(targets[:, task.index("withdraw box 2")] == 0)


@pytest.mark.parametrize(
    "skills, message",
    [
        ((SkillInstance("reach bulb", C, 5 * S, 4 * S),), "end_ns .* < start_ns"),
        ((SkillInstance("reach moon", C, 0, S),), "unknown skill"),
        ((SkillInstance("reach bulb", C, 0, 3 * S), SkillInstance("grasp bulb", C, 2 * S, 4 * S)), "overlap"),
        ((SkillInstance("reach bulb", D, 0, S),), "progress_type 'discrete' but the task says 'continuous'"),
        ((SkillInstance("reach bulb", C, 0, S, outcome=-1),), "only allowed for conditional"),
        ((SkillInstance("reach bulb", C, 0, S), SkillInstance("reach bulb", C, S, 2 * S)), "more than once"),
    ],
)
def test_inconsistent_annotations_are_refused(skills, message) -> None:
    ann = EpisodeAnnotation(task="lamp_replacement", episode="bad", skills=skills)
    with pytest.raises(AnnotationError, match=message):
        validate_annotation(ann, builtin_task("lamp_replacement"), source="bag/annotations.json")


def test_malformed_files_name_the_file(tmp_path) -> None:
    path = tmp_path / "annotations.json"
    path.write_text("{not json")
    with pytest.raises(AnnotationError, match="annotations.json"):
        load_annotation(path)
    path.write_text(json.dumps({"format": "skillformer.annotations", "version": 1, "task": "x", "episode": "e",
                                "skills": [{"skill": "a", "progress_type": "continuous", "start_ns": 1.5,
                                            "end_ns": 2}]}))
    with pytest.raises(AnnotationError, match=r"skills\[0\] start_ns must be an integer"):
        load_annotation(path)


def test_every_problem_is_listed() -> None:
    from skillformer_core.recordings.annotations import annotation_problems

    ann = EpisodeAnnotation(task="lamp_replacement", episode="bad", skills=(
        SkillInstance("reach bulb", ProgressType.CONTINUOUS, 5, 4),
        SkillInstance("reach moon", ProgressType.CONTINUOUS, 6, 9),
        SkillInstance("align bulb", ProgressType.CONTINUOUS, 7, 12)))
    problems = annotation_problems(ann, builtin_task("lamp_replacement"), source="a.json")
    assert problems == [
        "a.json: skills[0] ('reach bulb'): end_ns 4 < start_ns 5",
        "a.json: skills[1] ('reach moon'): unknown skill; task 'lamp_replacement' has ['reach bulb', 'grasp bulb', "
        "'reach lamp socket', 'align bulb', 'twist bulb']",
        "a.json: skills[2] ('align bulb'): progress_type 'continuous' but the task says 'discrete'",
        "a.json: skills[2] ('align bulb'): starts at 7 before the previous skill 'reach moon' ends at 9 "
        "(overlap or out of order)",
    ]
    with pytest.raises(AnnotationError, match=r"end_ns 4 < start_ns 5 \(and 3 more: .*unknown skill"):
        validate_annotation(ann, builtin_task("lamp_replacement"), source="a.json")
    good = EpisodeAnnotation(task="lamp_replacement", episode="ok", skills=(
        SkillInstance("reach bulb", ProgressType.CONTINUOUS, 0, 4),))
    assert annotation_problems(good, builtin_task("lamp_replacement")) == []
