"""The script builder: lays down tracks, skills, objects and contacts of an episode in time order.

The per-task scripts (:mod:`.task_scripts`) describe an episode through a :class:`ScriptBuilder`: its
reusable skill motions (reach, grasp, release), the opening and closing of contact phases, and
:meth:`ScriptBuilder.finish`, which draws lighting, hand tremor and grip wobble and returns the
:class:`~.episode_script.EpisodeScript`.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from ..errors import ConfigError
from .episode_script import ContactPhase, EpisodeScript, ScriptConfig, ScriptedSkill
from .scenes import OPEN_GAP, held_gap
from .tracks import Track, Wobble
from .world import HeldObject, WorldObject

__all__ = ["ScriptBuilder", "palette", "direction"]

_TRACKS = ("cam_x", "cam_y", "cam_z", "roll", "gap", "force", "shear_x", "shear_y", "twist", "imprint_dx",
           "imprint_dy")


class ScriptBuilder:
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


def palette(rng: np.random.Generator, colours: list[tuple[float, float, float]], jitter: float = 0.05) -> tuple[float, float, float]:
    """One of ``colours`` (RGB in [0, 1]), drawn at random and jittered by ``jitter`` per channel."""
    base = np.array(colours[int(rng.integers(0, len(colours)))])
    return tuple(float(c) for c in np.clip(base + rng.normal(0.0, jitter, 3), 0.0, 1.0))  # type: ignore[return-value]


def direction(rng: np.random.Generator, centre: float, spread: float) -> np.ndarray:
    """A unit 2-D vector at a random angle within ``spread`` rad of ``centre``."""
    angle = centre + rng.uniform(-spread, spread)
    return np.array([math.cos(angle), math.sin(angle)])
