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
  frames whose per-frame values overlap normal twisting of other episodes. After every stroke, the last
  one included, the grip eases off, the wrist turns back and the hand pauses for 0.1-0.9 s; only then
  does it grip again or, after the last, let go and retract. For that while after the end the current
  view and touch are those between strokes: the twist's completion is held by the event memory alone.
* **slide cap** (discrete, touch): 2-6 near-identical sliding strokes; the end is a slip: for 3-6
  tactile frames the marker field jumps and relaxes while the camera image barely changes.
* **inspect box k** (conditional, touch): the boxes look alike; while the grip force rises, the hidden
  object's end face (square, circle or pentagon) appears in the imprint; the skill ends when the force
  reaches the level that identifies the shape. Outcome +1 (cube: carry it to the puzzle box) or -1
  (release, withdraw, go to the next box). Which box it is shows only at the end of the reach to it
  (the neighbouring boxes at the image edges: box 2 has one on each side, boxes 1 and 3 one on one
  side); the close-up of the inspection shows one box top, so during the inspection, and after it,
  which box it was is held by the event memory.

Durations of free-space motion scale with :attr:`ScriptConfig.motion_time_scale` (used by the small
sample set); contact timings never scale, so the tactile phenomena keep their physical time constants.

The parts: :mod:`.tracks` (eased tracks and wobble), :mod:`.episode_script` (the :class:`EpisodeScript`
type and its values), :mod:`.script_builder` (the builder the scripts use, with the shared skill motions
and contact phases) and :mod:`.task_scripts` (one script per task). :func:`build_script` runs a task's
script and checks the skill timeline against the task graph.
"""

from __future__ import annotations

import numpy as np

from ..errors import ConfigError
from ..tasks import builtin_task
from .episode_script import ContactPhase, EpisodeScript, ScriptConfig, ScriptedSkill
from .script_builder import ScriptBuilder
from .task_scripts import TASK_BUILDERS, TASK_NAMES
from .tracks import EASES, Track, Wobble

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


def build_script(task: str, rng: np.random.Generator, config: ScriptConfig = ScriptConfig(),
                 lighting_rng: np.random.Generator | None = None) -> EpisodeScript:
    """Draw one episode of ``task`` (one of :data:`TASK_NAMES`) from ``rng``.

    ``lighting_rng`` (default: ``rng``) draws lighting, hand tremor and force wobble, so these can vary
    independently of the episode's events if a caller wants that.
    """
    if task not in TASK_BUILDERS:
        raise ConfigError(f"no synthetic episodes for task {task!r}; available: {TASK_NAMES}")
    builder = ScriptBuilder(task, rng, config)
    end = TASK_BUILDERS[task](builder)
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
