"""The per-task episode scripts: how an episode of each of the paper's three tasks unfolds.

Each script lays out the objects of its task, then performs the task's skills one after another on a
:class:`~.script_builder.ScriptBuilder`, drawing every duration, speed, repeat count and force from the
builder's random generator, and returns the time its last motion ends. :data:`TASK_BUILDERS` maps each
of :data:`TASK_NAMES` to its script. Which modality shows each skill's end is described in
:mod:`.scripts`.
"""

from __future__ import annotations

import math
from dataclasses import replace
from typing import Callable

import numpy as np

from .scenes import PUZZLE_HOLE_FRACTIONS, held_gap
from .script_builder import ScriptBuilder, direction, palette
from .world import HeldObject, WorldObject

__all__ = ["TASK_NAMES", "TASK_BUILDERS", "BOX_SIZE_MM"]

TASK_NAMES = ("lamp_replacement", "bottle_capping", "blind_cube_search")


# ---------------------------------------------------------------------------------------------------
# Lamp replacement
# ---------------------------------------------------------------------------------------------------


def _ease_off_and_turn_back(b: ScriptBuilder, t: float, release_s: float, return_s: float, release_force: float,
                            hold_gap: float) -> float:
    """After a twist stroke ending at ``t``: the grip eases to ``release_force``, the wrist turns back to
    roll 0 (the same motion after every stroke, the last one included); returns when the wrist is back."""
    b.to(t, t + release_s, "smooth", force=release_force, twist=0.0, shear_x=0.0, gap=hold_gap + 0.05)
    back = t + release_s
    b.to(back, back + return_s, "smooth", roll=0.0)
    return back + return_s


def _lamp_replacement(b: ScriptBuilder) -> float:
    rng = b.rng
    holder_xy = np.array([b.uniform(-200.0, -60.0), b.uniform(-80.0, 80.0)])
    lamp_xy = holder_xy + direction(rng, 0.0, 0.6) * b.uniform(220.0, 330.0)
    holder = b.add(WorldObject("holder", *holder_xy, 46.0, 46.0, 62.0, color=palette(rng, [(0.45, 0.45, 0.48), (0.2, 0.2, 0.22)]), label="holder"))
    bulb_height = holder.height_mm + b.uniform(46.0, 52.0)
    lamp = b.add(WorldObject("lamp", *lamp_xy, 160.0, 160.0, b.uniform(165.0, 185.0),
                             color=palette(rng, [(0.92, 0.88, 0.78), (0.85, 0.86, 0.88), (0.25, 0.25, 0.27)]),
                             label="lamp socket"))
    bulb_template = WorldObject("bulb", *holder_xy, 60.0, 60.0, bulb_height,
                                color=palette(rng, [(0.95, 0.93, 0.84), (0.92, 0.92, 0.95)], 0.02), label="bulb")
    start_xy = holder_xy + np.array([b.uniform(-120.0, 120.0), b.uniform(70.0, 170.0)])
    b.start(*start_xy, z=b.uniform(430.0, 540.0), roll=b.uniform(-0.08, 0.08))
    g = b.grip_distance_mm

    t = b.motion(0.3, 0.8)
    t = b.reach("reach bulb", t, *holder_xy, z=bulb_height + g + b.uniform(45.0, 70.0), duration=b.motion(1.5, 4.0))
    t = b.grasp("grasp bulb", t, bulb_template, "bulb", b.grasp_force)
    bulb = b.add(replace(bulb_template, visible_until_s=t))
    hold_from = t

    # Reach the socket with the bulb: its screw base (~90 mm below the glass top) hangs over the shade.
    seat_z = lamp.height_mm + g + 65.0
    miss = direction(rng, 0.0, math.pi) * b.uniform(6.0, 12.0)  # a reach never ends perfectly aligned
    reach_end_xy = lamp_xy + miss
    t = b.reach("reach lamp socket", t, *reach_end_xy, z=seat_z + b.uniform(25.0, 40.0),
                duration=b.motion(1.5, 3.5), lift_mm=b.uniform(40.0, 80.0))
    b.to(hold_from, t, "smooth", shear_y=b.uniform(0.8, 1.6))  # lifted: the bulb's weight shears the gel

    # Align: two corrections, then the bulb drops into the socket (the visible termination).
    duration = b.uniform(0.8, 1.8)
    start, end = t, t + duration
    mid = start + 0.55 * duration
    seat = end - 0.2
    b.to(start, mid, "smooth", cam_x=lamp_xy[0] + 0.3 * miss[0], cam_y=lamp_xy[1] + 0.3 * miss[1])
    b.to(mid, seat, "smooth", cam_x=lamp_xy[0], cam_y=lamp_xy[1])
    b.to(start, seat, "smooth", cam_z=seat_z + 8.0, roll=0.0)
    b.to(seat, end, "in", cam_z=seat_z)
    b.to(seat, end, "smooth", shear_y=-b.uniform(0.8, 1.5))  # the socket pushes the bulb up into the grip
    b.skill("align bulb", start, end)
    t = end

    # Twist: identical strokes; the last one ends against the end of the thread.
    n = int(rng.integers(b.config.min_repeats, b.config.max_repeats + 1))
    amplitude = b.uniform(0.95, 1.45)
    stroke_s, return_s = b.uniform(0.75, 1.05), b.uniform(0.35, 0.55)
    release_s, regrasp_s = 0.15, 0.15
    # Grip force while twisting differs a lot between demonstrations, more than the final rise: a single
    # tactile frame of a final twist looks like normal twisting of a firmer-gripping episode.
    base_force = b.uniform(0.30, 0.90)
    release_force = b.uniform(0.06, 0.15)
    twist_shear = b.uniform(0.03, 0.08)
    stroke_shear = b.uniform(0.5, 1.2)
    build_s = min(b.uniform(0.3, 0.6), stroke_s - 0.2)
    rise = b.uniform(0.14, 0.24)
    hold_gap = held_gap(bulb, g)
    # After every stroke the grip eases off, the wrist turns back, and the hand pauses (0.1-0.9 s) before
    # it grips again; after the last stroke it does the same before letting go. So for a while after the
    # twist has ended, camera and touch show what they show between strokes: only the memory of the
    # twist's end tells the two apart (docs/cue_probes.md, ``twist_done_matched``).
    pause = (0.1, 0.9)
    twist_start = t
    b.to(t, t + 0.12, "smooth", force=base_force, shear_y=0.0, shear_x=stroke_shear)
    strokes, returns = [], []
    for k in range(n):
        stroke_end = t + stroke_s
        b.to(t, stroke_end, "smooth", roll=amplitude)
        b.to(t, t + 0.2, "smooth", twist=twist_shear)
        strokes.append([round(t, 6), round(stroke_end, 6)])
        if k == n - 1:
            # Resistance builds as the thread ends, then levels off at the stop: the rise is a trend over
            # the last 0.3-0.6 s, nearly flat in the final few frames (two frames see little of it).
            build = stroke_end - build_s
            knee = stroke_end - 0.25 * build_s
            force_now = b.now("force")
            b.to(build, knee, "smooth", force=force_now + 0.92 * rise, twist=twist_shear * b.uniform(1.3, 1.7),
                 shear_x=stroke_shear * 1.3)
            b.to(knee, stroke_end, "out", force=force_now + rise)
            t = stroke_end
            break
        regrasp = _ease_off_and_turn_back(b, stroke_end, release_s, return_s, release_force, hold_gap) \
            + b.uniform(*pause)
        returns.append([round(stroke_end, 6), round(regrasp, 6)])
        cycle_force = base_force * (1.0 + float(rng.normal(0.0, 0.04)))
        b.to(regrasp, regrasp + regrasp_s, "smooth", gap=hold_gap, force=cycle_force, shear_x=stroke_shear)
        t = regrasp + regrasp_s
    b.skill("twist bulb", twist_start, t)

    # Tail: ease off, turn back and pause as after every stroke, then let go (the bulb stays in the
    # socket) and retract.
    release_at = _ease_off_and_turn_back(b, t, release_s, return_s, release_force, hold_gap) + b.uniform(*pause)
    b.facts.update(n_twists=n, twist_strokes=strokes, twist_returns=returns,
                   final_return=[round(t, 6), round(release_at, 6)], final_build_start_s=round(t - build_s, 6),
                   final_build_s=round(build_s, 6), final_force_rise=round(rise, 6),
                   twist_base_force=round(base_force, 6))
    b.held.append(HeldObject(bulb, hold_from, release_at, g))
    b.add(bulb.placed(*lamp_xy, height_mm=seat_z - g, from_s=release_at))
    t = b.release(release_at)
    b.close_contact(t)
    b.to(release_at + 0.1, t + b.motion(0.7, 1.1), "smooth", cam_z=seat_z + b.uniform(70.0, 110.0))
    return b.tracks["cam_z"].end_s


# ---------------------------------------------------------------------------------------------------
# Bottle capping
# ---------------------------------------------------------------------------------------------------


def _bottle_capping(b: ScriptBuilder) -> float:
    rng = b.rng
    cap_xy = np.array([b.uniform(-200.0, -60.0), b.uniform(-80.0, 80.0)])
    bottle_xy = cap_xy + direction(rng, 0.0, 0.7) * b.uniform(200.0, 310.0)
    cap_diameter = b.uniform(33.0, 39.0)
    cap_template = WorldObject("cap", *cap_xy, cap_diameter, cap_diameter, 18.0,
                               color=palette(rng, [(0.8, 0.12, 0.1), (0.1, 0.3, 0.75), (0.92, 0.92, 0.9),
                                                    (0.1, 0.55, 0.2), (0.95, 0.55, 0.1)]), label="cap")
    bottle_diameter = b.uniform(64.0, 76.0)
    bottle = b.add(WorldObject("bottle", *bottle_xy, bottle_diameter, bottle_diameter, b.uniform(185.0, 220.0),
                               color=palette(rng, [(0.72, 0.85, 0.78), (0.8, 0.82, 0.86), (0.45, 0.3, 0.15)]),
                               label="bottle"))
    start_xy = cap_xy + np.array([b.uniform(-120.0, 120.0), b.uniform(70.0, 170.0)])
    b.start(*start_xy, z=b.uniform(420.0, 520.0), roll=b.uniform(-0.08, 0.08))
    g = b.grip_distance_mm

    t = b.motion(0.3, 0.8)
    t = b.reach("reach bottle cap", t, *cap_xy, z=cap_template.height_mm + g + b.uniform(45.0, 70.0),
                duration=b.motion(1.5, 4.0))
    t = b.grasp("grasp cap", t, cap_template, "cap", b.grasp_force)
    cap = b.add(replace(cap_template, visible_until_s=t))
    hold_from = t

    seat_z = bottle.height_mm + g + cap.height_mm - 8.0  # the cap overlaps the neck by 8 mm when seated
    miss = direction(rng, 0.0, math.pi) * b.uniform(5.0, 10.0)
    t = b.reach("reach bottle", t, bottle_xy[0] + miss[0], bottle_xy[1] + miss[1], z=seat_z + b.uniform(25.0, 40.0),
                duration=b.motion(1.5, 3.5), lift_mm=b.uniform(40.0, 80.0))
    b.to(hold_from, t, "smooth", shear_y=b.uniform(0.4, 0.9))  # lifted: the cap's weight

    duration = b.uniform(0.8, 1.8)
    start, end = t, t + duration
    mid, seat = start + 0.55 * duration, end - 0.2
    b.to(start, mid, "smooth", cam_x=bottle_xy[0] + 0.3 * miss[0], cam_y=bottle_xy[1] + 0.3 * miss[1])
    b.to(mid, seat, "smooth", cam_x=bottle_xy[0], cam_y=bottle_xy[1])
    b.to(start, seat, "smooth", cam_z=seat_z + 6.0, roll=0.0)
    b.to(seat, end, "in", cam_z=seat_z)
    b.to(seat, end, "smooth", shear_y=-b.uniform(0.6, 1.2))
    b.skill("align cap", start, end)
    t = end

    # Slide: near-identical strokes; the cap slips (touch) during the last one.
    n = int(rng.integers(b.config.min_repeats, b.config.max_repeats + 1))
    stroke_s = b.uniform(0.55, 0.85)
    amplitude = b.uniform(3.0, 6.0)
    axis = direction(rng, 0.0, math.pi)
    drag = b.uniform(1.2, 2.4)  # px: friction shears the gel against the motion
    ramp = 0.12
    slide_start = t
    base_xy = bottle_xy.copy()
    strokes = []
    slip_frames = int(rng.integers(3, 7))
    slip_s = slip_frames / 25.0
    jump = b.uniform(8.0, 13.0)  # px (320x240): about a third of the marker pitch
    # The cap slips roughly along the sliding axis (either way), never exactly along it.
    slip_angle = math.atan2(axis[1], axis[0]) + (math.pi if rng.random() < 0.5 else 0.0) + b.uniform(-0.4, 0.4)
    slip_dir = np.array([math.cos(slip_angle), math.sin(slip_angle)])
    for k in range(n):
        half = t + stroke_s / 2.0
        stroke_end = t + stroke_s
        out_xy = base_xy + amplitude * axis
        b.to(t, half, "smooth", cam_x=out_xy[0], cam_y=out_xy[1])
        b.to(half, stroke_end, "smooth", cam_x=base_xy[0], cam_y=base_xy[1])
        strokes.append([round(t, 6), round(stroke_end, 6)])
        forward_shear = -drag * axis
        b.to(t, t + ramp, "smooth", shear_x=forward_shear[0], shear_y=forward_shear[1])
        if k < n - 1:
            b.to(half, half + ramp, "smooth", shear_x=-forward_shear[0], shear_y=-forward_shear[1])
            t = stroke_end
            continue
        # The slip: anywhere in the stroke after the drag has built up, but not during a reversal.
        slip_at = t + b.uniform(0.3, 0.85) * stroke_s
        if half - 0.02 <= slip_at < half + ramp + 0.02:
            slip_at = half + ramp + 0.03
        if slip_at >= half + ramp:
            b.to(half, half + ramp, "smooth", shear_x=-forward_shear[0], shear_y=-forward_shear[1])
        peak = slip_at + 0.4 * slip_s
        settle = slip_at + slip_s
        shear_now = np.array([b.now("shear_x"), b.now("shear_y")])
        peak_shear = shear_now + jump * slip_dir
        residual = shear_now * 0.2 + 0.2 * jump * slip_dir
        b.to(slip_at, peak, "out", shear_x=peak_shear[0], shear_y=peak_shear[1])
        b.to(peak, settle, "smooth", shear_x=residual[0], shear_y=residual[1])
        b.to(slip_at, peak, "out", imprint_dx=0.3 * jump * slip_dir[0], imprint_dy=0.3 * jump * slip_dir[1])
        b.to(slip_at, peak, "smooth", force=b.grasp_force - 0.1)
        b.to(peak, settle, "smooth", force=b.grasp_force + 0.05)
        # The skill ends once the slip has settled (the cap sits on the thread), as an annotator marks it:
        # the discrete target's ramp over the last frames then covers the slip, the cue that ends it.
        b.skill("slide cap", slide_start, settle)
        b.facts.update(n_slides=n, slide_strokes=strokes, slip_start_s=round(slip_at, 6),
                       slip_peak_s=round(peak, 6), slip_end_s=round(settle, 6), slip_frames=slip_frames,
                       slip_jump_px=round(jump, 6))
        # The cap drops onto the thread and the sliding stops.
        stop = max(settle, b.tracks["cam_x"].end_s)
        b.to(stop, stop + 0.3, "smooth", cam_x=base_xy[0], cam_y=base_xy[1], cam_z=seat_z - 4.0)
        t = stop + 0.3
    # Tail: the final twist of the cap, then let go and retract.
    twist_end = t + b.uniform(0.7, 1.0)
    b.to(t, twist_end, "smooth", roll=b.uniform(1.0, 1.5))
    b.to(t, t + 0.2, "smooth", twist=b.uniform(0.04, 0.07))
    release_at = twist_end + 0.05
    b.held.append(HeldObject(cap, hold_from, release_at, g))
    b.add(cap.placed(*bottle_xy, height_mm=bottle.height_mm + 10.0, from_s=release_at))
    t = b.release(release_at)
    b.close_contact(t)
    b.to(t, t + b.motion(0.7, 1.1), "smooth", cam_z=seat_z + b.uniform(70.0, 110.0))
    return b.tracks["cam_z"].end_s


# ---------------------------------------------------------------------------------------------------
# Blind cube search
# ---------------------------------------------------------------------------------------------------

BOX_SIZE_MM = 130.0


def _blind_cube_search(b: ScriptBuilder) -> float:
    rng = b.rng
    # At the end of a reach the camera is high enough to see the neighbouring boxes at the image edges
    # (box 2 has one on each side, box 1 only one to its right, box 3 only one to its left), as a wrist
    # camera over a real row of boxes does; in the close-up of an inspection no neighbour is in view. So
    # which box is being inspected is not readable from the inspection itself: the retained window of
    # the reach that led to it tells (docs/cue_probes.md, ``which_box_approach``).
    spacing = b.uniform(205.0, 230.0)
    row_angle = b.uniform(-0.12, 0.12)
    row_dir = np.array([math.cos(row_angle), math.sin(row_angle)])
    origin = np.array([b.uniform(-330.0, -250.0), b.uniform(-60.0, 20.0)])
    cover = palette(rng, [(0.28, 0.3, 0.36), (0.35, 0.3, 0.28), (0.22, 0.24, 0.22)], 0.02)
    box_height = 95.0
    boxes = []
    for k in range(3):
        xy = origin + row_dir * spacing * k + rng.normal(0.0, 10.0, 2)
        boxes.append(b.add(WorldObject("box", *xy, BOX_SIZE_MM, BOX_SIZE_MM, box_height,
                                       angle_rad=row_angle + b.uniform(-0.07, 0.07), color=cover,
                                       label=f"box {k + 1}")))
    side = 1.0 if rng.random() < 0.5 else -1.0  # the puzzle box is in front of or behind the row
    puzzle_xy = origin + row_dir * spacing + np.array([-row_dir[1], row_dir[0]]) * side * b.uniform(230.0, 290.0)
    puzzle_angle = row_angle + b.uniform(-0.1, 0.1)
    puzzle = b.add(WorldObject("puzzle_box", *puzzle_xy, 190.0, 110.0, 70.0, angle_rad=puzzle_angle,
                               color=palette(rng, [(0.15, 0.3, 0.7), (0.75, 0.15, 0.12), (0.15, 0.55, 0.25)]),
                               label="puzzle box"))
    hole_xy = puzzle_xy + PUZZLE_HOLE_FRACTIONS["square"] * puzzle.width_mm * np.array(
        [math.cos(puzzle_angle), math.sin(puzzle_angle)])
    cube_box = int(rng.integers(1, 4))
    distractors = ["cylinder", "pentagonal_prism"]
    rng.shuffle(distractors)
    contents = {}
    for k in (1, 2, 3):
        contents[k] = "cube" if k == cube_box else distractors.pop()
    # The cube is never seen on the table (it hides in a box); it shows up in the fingers once lifted out.
    cube = b.add(WorldObject("cube", 0.0, 0.0, 40.0, 40.0, 40.0,
                             color=palette(rng, [(0.88, 0.7, 0.42), (0.85, 0.2, 0.15), (0.95, 0.8, 0.2)]),
                             visible_from_s=math.inf, label="cube"))
    start_xy = origin + row_dir * spacing * b.uniform(0.3, 1.0) + np.array([0.0, b.uniform(120.0, 200.0) * -side])
    b.start(*start_xy, z=b.uniform(450.0, 560.0), roll=b.uniform(-0.08, 0.08))
    g = b.grip_distance_mm
    inspect_z = box_height + g - 45.0  # the fingers reach 45 mm into the box through the slit
    gap = held_gap(cube, g)

    t = b.motion(0.3, 0.8)
    inspections = []
    for k in (1, 2, 3):
        box = boxes[k - 1]
        duration = b.motion(1.5, 3.0) if k == 1 else b.motion(1.0, 2.2)
        t = b.reach(f"reach box {k}", t, box.x_mm, box.y_mm, z=box_height + b.uniform(240.0, 270.0),
                    duration=duration)
        # Inspect: push through the cover, close, squeeze until the shape can be told apart.
        duration = b.uniform(0.9, 1.6)
        start, end = t, t + duration
        touch = start + b.uniform(0.45, 0.6) * duration
        b.to(start, start + 0.5 * duration, "smooth", cam_z=inspect_z)
        b.to(start + 0.3 * duration, touch, "smooth", gap=gap * 1.02)
        b.to(touch, end, "smooth", gap=gap)
        identify_force = b.uniform(0.65, 0.85)
        b.to(touch, end, "in", force=identify_force)
        found = contents[k] == "cube"
        b.skill(f"inspect box {k}", start, end, outcome=1 if found else -1)
        inspections.append([k, contents[k], round(start, 6), round(end, 6), 1 if found else -1])
        b.open_contact(contents[k], touch)
        t = end
        if found:
            break  # the cube stays in the fingers until it is in the puzzle box
        # Withdraw: let go of the distractor and rise out of the box, drifting toward the next one.
        b.close_contact(b.release(t, 0.25))
        duration = b.motion(0.9, 1.6)
        drift = row_dir * spacing * b.uniform(0.1, 0.35)
        b.to(t, t + duration, "reach", cam_z=box_height + b.uniform(230.0, 300.0))
        b.to(t + 0.25, t + duration, "reach", cam_x=box.x_mm + drift[0], cam_y=box.y_mm + drift[1])
        b.skill(f"withdraw box {k}", t, t + duration)
        t += duration

    # Carry the cube to the puzzle box and insert it into the square hole.
    duration = b.motion(1.5, 3.0)
    start, end = t, t + duration
    pre_insert_z = puzzle.height_mm + g + cube.height_mm + b.uniform(25.0, 40.0)
    lift_end = start + 0.35 * duration
    b.to(start, lift_end, "smooth", cam_z=box_height + g + cube.height_mm + 60.0)
    b.to(lift_end, end, "smooth", cam_z=pre_insert_z)
    b.to(start + 0.15 * duration, end, "reach", cam_x=hole_xy[0], cam_y=hole_xy[1])
    b.to(start, lift_end, "smooth", force=b.now("force") + 0.05)  # the cube's weight when lifted
    out_of_box = start + 0.2 * duration  # from here on the cube is visible in the fingers
    b.skill("reach puzzle box", start, end)
    duration = max(0.6, b.motion(0.8, 1.4))
    start, end = end, end + duration
    b.to(start, end, "smooth", cam_z=puzzle.height_mm + g + cube.height_mm - 30.0)
    b.to(start + 0.5 * duration, end, "smooth", shear_y=-b.uniform(1.5, 2.5))  # the walls of the hole rub
    b.skill("insert cube", start, end)
    b.facts.update(cube_box=cube_box, box_contents={str(k): v for k, v in contents.items()},
                   inspections=inspections)
    release_at = end + b.uniform(0.1, 0.2)
    b.held.append(HeldObject(cube, out_of_box, release_at, g))
    b.add(cube.placed(*hole_xy, height_mm=puzzle.height_mm + 10.0, from_s=release_at))
    t = b.release(release_at)
    b.close_contact(t)
    b.to(t, t + b.motion(0.7, 1.1), "smooth", cam_z=pre_insert_z + b.uniform(60.0, 100.0))
    return b.tracks["cam_z"].end_s


TASK_BUILDERS: dict[str, Callable[[ScriptBuilder], float]] = {
    "lamp_replacement": _lamp_replacement,
    "bottle_capping": _bottle_capping,
    "blind_cube_search": _blind_cube_search,
}
