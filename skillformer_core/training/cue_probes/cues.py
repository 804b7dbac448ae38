"""The cues the synthetic tasks plant, each with the modality meant to see it and the labeller of its
ticks, and the labelled ticks of a cue over an episode list.

Cues and their labels (ticks are the export's tick stamps; a tick is *inside* an instance when its stamp
lies in ``[start_ns, end_ns]``, the rule of :func:`~skillformer_core.recordings.annotations.progress_targets`):

* ``twist_end`` (lamp, touch): ticks of "twist bulb" in its last ``0.5 s`` (the last stroke's force and
  torsion rise, over its final 0.3-0.6 s) = 1, vs as many of its ticks of the ``1.5 s`` before, evenly
  spread = 0. Those include the release and return between strokes, which the camera sees.
* ``twist_end_matched`` (lamp, touch): the same positives vs the last ``0.5 s`` of every *earlier* stroke
  (stroke times from the generator's script, rebuilt from the bag's ``synth.json``). The camera motion
  of those ticks is the same, so a probe that passes ``twist_end`` by the stroke phase fails here.
* ``twist_terminal_matched`` (lamp, touch): the last 2 ticks of the last stroke (the twist's discrete
  target ramps there, and its event must fire there for the memory to hold it) vs the ticks of the same
  ``0.1 s`` phase of every earlier stroke: what a detector can know at the event tick itself.
* ``twist_done_matched`` (lamp, none: memory): after the last stroke the hand eases off, turns back and
  pauses as it does between strokes, then lets go. Ticks of that pause from ``TWIST_DONE_SKIP_S`` after
  the stroke's end until the fingers open = 1 (the twist is done), vs ticks of the pauses between strokes
  over the same span = 0. No window of the present should tell them apart; the event memory does.
* ``slip`` (bottle, touch): the terminal tick of "slide cap" (the instance ends at the slip's peak,
  0.05-0.1 s after its onset) = 1, vs one of its ticks of the ``1 s`` before = 0.
* ``slip_matched`` (bottle, touch): the same positives vs a tick of the same phase (the ``0.1 s`` up to
  it) of an earlier sliding stroke: the slip never falls on a stroke's reversal, which the camera sees.
* ``slip_ramp`` (bottle): the export's ``ramp_frames`` last ticks (the ticks whose training target ramps
  up) vs as many of the ``1 s`` before. The first of them precede the slip, so no modality sees them.
* ``inspection_outcome`` (blind search, touch): the last 3 ticks of "inspect box 1" and "inspect box 2",
  label = the annotated outcome (1 the cube, 0 a distractor). "inspect box 3" is left out: the task
  graph makes it always succeed.
* ``which_box`` (blind search, should be no single frame): the ticks of "inspect box k" (every 4th),
  label ``k``. A probe above chance from one close-up means the box can be told without memory.
* ``which_box_approach`` (blind search, RGB): the last ``0.5 s`` of "reach box k" (every 3rd tick), label
  ``k``: the neighbouring boxes at the image edges tell box 1, 2 and 3 apart at the end of the reach.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Callable, Sequence

import numpy as np

from ...errors import DatasetError
from ...recordings.annotations import EpisodeAnnotation
from .labels import (
    CueLabels,
    generator_facts,
    outcome_labels,
    same_phase_windows,
    skill_end_labels,
    skill_instances,
    which_box_labels,
    window_labels,
)

#: ``twist_done_matched`` labels the ticks of a pause from this long after the stroke's end: by then the
#: model's tactile window (6 frames, stride 2: 0.4 s) no longer holds the stroke.
TWIST_DONE_SKIP_S = 0.5

__all__ = ["CueSpec", "CUES", "CueSamples", "cue_samples"]


def _annotation(episode: Any) -> EpisodeAnnotation:
    try:
        return EpisodeAnnotation.from_dict(episode.meta["annotation"], source=str(episode.path))
    except KeyError:
        raise DatasetError(f"{episode.path}: episode.json has no annotation") from None


def _twist_end(episode: Any) -> CueLabels:
    return skill_end_labels(_annotation(episode), episode.tick_stamps_ns, "twist bulb", end_s=0.5, within_s=1.5)


def _matched(episode: Any, skill: str, strokes: str, width_s: float, **end: Any) -> CueLabels:
    """End labels of ``skill`` against the same phase of its earlier strokes (facts[``strokes``])."""
    facts, t0_ns = generator_facts(episode)
    annotation = _annotation(episode)
    instance = skill_instances(annotation, skill)[-1]
    windows = same_phase_windows(facts[strokes], t0_ns, instance.end_ns, width_s)
    return skill_end_labels(annotation, episode.tick_stamps_ns, skill, negative_windows_ns=windows, **end)


def _twist_end_matched(episode: Any) -> CueLabels:
    return _matched(episode, "twist bulb", "twist_strokes", 0.5, end_s=0.5)


def _twist_terminal_matched(episode: Any) -> CueLabels:
    return _matched(episode, "twist bulb", "twist_strokes", 0.1, end_ticks=2)


def _twist_done_matched(episode: Any) -> CueLabels:
    facts, t0_ns = generator_facts(episode)
    twist = skill_instances(_annotation(episode), "twist bulb")[-1]
    skip_ns = int(round(TWIST_DONE_SKIP_S * 1e9))

    def windows(returns: Sequence[Sequence[float]]) -> list[tuple[int, int]]:
        return [(t0_ns + int(round(start * 1e9)) + skip_ns, t0_ns + int(round(end * 1e9))) for start, end in returns]

    return window_labels(episode.tick_stamps_ns, windows([facts["final_return"]]), windows(facts["twist_returns"]),
                         twist.start_ns)


def _slip_matched(episode: Any) -> CueLabels:
    return _matched(episode, "slide cap", "slide_strokes", 0.1, end_ticks=1)


def _slip(episode: Any) -> CueLabels:
    return skill_end_labels(_annotation(episode), episode.tick_stamps_ns, "slide cap", end_ticks=1, within_s=1.0)


def _slip_ramp(episode: Any) -> CueLabels:
    return skill_end_labels(_annotation(episode), episode.tick_stamps_ns, "slide cap",
                            end_ticks=int(episode.meta["ramp_frames"]), within_s=1.0)


def _inspection_outcome(episode: Any) -> CueLabels:
    return outcome_labels(_annotation(episode), episode.tick_stamps_ns, ("inspect box 1", "inspect box 2"))


def _which_box(episode: Any) -> CueLabels:
    return which_box_labels(_annotation(episode), episode.tick_stamps_ns, "inspect box {k}", every=4)


def _which_box_approach(episode: Any) -> CueLabels:
    return which_box_labels(_annotation(episode), episode.tick_stamps_ns, "reach box {k}", end_s=0.5, every=3)


@dataclass(frozen=True)
class CueSpec:
    """A cue: the task it is planted in, the modality meant to see it, what its label is, its labeller."""

    name: str
    task: str
    meant_for: str
    label: str
    labels_of: Callable[[Any], CueLabels] = field(repr=False)


CUES: dict[str, CueSpec] = {c.name: c for c in (
    CueSpec("twist_end", "lamp_replacement", "tactile",
            "twist bulb: last 0.5 s (1) vs as many of the 1.5 s before (0)", _twist_end),
    CueSpec("twist_end_matched", "lamp_replacement", "tactile",
            "twist bulb: last 0.5 s (1) vs the last 0.5 s of earlier strokes (0)", _twist_end_matched),
    CueSpec("twist_terminal_matched", "lamp_replacement", "tactile",
            "twist bulb: its last 2 ticks (1) vs the same 0.1 s phase of earlier strokes (0)", _twist_terminal_matched),
    CueSpec("twist_done_matched", "lamp_replacement", "none (memory)",
            f"after the last twist: the pause before letting go, from {TWIST_DONE_SKIP_S} s after the stroke (1), "
            "vs the same part of the pauses between strokes (0)", _twist_done_matched),
    CueSpec("slip", "bottle_capping", "tactile",
            "slide cap: its terminal tick, the slip's peak (1) vs one of the 1 s before (0)", _slip),
    CueSpec("slip_matched", "bottle_capping", "tactile",
            "slide cap: its terminal tick (1) vs one of the same 0.1 s phase of an earlier stroke (0)", _slip_matched),
    CueSpec("slip_ramp", "bottle_capping", "tactile",
            "slide cap: last ramp_frames ticks (1) vs as many of the 1 s before (0)", _slip_ramp),
    CueSpec("inspection_outcome", "blind_cube_search", "tactile",
            "inspect box 1/2: last 3 ticks, label = outcome (1 cube, 0 distractor)", _inspection_outcome),
    CueSpec("which_box", "blind_cube_search", "none (memory)",
            "inspect box k (every 4th tick), label k", _which_box),
    CueSpec("which_box_approach", "blind_cube_search", "rgb",
            "last 0.5 s of reach box k (every 3rd tick), label k", _which_box_approach),
)}


@dataclass(frozen=True)
class CueSamples:
    """Labelled ticks of many episodes: ``episode (N,)`` indexes the episode list they were drawn from."""

    episode: np.ndarray
    tick: np.ndarray
    label: np.ndarray
    elapsed_s: np.ndarray  # since the start of the instance the tick belongs to
    episode_s: np.ndarray  # since the episode's first tick

    def __len__(self) -> int:
        return int(self.tick.size)

    def subset(self, mask: np.ndarray) -> "CueSamples":
        return CueSamples(self.episode[mask], self.tick[mask], self.label[mask], self.elapsed_s[mask],
                          self.episode_s[mask])


def cue_samples(cue: CueSpec, episodes: Sequence[Any]) -> CueSamples:
    """Every episode's labelled ticks of ``cue``."""
    columns: dict[str, list[np.ndarray]] = {k: [] for k in ("episode", "tick", "label", "elapsed_s", "episode_s")}
    for e, episode in enumerate(episodes):
        labels = cue.labels_of(episode)
        stamps = np.asarray(episode.tick_stamps_ns, dtype=np.int64)
        tick_stamps = stamps[labels.ticks]
        columns["episode"].append(np.full(len(labels), e, np.int64))
        columns["tick"].append(labels.ticks)
        columns["label"].append(labels.labels)
        columns["elapsed_s"].append((tick_stamps - labels.instance_start_ns) / 1e9)
        columns["episode_s"].append((tick_stamps - stamps[0]) / 1e9)
    if not episodes:
        return CueSamples(*(np.zeros(0, np.int64) for _ in range(3)), np.zeros(0), np.zeros(0))
    return CueSamples(**{k: np.concatenate(v) for k, v in columns.items()})
