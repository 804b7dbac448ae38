"""The episode script type: a fully determined synthetic episode and the values it is made of.

An :class:`EpisodeScript` holds the executed skills (:class:`ScriptedSkill`), the world objects, the
objects held in the fingers, the contact phases (:class:`ContactPhase`) and the scalar tracks of camera
and touch; it answers the camera's :class:`~.world.SceneState` and the GelSights'
:class:`~.world.ContactState` at any time and writes the skills as an annotation. :class:`ScriptConfig`
says what kind of episodes are drawn.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

from ..recordings.annotations import EpisodeAnnotation, SkillInstance, validate_annotation
from ..errors import ConfigError
from ..tasks import builtin_task
from .tracks import Track, Wobble
from .world import ContactState, HeldObject, SceneState, WorldObject

__all__ = ["ScriptConfig", "ScriptedSkill", "ContactPhase", "EpisodeScript"]


@dataclass(frozen=True)
class ScriptConfig:
    """What kind of episodes :func:`~.scripts.build_script` draws."""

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
