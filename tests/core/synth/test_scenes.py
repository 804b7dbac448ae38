"""Wrist-camera renderer: geometry, fingers, lighting, and the RGB cues of reaching and aligning."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from skillformer_core.errors import ConfigError
from skillformer_core.synth.scenes import GRIP_POINT, OPEN_GAP, SceneRenderer
from skillformer_core.synth.scripts import ScriptConfig, build_script
from skillformer_core.synth.world import SceneState, WorldObject

from ._measures import mean_abs_diff

SIZE = (128, 96)


def _episode(task: str, seed: int):
    script = build_script(task, np.random.default_rng(seed), ScriptConfig())
    return script, SceneRenderer(script.objects, SIZE, np.random.default_rng(seed + 100))


def _object_mask(renderer: SceneRenderer, state: SceneState, label: str) -> np.ndarray:
    """Pixels that change when the object ``label`` is left out: where it (and its shadow) is in view."""
    with_obj = renderer.render(state, 0).astype(np.int16)
    without = renderer.render(state, 0, hidden=(label,)).astype(np.int16)
    return np.abs(with_obj - without).sum(axis=2) > 12


def test_project_puts_the_gripper_axis_at_the_grip_point() -> None:
    renderer = SceneRenderer([], SIZE, np.random.default_rng(0))
    state = SceneState(0.0, 10.0, -5.0, 300.0, 0.3, OPEN_GAP)
    grip = np.array(GRIP_POINT) * SIZE
    np.testing.assert_allclose(renderer.project(state, np.array([[10.0, -5.0]]), 0.0)[0], grip)
    # Nearer surfaces are magnified more (parallax of a wrist camera).
    assert renderer.scale(state, 100.0) > renderer.scale(state, 0.0)
    assert renderer.scale(replace(state, cam_z_mm=150.0), 0.0) == pytest.approx(2 * renderer.scale(state, 0.0))
    with pytest.raises(ConfigError, match="not above"):
        renderer.scale(state, 400.0)


@pytest.mark.parametrize("task,target", [("lamp_replacement", "bulb"), ("bottle_capping", "cap"),
                                         ("blind_cube_search", "box 1")])
def test_reach_target_grows_and_moves_to_the_grip_point(task: str, target: str) -> None:
    script, renderer = _episode(task, 1)
    reach = script.skills[0]
    grip = np.array(GRIP_POINT) * SIZE
    areas, distances = [], []
    for frac in (0.05, 0.35, 0.65, 1.0):
        t = reach.start_s + frac * (reach.end_s - reach.start_s) - 1e-3
        mask = _object_mask(renderer, script.scene_state(t), target)
        ys, xs = np.nonzero(mask)
        areas.append(mask.sum())
        distances.append(np.hypot(xs.mean() - grip[0], ys.mean() - grip[1]))
    assert all(b > a for a, b in zip(areas, areas[1:])), areas
    assert areas[-1] > 3 * areas[0]  # (the fingers hide part of it at the end)
    assert distances[-1] < 0.12 * SIZE[0] and distances[-1] < distances[0]


def test_grasp_closes_the_fingers_and_makes_contact() -> None:
    script, renderer = _episode("lamp_replacement", 2)
    grasp = script.skill("grasp bulb")
    before, after = script.scene_state(grasp.start_s), script.scene_state(grasp.end_s)
    assert after.gap < 0.7 * before.gap
    assert script.contact_state(grasp.start_s).shape is None
    assert script.contact_state(grasp.end_s - 1e-3).shape == "bulb"
    # The fingers are in view: closing them changes the lower image, where they are.
    closed = renderer.render(replace(before, gap=after.gap), 0)
    opened = renderer.render(before, 0)
    h = SIZE[1]
    assert mean_abs_diff(closed[int(0.6 * h):], opened[int(0.6 * h):]) > 5.0
    assert mean_abs_diff(closed[: int(0.3 * h)], opened[: int(0.3 * h)]) < 0.5


def test_align_ends_with_the_socket_under_the_gripper() -> None:
    script, renderer = _episode("lamp_replacement", 3)
    align = script.skill("align bulb")
    lamp = next(o for o in script.objects if o.kind == "lamp")
    grip = np.array(GRIP_POINT) * SIZE

    def offset(t: float) -> float:
        state = replace(script.scene_state(t), roll_rad=0.0)
        return float(np.linalg.norm(renderer.project(state, np.array([[lamp.x_mm, lamp.y_mm]]), lamp.height_mm)[0] - grip))

    px_at_640 = SIZE[0] / 640.0
    assert offset(align.start_s) > 10.0 * px_at_640  # the reach left it visibly off-centre
    assert offset(align.end_s) < 3.0 * px_at_640  # aligned to within the hand tremor
    z_before, z_end = script.tracks["cam_z"](align.end_s - 0.2), script.tracks["cam_z"](align.end_s)
    assert z_before - z_end > 5.0  # the seat: the bulb drops into the socket at the end


def test_inspected_boxes_look_alike() -> None:
    script, renderer = _episode("blind_cube_search", 11)  # the cube is in box 3: all boxes are inspected
    assert script.facts["cube_box"] == 3
    ends = [replace(script.scene_state(end), light_gain=1.0, light_tint=(1.0, 1.0, 1.0))
            for _, _, _, end, _ in script.facts["inspections"]]
    views = [renderer.render(s, 0) for s in ends]
    starts = [replace(script.scene_state(s.end_s), light_gain=1.0, light_tint=(1.0, 1.0, 1.0))
              for s in script.skills if s.name.startswith("reach box")]
    reach_views = [renderer.render(s, 0) for s in starts]
    between_boxes = max(mean_abs_diff(views[0], views[k]) for k in (1, 2))
    assert between_boxes < 4.0  # close-ups of box 1, 2, 3 differ by little more than noise and tremor
    # ... while the end of a reach (the box seen from further up) is clearly a different view.
    assert min(mean_abs_diff(views[k], reach_views[k]) for k in range(3)) > 2 * between_boxes


def test_the_end_of_a_reach_shows_which_box_and_the_inspection_does_not() -> None:
    script, renderer = _episode("blind_cube_search", 11)  # the cube is in box 3: all boxes are inspected
    assert script.facts["cube_box"] == 3
    reach_ends = [s.end_s for s in script.skills if s.name.startswith("reach box")]
    inspection_ends = [end for _, _, _, end, _ in script.facts["inspections"]]
    for k, end in enumerate(reach_ends, start=1):
        state = script.scene_state(end - 1e-3)
        masks = {j: _object_mask(renderer, state, f"box {j}") for j in (1, 2, 3)}
        centre_x = np.nonzero(masks[k])[1].mean()
        for j in (1, 2, 3):
            if abs(j - k) == 1:  # a neighbour is in view, on its own side of the image
                assert masks[j].sum() > 20, (k, j)
                assert (np.nonzero(masks[j])[1].mean() - centre_x) * (j - k) > 0, (k, j)
            elif j != k:
                assert masks[j].sum() == 0, (k, j)
    for k, end in enumerate(inspection_ends, start=1):  # the close-up shows only the inspected box
        state = script.scene_state(end - 1e-3)
        assert all(_object_mask(renderer, state, f"box {j}").sum() == 0 for j in (1, 2, 3) if j != k), k


def test_lighting_changes_brightness() -> None:
    renderer = SceneRenderer([WorldObject("cap", 0.0, 0.0, 36.0, 36.0, 18.0)], SIZE, np.random.default_rng(4))
    state = SceneState(0.0, 0.0, 0.0, 250.0, 0.0, OPEN_GAP)
    dim = renderer.render(replace(state, light_gain=0.7), 0).mean()
    bright = renderer.render(replace(state, light_gain=1.2), 0).mean()
    assert bright > 1.4 * dim


def test_rendering_is_deterministic() -> None:
    script, renderer = _episode("bottle_capping", 5)
    _, again = _episode("bottle_capping", 5)
    state = script.scene_state(4.0)
    assert np.array_equal(renderer.render(state, 3), again.render(state, 3))
    assert not np.array_equal(renderer.render(state, 3), renderer.render(state, 2))  # sensor noise


def test_invalid_arguments_name_the_field() -> None:
    with pytest.raises(ConfigError, match="at least 32x24"):
        SceneRenderer([], (16, 12))
    with pytest.raises(ConfigError, match="table_style"):
        SceneRenderer([], SIZE, table_style="marble")
    with pytest.raises(ConfigError, match="kind"):
        WorldObject("spoon", 0, 0, 1, 1, 1)
    with pytest.raises(ConfigError, match="width_mm"):
        WorldObject("cap", 0, 0, 0, 1, 1)
