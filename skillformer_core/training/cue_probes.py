"""Cue probes: which modality can see each cue that the synthetic tasks plant (issue 18, item 6).

The benchmark is meant to be a controlled experiment: every skill termination is made observable in
one modality only (:mod:`skillformer_core.synth.scripts`). This module checks that claim on the exported
data, with nothing of SkillFormer in the way. For each cue it labels ticks from the stored annotation,
reads the frozen features the model itself gets for those ticks, fits a linear (logistic) probe on the
training episodes and scores it on held-out episodes.

Cues and their labels (ticks are the export's tick stamps; a tick is *inside* an instance when its stamp
lies in ``[start_ns, end_ns]``, the rule of :func:`~skillformer_core.recordings.annotations.progress_targets`):

* ``twist_end`` (lamp, touch): ticks of "twist bulb" in its last ``0.5 s`` (the last stroke's force and
  torsion rise, over its final 0.3-0.6 s) = 1, vs as many of its ticks of the ``1.5 s`` before, evenly
  spread = 0. Those include the release and return between strokes, which the camera sees.
* ``twist_end_matched`` (lamp, touch): the same positives vs the last ``0.5 s`` of every *earlier* stroke
  (stroke times from the generator's script, rebuilt from the bag's ``synth.json``). The camera motion
  of those ticks is the same, so a probe that passes ``twist_end`` by the stroke phase fails here.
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
* ``which_box_approach`` (blind search, should be no single frame): the last ``0.5 s`` of "reach box k"
  (every 3rd tick), label ``k``: the box coming into view at the end of the reach to it.

Views (features of a tick ``t``): ``timing`` (seconds since the instance started and since the episode's
first tick: what a cue readable from timing alone gives away), ``rgb`` / ``tactile`` / ``rgb+tactile``,
each as ``frame`` (the frame at ``t``; tactile: both sensors) and ``window`` (the frames of the model's
observation window at ``t``, :func:`~skillformer_core.estimator.windows.window_indices_batch` with the checkpoint's
horizon and stride, so motion and trend cues are visible as to the model). Features are the checkpoint's
frozen encoders' through :class:`~.feature_cache.FrozenFeatures` (the trainer's cached-feature path;
tactile with its background subtraction against each sensor's first frame).

Scores: held-out accuracy with a 95% episode-level bootstrap interval, beside chance (the fit set's
majority label, as a rate on the scored set); optionally the same from grouped k-fold cross-validation
over the training episodes (more episodes, tighter intervals).
"""

from __future__ import annotations

import dataclasses
import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

import numpy as np
import torch
from torch import nn

from ..recordings.annotations import EpisodeAnnotation, SkillInstance
from ..errors import ConfigError, DatasetError
from ..model.encoders import build_encoder
from ..estimator.windows import window_indices_batch
from .feature_cache import FrozenFeatures
from ..recordings.dataset import episode_stream
from ..model.inputs import frames_to_tensor
from .tactile_pretraining.probe import logistic_predict, majority_label, pixel_features

__all__ = [
    "CueLabels",
    "CueSpec",
    "CUES",
    "VIEWS",
    "PIXEL_SIZE",
    "ModalityFeatures",
    "ProbeRow",
    "instance_ticks",
    "skill_instances",
    "skill_end_labels",
    "outcome_labels",
    "which_box_labels",
    "same_phase_windows",
    "generator_facts",
    "cue_samples",
    "view_features",
    "bootstrap_interval",
    "probe_view",
    "CONV_VIEWS",
    "ConvProbeConfig",
    "ConvProbe",
    "conv_probe",
    "frozen_modalities",
    "run_cue_probes",
    "markdown_table",
]

#: The views of :func:`view_features`, in report order: encoder features, then the pixel baseline.
VIEWS = ("timing", "rgb frame", "rgb window", "tactile frame", "tactile window", "rgb+tactile frame",
         "rgb+tactile window", "rgb pixels frame", "rgb pixels window", "tactile pixels frame",
         "tactile pixels window")
#: (W, H) of the pixel baseline: each frame area-averaged to this size (as the tactile pretraining probes).
PIXEL_SIZE = (16, 12)


# ------------------------------------------------------------------------------------------- labels
@dataclass(frozen=True)
class CueLabels:
    """Labelled ticks of one episode: ``ticks (n,)``, ``labels (n,)`` and, per tick, the start (ns) of
    the skill instance it was drawn from."""

    ticks: np.ndarray
    labels: np.ndarray
    instance_start_ns: np.ndarray

    @staticmethod
    def empty() -> "CueLabels":
        return CueLabels(np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros(0, np.int64))

    @staticmethod
    def concat(parts: Sequence["CueLabels"]) -> "CueLabels":
        if not parts:
            return CueLabels.empty()
        return CueLabels(*(np.concatenate([getattr(p, f) for p in parts]).astype(np.int64)
                           for f in ("ticks", "labels", "instance_start_ns")))

    def __len__(self) -> int:
        return int(self.ticks.size)


def instance_ticks(stamps_ns: np.ndarray, instance: SkillInstance) -> np.ndarray:
    """Indices of the ticks inside ``instance``: stamp in ``[start_ns, end_ns]`` (as progress_targets)."""
    stamps = np.asarray(stamps_ns, dtype=np.int64)
    return np.nonzero((stamps >= instance.start_ns) & (stamps <= instance.end_ns))[0]


def skill_instances(annotation: EpisodeAnnotation, skill: str) -> list[SkillInstance]:
    return [s for s in annotation.skills if s.skill == skill]


def _evenly(pool: np.ndarray, count: int) -> np.ndarray:
    """``count`` entries of ``pool`` spread evenly over it (all of it when it is not longer)."""
    if pool.size <= count:
        return pool
    return pool[((np.arange(count) + 0.5) * pool.size / count).astype(np.int64)]


def skill_end_labels(annotation: EpisodeAnnotation, stamps_ns: np.ndarray, skill: str, *,
                     end_s: float | None = None, end_ticks: int | None = None, within_s: float | None = None,
                     negative_windows_ns: Sequence[tuple[int, int]] | None = None) -> CueLabels:
    """Ticks at the end of each instance of ``skill`` (label 1) against as many other ticks of it (0).

    Positives: the instance's ticks with a stamp in ``(end_ns - end_s, end_ns]``, or its last
    ``end_ticks`` ticks (exactly one of the two). Negatives come from the instance's other ticks: those
    in the ``within_s`` seconds before the first positive (all earlier ones when ``None``), and, with
    ``negative_windows_ns``, only those with a stamp in one of these ``(lo, hi]`` intervals; as many as
    there are positives, spread evenly over that pool.
    """
    if (end_s is None) == (end_ticks is None):
        raise ValueError("skill_end_labels: give exactly one of end_s and end_ticks")
    stamps = np.asarray(stamps_ns, dtype=np.int64)
    parts = []
    for instance in skill_instances(annotation, skill):
        inside = instance_ticks(stamps, instance)
        if inside.size < 2:
            continue
        if end_ticks is not None:
            is_end = np.zeros(inside.size, bool)
            is_end[-end_ticks:] = True
        else:
            is_end = stamps[inside] > instance.end_ns - int(round(end_s * 1e9))
        positives, earlier = inside[is_end], inside[~is_end]
        if positives.size == 0:
            continue
        if within_s is not None:
            earlier = earlier[stamps[earlier] >= stamps[positives[0]] - int(round(within_s * 1e9))]
        if negative_windows_ns is not None:
            in_window = np.zeros(earlier.size, bool)
            for lo, hi in negative_windows_ns:
                in_window |= (stamps[earlier] > lo) & (stamps[earlier] <= hi)
            earlier = earlier[in_window]
        negatives = _evenly(earlier, positives.size)
        ticks = np.concatenate([positives, negatives])
        labels = np.concatenate([np.ones(positives.size, np.int64), np.zeros(negatives.size, np.int64)])
        parts.append(CueLabels(ticks, labels, np.full(ticks.size, instance.start_ns, np.int64)))
    return CueLabels.concat(parts)


def outcome_labels(annotation: EpisodeAnnotation, stamps_ns: np.ndarray, skills: Sequence[str],
                   terminal_ticks: int = 3) -> CueLabels:
    """The last ``terminal_ticks`` ticks of each instance of ``skills``, label 1 if its outcome is +1 else 0."""
    parts = []
    for instance in annotation.skills:
        if instance.skill not in skills:
            continue
        ticks = instance_ticks(stamps_ns, instance)[-terminal_ticks:]
        parts.append(CueLabels(ticks, np.full(ticks.size, int(instance.outcome > 0), np.int64),
                               np.full(ticks.size, instance.start_ns, np.int64)))
    return CueLabels.concat(parts)


def which_box_labels(annotation: EpisodeAnnotation, stamps_ns: np.ndarray, skill: str = "inspect box {k}",
                     boxes: Sequence[int] = (1, 2, 3), end_s: float | None = None, every: int = 4) -> CueLabels:
    """Ticks of ``skill`` (``{k}`` is the box) labelled ``k``: every ``every``-th one, counted back from
    the instance's terminal tick, of the whole instance or of its last ``end_s`` seconds."""
    stamps = np.asarray(stamps_ns, dtype=np.int64)
    parts = []
    for k in boxes:
        for instance in skill_instances(annotation, skill.format(k=k)):
            inside = instance_ticks(stamps, instance)
            if end_s is not None:
                inside = inside[stamps[inside] > instance.end_ns - int(round(end_s * 1e9))]
            ticks = inside[::-1][::every][::-1]  # always keeps the terminal tick
            parts.append(CueLabels(ticks, np.full(ticks.size, k, np.int64), np.full(ticks.size, instance.start_ns)))
    return CueLabels.concat(parts)


def same_phase_windows(strokes_s: Sequence[Sequence[float]], t0_ns: int, end_ns: int,
                       width_s: float) -> list[tuple[int, int]]:
    """``(lo, hi]`` stamp intervals (ns), one per stroke but the last: the ``width_s`` seconds up to the
    moment of that stroke as far from its start as ``end_ns`` is from the last stroke's start. The
    strokes of an episode share one duration, so this is the same phase of the same motion.

    ``strokes_s``: ``[start_s, end_s]`` per stroke on the script's clock; ``t0_ns`` its origin (as
    :meth:`~skillformer_core.synth.scripts.EpisodeScript.to_annotation` stamps skills)."""
    starts = [int(t0_ns + round(float(start) * 1e9)) for start, _ in strokes_s]
    offset, width = int(end_ns) - starts[-1], int(round(width_s * 1e9))
    return [(start + offset - width, start + offset) for start in starts[:-1]]


def generator_facts(episode: Any) -> tuple[dict[str, Any], int]:
    """The generator script's ``facts`` and ``t0_ns`` of an exported synthetic episode.

    Rebuilt from the source bag's ``synth.json`` (task, index, seed, options), as
    :func:`~.tactile_pretraining.task_frames.load_task_frames` does; the rebuilt annotation must equal
    the stored one, else the generator changed since the export (DatasetError)."""
    from ..synth.generate import RenderedEpisode, SynthOptions

    manifest_path = Path(episode.meta.get("source_bag", "")) / "synth.json"
    try:
        manifest = json.loads(manifest_path.read_text())
        rendered = RenderedEpisode(manifest["task"], int(manifest["index"]), int(manifest["seed"]),
                                   SynthOptions.from_dict(manifest["options"]))
    except (OSError, ValueError, KeyError) as exc:
        raise DatasetError(f"{episode.path}: could not rebuild its generator script from {manifest_path}: "
                           f"{exc}") from exc
    if rendered.annotation.to_dict()["skills"] != episode.meta["annotation"]["skills"]:
        raise DatasetError(f"{episode.path}: the generator's script (from {manifest_path}) no longer gives the "
                           "stored annotation: the generator changed since the export")
    return rendered.script.facts, int(rendered.t0_ns)


# --------------------------------------------------------------------------------------------- cues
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
    CueSpec("which_box_approach", "blind_cube_search", "none (memory)",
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


# ----------------------------------------------------------------------------------------- features
def _with_change(window: Any) -> Any:
    """``window (N, H, F)`` (numpy or torch) -> ``(N, H * F + (H - 1) * F)``: the frames' features, then
    the absolute change between consecutive frames. A linear read-out of the frames alone sees a change
    only with its sign; a slip's direction is random, so what reveals it is the size of the change."""
    change = abs(window[:, 1:] - window[:, :-1])  # (N, H - 1, F)
    parts = [window.reshape(len(window), -1), change.reshape(len(window), -1)]
    return torch.cat(parts, 1) if isinstance(window, torch.Tensor) else np.concatenate(parts, axis=1)


@dataclass
class ModalityFeatures:
    """One modality of an episode list: its frozen features, the model's window over them, and the frames
    themselves (for the no-encoder pixel baseline)."""

    frozen: FrozenFeatures
    horizon: int
    stride: int
    episodes: Sequence[Any] = field(repr=False)
    #: Pixels minus each stream's first frame of the episode (as the tactile encoder sees them).
    background: bool = False
    #: The frozen encoder's config (the conv probe trains this architecture from scratch).
    encoder_config: Any = None

    def _frames(self, samples: CueSamples, window: bool) -> np.ndarray:
        return window_indices_batch(samples.tick, self.horizon if window else 1, self.stride)  # (N, H)

    def images(self, samples: CueSamples, window: bool) -> tuple[np.ndarray, np.ndarray | None]:
        """uint8 frames ``(N, streams, H, h, w, 3)`` of each tick's window (or frame), and each stream's
        first frame of the episode ``(N, streams, h, w, 3)`` when the encoder subtracts a background."""
        frames = self._frames(samples, window)
        n, horizon = frames.shape
        first = episode_stream(self.episodes[0], self.frozen.streams[0]) if n else None
        shape = () if first is None else first.shape[1:]
        out = np.zeros((n, len(self.frozen.streams), horizon, *shape), np.uint8)
        backgrounds = np.zeros((n, len(self.frozen.streams), *shape), np.uint8) if self.background else None
        for s, stream in enumerate(self.frozen.streams):
            for e in np.unique(samples.episode):
                rows = np.flatnonzero(samples.episode == e)
                array = episode_stream(self.episodes[int(e)], stream)
                out[rows, s] = np.asarray(array[frames[rows].reshape(-1)]).reshape(len(rows), horizon, *shape)
                if backgrounds is not None:
                    backgrounds[rows, s] = np.asarray(array[0])
        return out, backgrounds

    def gather(self, samples: CueSamples, window: bool) -> np.ndarray:
        """Each stream's encoder features of the tick's window (or its frame), with their changes
        (:func:`_with_change`): ``(N, streams * (2H - 1) * F)``."""
        frames = self._frames(samples, window)
        n, horizon = frames.shape
        parts = []
        for s in range(len(self.frozen.streams)):
            refs = np.stack([np.repeat(samples.episode, horizon), np.full(n * horizon, s), frames.reshape(-1)], 1)
            parts.append(_with_change(self.frozen.rows(refs).cpu().numpy().reshape(n, horizon, -1)))
        return np.concatenate(parts, axis=1)

    def pixels(self, samples: CueSamples, window: bool, size: tuple[int, int] = PIXEL_SIZE) -> np.ndarray:
        """The frames of the window (or the tick) area-averaged to ``size``
        (:func:`~.tactile_pretraining.probe.pixel_features`), minus the background when the encoder uses
        one, with their changes: ``(N, streams * (2H - 1) * P)``."""
        images, backgrounds = self.images(samples, window)
        n, streams, horizon = images.shape[:3]
        pixels = np.zeros((n, streams, horizon, size[0] * size[1] * 3), np.float32)  # (N, S, H, P)
        for s in range(streams):
            for j in range(horizon):
                pixels[:, s, j] = pixel_features(images[:, s, j], None if backgrounds is None else backgrounds[:, s],
                                                 size)
        return _with_change(pixels.reshape(n * streams, horizon, -1)).reshape(n, -1)


def view_features(samples: CueSamples, rgb: ModalityFeatures | None, tactile: ModalityFeatures | None,
                  views: Sequence[str] = VIEWS) -> dict[str, np.ndarray]:
    """``views`` (of :data:`VIEWS`) of ``samples``, those the given modalities allow."""
    modalities = {"rgb": rgb, "tactile": tactile}
    cache: dict[tuple[str, str, bool], np.ndarray] = {}

    def part(name: str, kind: str, window: bool) -> np.ndarray:
        key = (name, kind, window)
        if key not in cache:
            modality = modalities[name]
            cache[key] = modality.gather(samples, window) if kind == "encoder" else modality.pixels(samples, window)
        return cache[key]

    out = {}
    for view in views:
        if view == "timing":
            out[view] = np.stack([samples.elapsed_s, samples.episode_s], 1).astype(np.float64)
            continue
        words = view.split()
        names, window = words[0].split("+"), words[-1] == "window"
        kind = "pixels" if words[1] == "pixels" else "encoder"
        if all(modalities[n] is not None for n in names):
            out[view] = np.concatenate([part(n, kind, window) for n in names], axis=1)
    return out


# ------------------------------------------------------------------------------------------- probes
def bootstrap_interval(correct: np.ndarray, groups: np.ndarray, draws: int = 2000, level: float = 0.95,
                       seed: int = 0) -> tuple[float, float]:
    """Percentile interval of the accuracy ``mean(correct)`` when whole groups (episodes) are resampled."""
    if correct.size == 0:
        return float("nan"), float("nan")
    unique, index = np.unique(groups, return_inverse=True)
    hits = np.bincount(index, weights=correct.astype(np.float64), minlength=unique.size)  # (G,)
    sizes = np.bincount(index, minlength=unique.size).astype(np.float64)
    counts = np.random.default_rng(seed).multinomial(unique.size, np.full(unique.size, 1.0 / unique.size),
                                                     size=draws)  # (draws, G): how often each group is drawn
    accuracy = (counts @ hits) / np.maximum(counts @ sizes, 1.0)
    tail = (1.0 - level) / 2.0
    return float(np.quantile(accuracy, tail)), float(np.quantile(accuracy, 1.0 - tail))


@dataclass(frozen=True)
class ProbeRow:
    """A view's probe of a cue: accuracy on held-out episodes with its interval, chance, set sizes; and
    (when asked for) the same from cross-validation over the training episodes."""

    cue: str
    view: str
    accuracy: float
    interval: tuple[float, float]
    chance: float
    n_fit: int
    n_test: int
    test_episodes: int
    cv_accuracy: float = float("nan")
    cv_interval: tuple[float, float] = (float("nan"), float("nan"))
    cv_chance: float = float("nan")
    #: "logistic" (a linear probe of fixed features) or "conv" (the encoder trained from scratch).
    learner: str = "logistic"
    #: Held-out confusion counts: ``confusion[i][j]`` samples of label ``labels[i]`` predicted ``labels[j]``.
    labels: tuple[int, ...] = ()
    confusion: tuple[tuple[int, ...], ...] = ()

    def to_dict(self) -> dict[str, Any]:
        def r(x: float) -> float | None:
            return None if math.isnan(x) else round(float(x), 4)

        return {"cue": self.cue, "view": self.view, "learner": self.learner, "accuracy": r(self.accuracy),
                "interval": [r(x) for x in self.interval], "chance": r(self.chance), "n_fit": self.n_fit,
                "n_test": self.n_test, "test_episodes": self.test_episodes, "cv_accuracy": r(self.cv_accuracy),
                "cv_interval": [r(x) for x in self.cv_interval], "cv_chance": r(self.cv_chance),
                "labels": list(self.labels), "confusion": [list(c) for c in self.confusion]}


def _held_out(predicted: np.ndarray, y_test: np.ndarray, test_groups: np.ndarray, y_fit: np.ndarray,
              seed: int) -> dict[str, Any]:
    """The held-out fields of a :class:`ProbeRow` from predictions of the test samples."""
    correct = predicted == y_test
    labels = np.union1d(y_fit, y_test)
    confusion = np.zeros((labels.size, labels.size), np.int64)
    np.add.at(confusion, (np.searchsorted(labels, y_test), np.searchsorted(labels, predicted)), 1)
    nan = float("nan")
    return dict(accuracy=float(correct.mean()) if correct.size else nan,
                interval=bootstrap_interval(correct, test_groups, seed=seed),
                chance=float((y_test == majority_label(y_fit)).mean()) if y_test.size else nan,
                n_fit=int(y_fit.size), n_test=int(y_test.size), test_episodes=int(np.unique(test_groups).size),
                labels=tuple(int(v) for v in labels), confusion=tuple(tuple(int(c) for c in row) for row in confusion))


def _fold_of(groups: np.ndarray, folds: int, seed: int) -> np.ndarray:
    unique = np.random.default_rng(seed).permutation(np.unique(groups))
    fold_of_group = {int(g): i % folds for i, g in enumerate(unique)}
    return np.array([fold_of_group[int(g)] for g in groups], np.int64)


def probe_view(cue: str, view: str, x_fit: np.ndarray, y_fit: np.ndarray, fit_groups: np.ndarray,
               x_test: np.ndarray, y_test: np.ndarray, test_groups: np.ndarray, cv_folds: int = 0,
               seed: int = 0) -> ProbeRow:
    """Logistic probe of ``view``: fit on the fit set, scored on the test set; with ``cv_folds >= 2`` also
    out-of-fold over the fit set's groups (episodes)."""
    predicted = logistic_predict(x_fit, y_fit, x_test, seed, groups=fit_groups)
    row = dict(cue=cue, view=view, **_held_out(predicted, y_test, test_groups, y_fit, seed))
    if cv_folds >= 2:
        fold = _fold_of(fit_groups, cv_folds, seed)
        out_of_fold = np.zeros(y_fit.size, bool)
        chance_hits = np.zeros(y_fit.size, bool)
        for f in range(cv_folds):
            held = fold == f
            if not held.any() or held.all():
                continue
            guess = logistic_predict(x_fit[~held], y_fit[~held], x_fit[held], seed, groups=fit_groups[~held])
            out_of_fold[held] = guess == y_fit[held]
            chance_hits[held] = y_fit[held] == majority_label(y_fit[~held])
        row.update(cv_accuracy=float(out_of_fold.mean()),
                   cv_interval=bootstrap_interval(out_of_fold, fit_groups, seed=seed),
                   cv_chance=float(chance_hits.mean()))
    return ProbeRow(**row)


# --------------------------------------------------------------------------------- conv from scratch
#: Views the conv probe can take (one modality at a time; it learns its own features).
CONV_VIEWS = ("rgb frame", "rgb window", "tactile frame", "tactile window")


@dataclass(frozen=True)
class ConvProbeConfig:
    """Training of the conv probe: the model's encoder architecture from scratch plus a linear head."""

    #: AdamW steps, each on ``batch_size`` samples drawn with replacement from the fit set.
    steps: int = 300
    batch_size: int = 32
    lr: float = 5e-4
    weight_decay: float = 0.01

    def __post_init__(self) -> None:
        for name in ("steps", "batch_size"):
            if getattr(self, name) < 1:
                raise ConfigError(f"ConvProbeConfig.{name} must be >= 1, got {getattr(self, name)}")
        if not self.lr > 0:
            raise ConfigError(f"ConvProbeConfig.lr must be > 0, got {self.lr}")


class ConvProbe(nn.Module):
    """A frame encoder applied to every frame of each stream's window, the features with their changes
    (:func:`_with_change`, as the fixed-feature views), then a linear head to ``classes`` logits."""

    def __init__(self, encoder_config: Any, streams: int, horizon: int, classes: int) -> None:
        super().__init__()
        self.encoder = build_encoder(encoder_config)
        self.head = nn.Linear(streams * (2 * horizon - 1) * self.encoder.feature_dim, classes)

    def forward(self, frames: torch.Tensor, background: torch.Tensor | None = None) -> torch.Tensor:
        """``frames (B, S, H, 3, h, w)``, ``background (B, S, 3, h, w)`` (when the encoder subtracts one)
        -> ``(B, classes)``."""
        b, s, h = frames.shape[:3]
        flat = frames.flatten(0, 2)  # (B * S * H, 3, h, w)
        if background is not None:
            behind = background[:, :, None].expand(b, s, h, *background.shape[2:]).flatten(0, 2)
            features = self.encoder(flat, background=behind)
        else:
            features = self.encoder(flat)  # (B * S * H, F)
        return self.head(_with_change(features.view(b * s, h, -1)).view(b, -1))


def _frames_tensor(images: np.ndarray) -> torch.Tensor:
    """uint8 ``(B, ..., h, w, 3)`` -> float ``(B, ..., 3, h, w)`` in [0, 1], as :func:`frames_to_tensor`."""
    lead = images.shape[:-3]
    flat = frames_to_tensor(images.reshape(-1, *images.shape[-3:]), torch.device("cpu"))  # (M, 3, h, w)
    return flat.reshape(*lead, *flat.shape[1:])


def conv_probe(cue: str, view: str, modality: ModalityFeatures, samples: CueSamples, fit: np.ndarray,
               config: ConvProbeConfig = ConvProbeConfig(), seed: int = 0) -> ProbeRow:
    """Train the modality's encoder architecture from scratch with a linear head on the ``fit`` samples'
    frames (the tick's, or its window's when ``view`` ends in "window"), score it on the others."""
    window = view.endswith("window")
    images, backgrounds = modality.images(samples, window)
    labels = np.unique(samples.label[fit])
    y = torch.from_numpy(np.searchsorted(labels, samples.label).astype(np.int64))
    encoder_config = dataclasses.replace(modality.encoder_config, init_weights=None, init_weights_sha256=None,
                                         freeze=False)
    torch.manual_seed(seed)
    model = ConvProbe(encoder_config, images.shape[1], images.shape[2], len(labels))
    optimiser = torch.optim.AdamW(model.parameters(), lr=config.lr, weight_decay=config.weight_decay)
    rng = np.random.default_rng(seed)
    fit_rows, test_rows = np.flatnonzero(fit), np.flatnonzero(~fit)

    def logits(rows: np.ndarray) -> torch.Tensor:
        background = None if backgrounds is None else _frames_tensor(backgrounds[rows])
        return model(_frames_tensor(images[rows]), background)

    model.train()
    for _ in range(config.steps):
        rows = rng.choice(fit_rows, config.batch_size)
        loss = nn.functional.cross_entropy(logits(rows), y[rows])
        optimiser.zero_grad()
        loss.backward()
        optimiser.step()
    model.eval()
    with torch.no_grad():
        chunks = [logits(test_rows[i:i + 64]).argmax(1).numpy() for i in range(0, test_rows.size, 64)]
    predicted = labels[np.concatenate(chunks)] if chunks else np.zeros(0, np.int64)
    held_out = _held_out(predicted, samples.label[test_rows], samples.episode[test_rows], samples.label[fit], seed)
    return ProbeRow(cue=cue, view=view, learner="conv", **held_out)


# ------------------------------------------------------------------------------------------ running
def frozen_modalities(checkpoint: str | Path, episodes: Sequence[Any], cache_dir: Path,
                      device: torch.device = torch.device("cpu")
                      ) -> tuple[ModalityFeatures, ModalityFeatures | None, dict[str, Any]]:
    """The frozen RGB and tactile features of ``episodes`` from the encoders of a SkillFormer checkpoint,
    through the trainer's :class:`FrozenFeatures` (cached under ``cache_dir/<modality>``), with the
    model's window horizon and stride; and a description of the checkpoint for the report."""
    from ..model.checkpoint import load_checkpoint

    loaded = load_checkpoint(checkpoint)
    model, cfg = loaded.model, loaded.config

    def build(encoder: Any, enc_cfg: Any, streams: tuple[str, ...], background: bool, name: str) -> FrozenFeatures:
        return FrozenFeatures.build(encoder, enc_cfg.to_dict(), episodes, streams, tuple(enc_cfg.image_size),
                                    cache_dir / name, device, write=True, background=background)

    rgb = ModalityFeatures(build(model.rgb_encoder, cfg.rgb_encoder, ("rgb",), False, "rgb"),
                           int(cfg.rgb_horizon), int(cfg.rgb_stride), episodes, False, cfg.rgb_encoder)
    tactile = None
    if getattr(model, "tactile_encoder", None) is not None:
        background = bool(getattr(model, "tactile_needs_background", False))
        tactile = ModalityFeatures(build(model.tactile_encoder, cfg.tactile_encoder, ("tactile_left", "tactile_right"),
                                         background, "tactile"), int(cfg.tactile_horizon), int(cfg.tactile_stride),
                                   episodes, background, cfg.tactile_encoder)
    files = _read_json(Path(checkpoint) / "config.json").get("files", {})
    about = {"path": str(checkpoint), "weights_sha256": files.get("model.safetensors", {}).get("sha256"),
             "rgb_encoder": cfg.rgb_encoder.kind, "rgb_window": [cfg.rgb_horizon, cfg.rgb_stride],
             "tactile_encoder": cfg.tactile_encoder.init_weights or cfg.tactile_encoder.kind,
             "tactile_background_subtraction": bool(getattr(model, "tactile_needs_background", False)),
             "tactile_window": [cfg.tactile_horizon, cfg.tactile_stride]}
    return rgb, tactile, about


def _read_json(path: Path) -> dict[str, Any]:
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        raise DatasetError(f"Could not read {path}: {exc}") from exc


def run_cue_probes(cues: Sequence[str], train: Mapping[str, Sequence[Any]], test: Mapping[str, Sequence[Any]],
                   checkpoints: Mapping[str, str | Path], cache_dir: Path, cv_folds: int = 0,
                   views: Sequence[str] = VIEWS, seed: int = 0, conv: ConvProbeConfig | None = None,
                   log: Callable[[str], None] = lambda _: None) -> dict[str, Any]:
    """Probe ``cues``: ``train`` / ``test`` / ``checkpoints`` map each cue's task to its training episodes,
    held-out episodes and SkillFormer checkpoint. Logistic probes of ``views`` (with ``cv_folds``-fold
    cross-validation when >= 2); with ``conv``, instead the conv probe trained from scratch on those of
    ``views`` in :data:`CONV_VIEWS`. Returns the JSON-ready report (rows and inputs)."""
    rows: list[ProbeRow] = []
    inputs: dict[str, Any] = {}
    by_task: dict[str, list[CueSpec]] = {}
    for name in cues:
        by_task.setdefault(CUES[name].task, []).append(CUES[name])
    for task, specs in by_task.items():
        episodes = list(train[task]) + list(test[task])
        fit_count = len(train[task])
        rgb, tactile, about = frozen_modalities(checkpoints[task], episodes, cache_dir / task)
        inputs[task] = {"checkpoint": about, "train_episodes": fit_count, "test_episodes": len(test[task])}
        log(f"{task}: features of {len(episodes)} episodes ready")
        for spec in specs:
            samples = cue_samples(spec, episodes)
            fit = samples.episode < fit_count
            if conv is not None:
                modalities = {"rgb": rgb, "tactile": tactile}
                for view in (v for v in views if v in CONV_VIEWS and modalities[v.split()[0]] is not None):
                    rows.append(conv_probe(spec.name, view, modalities[view.split()[0]], samples, fit, conv, seed))
                    log(json.dumps(rows[-1].to_dict()))
                continue
            features = view_features(samples, rgb, tactile, views)
            for view, x in features.items():
                rows.append(probe_view(spec.name, view, x[fit], samples.label[fit], samples.episode[fit], x[~fit],
                                       samples.label[~fit], samples.episode[~fit], cv_folds, seed))
                log(json.dumps(rows[-1].to_dict()))
    return {"cues": {n: {"task": CUES[n].task, "meant_for": CUES[n].meant_for, "label": CUES[n].label} for n in cues},
            "inputs": inputs, "cv_folds": cv_folds if conv is None else 0, "seed": seed,
            "conv": None if conv is None else dataclasses.asdict(conv), "rows": [r.to_dict() for r in rows]}


def markdown_table(report: Mapping[str, Any]) -> str:
    """The report's rows as one Markdown table per cue and view (accuracy [95% interval], chance)."""
    cv = int(report.get("cv_folds", 0)) >= 2

    def cell(acc: float | None, interval: Sequence[float | None]) -> str:
        if acc is None:
            return "n/a"
        lo, hi = interval
        return f"{acc:.2f} [{lo:.2f}, {hi:.2f}]"

    header = "| cue | probe | view | held-out accuracy [95% CI] | chance |"
    rule = "| --- | --- | --- | --- | --- |"
    if cv:
        header += f" {report['cv_folds']}-fold CV (train episodes) [95% CI] | CV chance |"
        rule += " --- | --- |"
    lines = [header, rule]
    for row in report["rows"]:
        line = (f"| {row['cue']} | {row['learner']} | {row['view']} | {cell(row['accuracy'], row['interval'])} | "
                f"{row['chance']:.2f} |")
        if cv:
            line += f" {cell(row['cv_accuracy'], row['cv_interval'])} | {row['cv_chance']:.2f} |"
        lines.append(line)
    return "\n".join(lines)
