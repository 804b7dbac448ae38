"""Synthetic UMI-Tac recordings: scripted episodes of the paper's three tasks, rendered as a wrist camera and
two GelSight Mini sensors, and written as rosbag2 directories with their skill annotations.

Layout: :mod:`.world` (the shared value types), :mod:`.scripts` (skill timelines and the motion / contact
behind them; its parts are :mod:`.tracks`, :mod:`.episode_script`, :mod:`.script_builder` and
:mod:`.task_scripts`), :mod:`.scenes` (camera renderer), :mod:`.gelsight` (tactile renderer),
:mod:`.generate` (driver timing, episodes, bags, the process pool). ``skillformer-bag synth`` is the
command line.
"""

from __future__ import annotations

from .gelsight import GelSightRenderer, imprint_profile
from .generate import (
    DEFAULT_RGB_TOPIC,
    DEFAULT_TACTILE_LEFT_TOPIC,
    DEFAULT_TACTILE_RIGHT_TOPIC,
    MANIFEST_FILENAME,
    PAPER_SCALE_EPISODES,
    STREAMS,
    SYNTH_VERSION,
    RenderedEpisode,
    StreamSchedule,
    rgb_schedule,
    tactile_schedule,
    SynthFrame,
    SynthOptions,
    directory_size_bytes,
    episode_name,
    episode_seed_sequence,
    generate_dataset,
    generate_episode,
    render_episode,
)
from .scenes import SceneRenderer
from .scripts import TASK_NAMES, EpisodeScript, ScriptConfig, ScriptedSkill, build_script
from .world import CONTACT_SHAPES, ContactState, HeldObject, SceneState, WorldObject

__all__ = [
    "CONTACT_SHAPES",
    "DEFAULT_RGB_TOPIC",
    "DEFAULT_TACTILE_LEFT_TOPIC",
    "DEFAULT_TACTILE_RIGHT_TOPIC",
    "MANIFEST_FILENAME",
    "PAPER_SCALE_EPISODES",
    "STREAMS",
    "SYNTH_VERSION",
    "TASK_NAMES",
    "ContactState",
    "EpisodeScript",
    "GelSightRenderer",
    "HeldObject",
    "RenderedEpisode",
    "SceneRenderer",
    "SceneState",
    "ScriptConfig",
    "ScriptedSkill",
    "StreamSchedule",
    "rgb_schedule",
    "tactile_schedule",
    "SynthFrame",
    "SynthOptions",
    "WorldObject",
    "build_script",
    "directory_size_bytes",
    "episode_name",
    "episode_seed_sequence",
    "generate_dataset",
    "generate_episode",
    "imprint_profile",
    "render_episode",
]
