"""Episode scripts: the skill timeline of a synthetic episode and the motion and contact behind it.

A script says *what happens when*; the renderers only draw it. :func:`build_script` draws an episode of
one of the three paper tasks from a random generator: the layout of the objects, the durations and
speeds of every skill, the number of twists / slides, which box hides the cube, the grip forces, the
lighting. The result, an :class:`EpisodeScript`, maps any time ``t`` (seconds from the episode start, on
the true clock that the RGB camera stamps) to a :class:`~.world.SceneState` for the camera and a
:class:`~.world.ContactState` for the GelSights, and lists the skills with their true start and end.

How each skill's termination is made observable (and in which modality only):

* **reach / withdraw** (continuous): the camera flies to / from its target; the target grows and moves
  to the grip point of the image. **grasp**: the camera descends, the fingers close, contact appears in
  touch and the grip force rises to a stable level at the end.
* **align** (discrete, RGB): small corrections bring the held object concentric with the opening; it
  ends when the object drops into the seat (a visible step in scale).
* **twist bulb** (discrete, touch): 2-6 strokes with identical motion (the camera view repeats exactly);
  during each stroke the contact is stable (small wobble), and only during the last stroke does the
  grip force rise, over its final 0.3-0.6 s, together with the torsional shear: a *trend* across tactile
  frames whose per-frame values overlap normal twisting of other episodes.
* **slide cap** (discrete, touch): 2-6 near-identical sliding strokes; the end is a slip: for 3-6
  tactile frames the marker field jumps and relaxes while the camera image barely changes.
* **inspect box k** (conditional, touch): the boxes look alike; while the grip force rises, the hidden
  object's end face (square, circle or pentagon) appears in the imprint; the skill ends when the force
  reaches the level that identifies the shape. Outcome +1 (cube: carry it to the puzzle box) or -1
  (release, withdraw, go to the next box).

Durations of free-space motion scale with :attr:`ScriptConfig.motion_time_scale` (used by the small
sample set); contact timings never scale, so the tactile phenomena keep their physical time constants.
"""

from __future__ import annotations

import bisect
import math
from dataclasses import dataclass, field, replace
from typing import Any, Callable, Mapping

import numpy as np

from ..recordings.annotations import EpisodeAnnotation, SkillInstance, validate_annotation
from ..errors import ConfigError
from ..tasks import builtin_task
from .scenes import OPEN_GAP, PUZZLE_HOLE_FRACTIONS, held_gap
from .world import ContactState, HeldObject, SceneState, WorldObject

__all__ = [
    "EASES",
    "TASK_NAMES",
    "Track",
    "Wobble",
    "ScriptConfig",
    "ScriptedSkill",
    "ContactPhase",
    "EpisodeScript",
    "build_script",
]

TASK_NAMES = ("lamp_replacement", "bottle_capping", "blind_cube_search")


def _minjerk(x: float) -> float:
    return x * x * x * (10.0 + x * (-15.0 + 6.0 * x))


#: Easing profiles tau in [0, 1] -> [0, 1]. "reach" keeps some velocity at both ends (a human reach
#: never really stands still), so that every instant of a reach looks different from the previous one.
EASES: Mapping[str, Callable[[float], float]] = {
    "linear": lambda x: x,
    "smooth": lambda x: x * x * (3.0 - 2.0 * x),
    "minjerk": _minjerk,
    "reach": lambda x: 0.3 * x + 0.7 * _minjerk(x),
    "in": lambda x: x * x,
    "out": lambda x: 1.0 - (1.0 - x) * (1.0 - x),
}


class Track:
    """A scalar signal of time: constant, except during chronological, non-overlapping transitions."""

    def __init__(self, name: str, initial: float) -> None:
        self.name = name
        self.initial = float(initial)
        self._starts: list[float] = []
        self._segments: list[tuple[float, float, float, float, Callable[[float], float]]] = []

    @property
    def end_s(self) -> float:
        return self._segments[-1][1] if self._segments else -math.inf

    @property
    def final(self) -> float:
        return self._segments[-1][3] if self._segments else self.initial

    def move_to(self, value: float, t0: float, t1: float, ease: str = "smooth") -> None:
        """Go from the current value to ``value`` during ``[t0, t1]``."""
        if ease not in EASES:
            raise ConfigError(f"track {self.name!r}: unknown ease {ease!r}; known: {sorted(EASES)}")
        if t1 < t0:
            raise ConfigError(f"track {self.name!r}: transition ends at {t1} before it starts at {t0}")
        if t0 < self.end_s - 1e-9:
            raise ConfigError(f"track {self.name!r}: transition at {t0:.3f} s overlaps the previous one "
                              f"ending at {self.end_s:.3f} s")
        self._starts.append(float(t0))
        self._segments.append((float(t0), float(t1), self.final, float(value), EASES[ease]))

    def __call__(self, t: float) -> float:
        i = bisect.bisect_right(self._starts, t) - 1
        if i < 0:
            return self.initial
        t0, t1, v0, v1, ease = self._segments[i]
        if t >= t1:
            return v1
        return v0 + (v1 - v0) * ease((t - t0) / (t1 - t0))


class Wobble:
    """A smooth zero-mean random signal: a few sinusoids with random frequencies and phases."""

    def __init__(self, rng: np.random.Generator, amplitude: float, freq_hz: tuple[float, float], terms: int = 4) -> None:
        self.freqs = rng.uniform(*freq_hz, size=terms) * 2.0 * math.pi
        self.phases = rng.uniform(0.0, 2.0 * math.pi, size=terms)
        weights = rng.uniform(0.5, 1.0, size=terms)
        self.weights = amplitude * weights / math.sqrt(float(np.sum(weights**2)) / 2.0)  # RMS ~ amplitude/sqrt2

    def __call__(self, t: float) -> float:
        return float(np.dot(self.weights, np.sin(self.freqs * t + self.phases)))


@dataclass(frozen=True)
class ScriptConfig:
    """What kind of episodes :func:`build_script` draws."""

    #: Multiplies the durations of free-space motion (reach, withdraw, idle); contact timings are kept.
    motion_time_scale: float = 1.0
    #: Range of the number of twist strokes (lamp) and sliding strokes (bottle) per episode.
    min_repeats: int = 2
    max_repeats: int = 6

    def __post_init__(self) -> None:
        if not 0.2 <= self.motion_time_scale <= 3.0:
            raise ConfigError(f"ScriptConfig.motion_time_scale must be in [0.2, 3], got {self.motion_time_scale}")
        if not 1 <= self.min_repeats <= self.max_repeats <= 12:
            raise ConfigError(f"ScriptConfig needs 1 <= min_repeats <= max_repeats <= 12, got "
                              f"min_repeats={self.min_repeats}, max_repeats={self.max_repeats}")


@dataclass(frozen=True)
class ScriptedSkill:
    """One executed skill on the true clock (seconds from the episode start)."""

    name: str
    start_s: float
    end_s: float
    outcome: int = 1


@dataclass(frozen=True)
class ContactPhase:
    """``shape`` is between the fingers during ``[from_s, until_s)`` (force comes from the force track)."""

    shape: str
    from_s: float
    until_s: float
    scale: float = 1.0
    angle_rad: float = 0.0
    offset_px: tuple[float, float] = (0.0, 0.0)


_TRACKS = ("cam_x", "cam_y", "cam_z", "roll", "gap", "force", "shear_x", "shear_y", "twist", "imprint_dx",
           "imprint_dy")


@dataclass
class EpisodeScript:
    """A fully determined episode: skills, world, and the state of camera and touch at any time."""

    task: str
    duration_s: float
    skills: tuple[ScriptedSkill, ...]
    objects: tuple[WorldObject, ...]
    held: tuple[HeldObject, ...]
    contacts: tuple[ContactPhase, ...]
    facts: dict[str, Any]
    tracks: dict[str, Track]
    #: Room lighting parameters (see :meth:`light`).
    lighting: dict[str, Any]
    #: Hand tremor added to the camera pose: x, y, z (mm) and roll (rad).
    tremor: tuple[Wobble, Wobble, Wobble, Wobble] = field(repr=False)
    #: Relative grip-force tremor and the shear wobble (x, y px) on top of the force/shear tracks.
    force_wobble: Wobble = field(repr=False)
    shear_wobble: tuple[Wobble, Wobble] = field(repr=False)

    def skill(self, name: str) -> ScriptedSkill:
        for s in self.skills:
            if s.name == name:
                return s
        raise ConfigError(f"{self.task} episode has no executed skill {name!r}; executed: "
                          f"{[s.name for s in self.skills]}")

    def _held_at(self, t: float) -> HeldObject | None:
        for h in self.held:
            if h.from_s <= t < h.until_s:
                return h
        return None

    def light(self, t: float) -> tuple[float, tuple[float, float, float]]:
        p = self.lighting
        gain = p["gain"] * (1.0 + p["drift"] * math.sin(2.0 * math.pi * t / p["period_s"] + p["phase"]))
        if p["dip_depth"] > 0.0:  # someone leans over the table: a passing shadow
            gain *= 1.0 - p["dip_depth"] * math.exp(-0.5 * ((t - p["dip_s"]) / p["dip_width_s"]) ** 2)
        drift = math.sin(2.0 * math.pi * t / p["tint_period_s"])
        tint = tuple(float(c + d * drift) for c, d in zip(p["tint"], p["tint_drift"]))
        return gain, tint  # type: ignore[return-value]

    def scene_state(self, t: float) -> SceneState:
        tr = self.tracks
        tx, ty, tz, troll = self.tremor
        gain, tint = self.light(t)
        return SceneState(
            t_s=t,
            cam_x_mm=tr["cam_x"](t) + tx(t),
            cam_y_mm=tr["cam_y"](t) + ty(t),
            cam_z_mm=tr["cam_z"](t) + tz(t),
            roll_rad=tr["roll"](t) + troll(t),
            gap=tr["gap"](t),
            held=self._held_at(t),
            light_gain=gain,
            light_tint=tint,
        )

    def contact_state(self, t: float) -> ContactState:
        phase = next((c for c in self.contacts if c.from_s <= t < c.until_s), None)
        if phase is None:
            return ContactState()
        tr = self.tracks
        force = tr["force"](t) * (1.0 + self.force_wobble(t))
        if force <= 1e-3:
            return ContactState()
        sx, sy = self.shear_wobble
        return ContactState(
            shape=phase.shape,
            force=float(force),
            shear_px=(tr["shear_x"](t) + sx(t), tr["shear_y"](t) + sy(t)),
            twist_rad=tr["twist"](t),
            angle_rad=phase.angle_rad,
            scale=phase.scale,
            offset_px=(phase.offset_px[0] + tr["imprint_dx"](t), phase.offset_px[1] + tr["imprint_dy"](t)),
        )

    def to_annotation(self, episode: str, t0_ns: int) -> EpisodeAnnotation:
        """The skills as an :class:`EpisodeAnnotation` with stamps ``t0_ns + t`` (validated)."""
        task = builtin_task(self.task)
        instances = tuple(
            SkillInstance(
                skill=s.name,
                progress_type=task.skill(s.name).progress_type,
                start_ns=int(t0_ns + round(s.start_s * 1e9)),
                end_ns=int(t0_ns + round(s.end_s * 1e9)),
                outcome=int(s.outcome),
            )
            for s in self.skills
        )
        annotation = EpisodeAnnotation(task=self.task, episode=episode, skills=instances, clock="rgb")
        validate_annotation(annotation, task, source=episode)
        return annotation


class _Builder:
    """Mutable helper that the per-task scripts use to lay down tracks and skills in time order."""

    def __init__(self, task: str, rng: np.random.Generator, config: ScriptConfig) -> None:
        self.task = task
        self.rng = rng
        self.config = config
        self.tracks = {name: Track(name, 0.0) for name in _TRACKS}
        self.skills: list[ScriptedSkill] = []
        self.objects: list[WorldObject] = []
        self.held: list[HeldObject] = []
        self.contacts: list[ContactPhase] = []
        self.facts: dict[str, Any] = {}
        # Per-episode constants of the gripper and the demonstrator.
        self.grip_distance_mm = float(rng.uniform(95.0, 108.0))  # camera to the top of a grasped object
        self.grasp_force = float(rng.uniform(0.45, 0.7))
        self._pending_contact: tuple[str, float] | None = None  # (shape, touch time) of the open contact

    # -- time and motion ------------------------------------------------------------------------------
    def motion(self, lo: float, hi: float) -> float:
        return float(self.rng.uniform(lo, hi)) * self.config.motion_time_scale

    def uniform(self, lo: float, hi: float) -> float:
        return float(self.rng.uniform(lo, hi))

    def start(self, x: float, y: float, z: float, roll: float, gap: float = OPEN_GAP) -> None:
        for name, value in (("cam_x", x), ("cam_y", y), ("cam_z", z), ("roll", roll), ("gap", gap)):
            self.tracks[name].initial = value

    def to(self, t0: float, t1: float, ease: str = "smooth", **values: float) -> None:
        for name, value in values.items():
            self.tracks[name].move_to(value, t0, t1, ease)

    def now(self, name: str) -> float:
        return self.tracks[name].final

    def skill(self, name: str, start: float, end: float, outcome: int = 1) -> None:
        self.skills.append(ScriptedSkill(name, start, end, outcome))

    def add(self, obj: WorldObject) -> WorldObject:
        self.objects.append(obj)
        return obj

    def contact(self, shape: str, from_s: float, until_s: float, scale_jitter: float = 0.06) -> None:
        self.contacts.append(ContactPhase(
            shape=shape,
            from_s=from_s,
            until_s=until_s,
            scale=self.uniform(1.0 - scale_jitter, 1.0 + scale_jitter),
            angle_rad=self.uniform(-math.pi, math.pi) if shape in ("cube", "pentagonal_prism") else self.uniform(-0.3, 0.3),
            offset_px=(self.uniform(-14.0, 14.0), self.uniform(-10.0, 10.0)),
        ))

    # -- reusable skill motions -------------------------------------------------------------------
    def reach(self, name: str, t: float, x: float, y: float, z: float, duration: float,
              lift_mm: float = 0.0) -> float:
        """Fly to (x, y, z) (optionally over a lift arc); returns the end time."""
        end = t + duration
        self.to(t, end, "reach", cam_x=x, cam_y=y)
        if lift_mm > 0.0:
            top = max(self.now("cam_z"), z) + lift_mm
            self.to(t, t + 0.4 * duration, "smooth", cam_z=top)
            self.to(t + 0.4 * duration, end, "smooth", cam_z=z)
        else:
            self.to(t, end, "reach", cam_z=z)
        self.to(t, end, "smooth", roll=self.uniform(-0.04, 0.04))
        self.skill(name, t, end)
        return end

    def grasp(self, name: str, t: float, obj: WorldObject, shape: str, force: float) -> float:
        """Descend onto ``obj``, close the fingers, build up grip force; returns the end time.

        The skill ends when the force is stable (the paper's "stable grasp is established").
        """
        duration = self.uniform(0.7, 1.3)
        end = t + duration
        descend_end = t + 0.55 * duration
        self.to(t, descend_end, "smooth", cam_z=obj.height_mm + self.grip_distance_mm)
        gap = held_gap(obj, self.grip_distance_mm)
        close_start = t + 0.35 * duration
        touch = t + 0.72 * duration
        self.to(close_start, touch, "smooth", gap=gap * 1.02)
        self.to(touch, end, "smooth", gap=gap)
        self.to(touch, end, "out", force=force)
        self.skill(name, t, end)
        self.open_contact(shape, touch)
        return end

    def release(self, t: float, duration: float = 0.3) -> float:
        end = t + duration
        self.to(t, end, "smooth", force=0.0, gap=OPEN_GAP, twist=0.0, shear_x=0.0, shear_y=0.0)
        return end

    def open_contact(self, shape: str, touch: float) -> None:
        """``shape`` touches the gel at ``touch``; the contact lasts until :meth:`close_contact`."""
        if self._pending_contact is not None:
            raise ConfigError(f"{self.task}: a contact with {self._pending_contact[0]!r} is still open")
        self._pending_contact = (shape, touch)
        self.facts.setdefault("contact_onsets_s", []).append(round(touch, 6))

    def close_contact(self, until: float) -> None:
        """End the contact that the last grasp (or a successful inspection) opened."""
        if self._pending_contact is None:
            raise ConfigError(f"{self.task}: close_contact without an open contact")
        shape, touch = self._pending_contact
        self._pending_contact = None
        self.contact(shape, touch, until)

    def finish(self, t: float, lighting_rng: np.random.Generator) -> EpisodeScript:
        """The script of an episode whose last motion ends at ``t``; lighting and tremor from ``lighting_rng``."""
        if self._pending_contact is not None:
            raise ConfigError(f"{self.task}: the contact with {self._pending_contact[0]!r} was never closed")
        duration = t + self.motion(0.2, 0.4)
        rng = lighting_rng
        lighting = {
            "gain": float(rng.uniform(0.72, 1.22)),
            "drift": float(rng.uniform(0.02, 0.08)),
            "period_s": float(rng.uniform(4.0, 12.0)),
            "phase": float(rng.uniform(0.0, 2.0 * math.pi)),
            "dip_depth": float(rng.uniform(0.08, 0.2)) if rng.random() < 0.5 else 0.0,
            "dip_s": float(rng.uniform(0.0, duration)),
            "dip_width_s": float(rng.uniform(0.5, 1.5)),
            "tint": [float(1.0 + rng.normal(0.0, 0.05)), 1.0, float(1.0 + rng.normal(0.0, 0.06))],
            "tint_drift": [float(rng.normal(0.0, 0.015)), 0.0, float(rng.normal(0.0, 0.015))],
            "tint_period_s": float(rng.uniform(8.0, 20.0)),
        }
        tremor = (
            Wobble(rng, 0.5, (0.4, 2.5)),  # mm
            Wobble(rng, 0.5, (0.4, 2.5)),  # mm
            Wobble(rng, 0.4, (0.4, 2.0)),  # mm
            Wobble(rng, 0.004, (0.3, 1.5)),  # rad
        )
        self.facts["grip_distance_mm"] = round(self.grip_distance_mm, 4)
        return EpisodeScript(
            task=self.task,
            duration_s=duration,
            skills=tuple(self.skills),
            objects=tuple(self.objects),
            held=tuple(self.held),
            contacts=tuple(self.contacts),
            facts=self.facts,
            tracks=self.tracks,
            lighting=lighting,
            tremor=tremor,
            # Grip tremor: fast enough (4-9 Hz) to average out over a 0.4 s window, unlike a real trend.
            force_wobble=Wobble(rng, float(rng.uniform(0.015, 0.03)), (4.0, 9.0)),
            shear_wobble=(Wobble(rng, 0.2, (1.0, 4.0)), Wobble(rng, 0.2, (1.0, 4.0))),
        )


def _palette(rng: np.random.Generator, colours: list[tuple[float, float, float]], jitter: float = 0.05) -> tuple[float, float, float]:
    base = np.array(colours[int(rng.integers(0, len(colours)))])
    return tuple(float(c) for c in np.clip(base + rng.normal(0.0, jitter, 3), 0.0, 1.0))  # type: ignore[return-value]


def _direction(rng: np.random.Generator, centre: float, spread: float) -> np.ndarray:
    angle = centre + rng.uniform(-spread, spread)
    return np.array([math.cos(angle), math.sin(angle)])


# ---------------------------------------------------------------------------------------------------
# Lamp replacement
# ---------------------------------------------------------------------------------------------------


def _lamp_replacement(b: _Builder) -> float:
    rng = b.rng
    holder_xy = np.array([b.uniform(-200.0, -60.0), b.uniform(-80.0, 80.0)])
    lamp_xy = holder_xy + _direction(rng, 0.0, 0.6) * b.uniform(220.0, 330.0)
    holder = b.add(WorldObject("holder", *holder_xy, 46.0, 46.0, 62.0, color=_palette(rng, [(0.45, 0.45, 0.48), (0.2, 0.2, 0.22)]), label="holder"))
    bulb_height = holder.height_mm + b.uniform(46.0, 52.0)
    lamp = b.add(WorldObject("lamp", *lamp_xy, 160.0, 160.0, b.uniform(165.0, 185.0),
                             color=_palette(rng, [(0.92, 0.88, 0.78), (0.85, 0.86, 0.88), (0.25, 0.25, 0.27)]),
                             label="lamp socket"))
    bulb_template = WorldObject("bulb", *holder_xy, 60.0, 60.0, bulb_height,
                                color=_palette(rng, [(0.95, 0.93, 0.84), (0.92, 0.92, 0.95)], 0.02), label="bulb")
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
    miss = _direction(rng, 0.0, math.pi) * b.uniform(6.0, 12.0)  # a reach never ends perfectly aligned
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
    twist_start = t
    b.to(t, t + 0.12, "smooth", force=base_force, shear_y=0.0, shear_x=stroke_shear)
    strokes = []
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
        b.to(stroke_end, stroke_end + release_s, "smooth", force=release_force, twist=0.0, shear_x=0.0,
             gap=hold_gap + 0.05)
        back = stroke_end + release_s
        b.to(back, back + return_s, "smooth", roll=0.0)
        regrasp = back + return_s
        cycle_force = base_force * (1.0 + float(rng.normal(0.0, 0.04)))
        b.to(regrasp, regrasp + regrasp_s, "smooth", gap=hold_gap, force=cycle_force, shear_x=stroke_shear)
        t = regrasp + regrasp_s
    b.skill("twist bulb", twist_start, t)
    b.facts.update(n_twists=n, twist_strokes=strokes, final_build_start_s=round(t - build_s, 6),
                   final_build_s=round(build_s, 6), final_force_rise=round(rise, 6),
                   twist_base_force=round(base_force, 6))

    # Tail: hold, let go (the bulb stays in the socket), retract.
    release_at = t + b.uniform(0.1, 0.2)
    b.held.append(HeldObject(bulb, hold_from, release_at, g))
    b.add(bulb.placed(*lamp_xy, height_mm=seat_z - g, from_s=release_at))
    t = b.release(release_at)
    b.close_contact(t)
    b.to(release_at + 0.1, t + b.motion(0.7, 1.1), "smooth", cam_z=seat_z + b.uniform(70.0, 110.0))
    return b.tracks["cam_z"].end_s


# ---------------------------------------------------------------------------------------------------
# Bottle capping
# ---------------------------------------------------------------------------------------------------


def _bottle_capping(b: _Builder) -> float:
    rng = b.rng
    cap_xy = np.array([b.uniform(-200.0, -60.0), b.uniform(-80.0, 80.0)])
    bottle_xy = cap_xy + _direction(rng, 0.0, 0.7) * b.uniform(200.0, 310.0)
    cap_diameter = b.uniform(33.0, 39.0)
    cap_template = WorldObject("cap", *cap_xy, cap_diameter, cap_diameter, 18.0,
                               color=_palette(rng, [(0.8, 0.12, 0.1), (0.1, 0.3, 0.75), (0.92, 0.92, 0.9),
                                                    (0.1, 0.55, 0.2), (0.95, 0.55, 0.1)]), label="cap")
    bottle_diameter = b.uniform(64.0, 76.0)
    bottle = b.add(WorldObject("bottle", *bottle_xy, bottle_diameter, bottle_diameter, b.uniform(185.0, 220.0),
                               color=_palette(rng, [(0.72, 0.85, 0.78), (0.8, 0.82, 0.86), (0.45, 0.3, 0.15)]),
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
    miss = _direction(rng, 0.0, math.pi) * b.uniform(5.0, 10.0)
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
    axis = _direction(rng, 0.0, math.pi)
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
        b.skill("slide cap", slide_start, peak)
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


def _blind_cube_search(b: _Builder) -> float:
    rng = b.rng
    # Wide enough that from above one box (end of a reach, any inspection frame) no neighbour is in view:
    # which box is being inspected must not be readable from a single close-up.
    spacing = b.uniform(265.0, 300.0)
    row_angle = b.uniform(-0.12, 0.12)
    row_dir = np.array([math.cos(row_angle), math.sin(row_angle)])
    origin = np.array([b.uniform(-330.0, -250.0), b.uniform(-60.0, 20.0)])
    cover = _palette(rng, [(0.28, 0.3, 0.36), (0.35, 0.3, 0.28), (0.22, 0.24, 0.22)], 0.02)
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
                               color=_palette(rng, [(0.15, 0.3, 0.7), (0.75, 0.15, 0.12), (0.15, 0.55, 0.25)]),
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
                             color=_palette(rng, [(0.88, 0.7, 0.42), (0.85, 0.2, 0.15), (0.95, 0.8, 0.2)]),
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
        t = b.reach(f"reach box {k}", t, box.x_mm, box.y_mm, z=box_height + b.uniform(115.0, 135.0),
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


_TASK_BUILDERS: dict[str, Callable[[_Builder], float]] = {
    "lamp_replacement": _lamp_replacement,
    "bottle_capping": _bottle_capping,
    "blind_cube_search": _blind_cube_search,
}


def build_script(task: str, rng: np.random.Generator, config: ScriptConfig = ScriptConfig(),
                 lighting_rng: np.random.Generator | None = None) -> EpisodeScript:
    """Draw one episode of ``task`` (one of :data:`TASK_NAMES`) from ``rng``.

    ``lighting_rng`` (default: ``rng``) draws lighting, hand tremor and force wobble, so these can vary
    independently of the episode's events if a caller wants that.
    """
    if task not in _TASK_BUILDERS:
        raise ConfigError(f"no synthetic episodes for task {task!r}; available: {TASK_NAMES}")
    builder = _Builder(task, rng, config)
    end = _TASK_BUILDERS[task](builder)
    script = builder.finish(end, lighting_rng if lighting_rng is not None else rng)
    # The skill timeline must be one path through the task graph, in order.
    spec = builtin_task(task)
    names = [s.name for s in script.skills]
    if names[0] != spec.start:
        raise ConfigError(f"{task}: script starts with {names[0]!r}, the task starts with {spec.start!r}")
    for prev, nxt in zip(script.skills, script.skills[1:]):
        expected = spec.skill(prev.name).successor(prev.outcome)
        if expected != nxt.name:
            raise ConfigError(f"{task}: {prev.name!r} (outcome {prev.outcome}) is followed by {nxt.name!r}, "
                              f"the task graph says {expected!r}")
    return script
