"""Exported task tactile frames labelled with the contact that was rendered into them (read-only).

An exported synthetic episode (``data/export/<task>/<episode>``) comes from a bag whose ``synth.json``
names the generator's task, index, seed and options; rebuilding that :class:`RenderedEpisode` (script
and driver schedules only, no rendering) gives each tactile frame's capture time, hence the
:class:`ContactState` behind it. Each exported tick's tactile stamp is matched exactly to its frame in
the sensor's schedule (header stamp, else the log time). Labels are what the image shows (mirrored for
the right finger). The background of a frame is its sensor's first exported frame, as online.

:func:`load_task_frames` also re-renders a few frames per episode through
:func:`~skillformer_core.synth.tactile_corpus.export_chain` and counts how many equal the exported
frame byte for byte: the proof that the corpus's chain is the export's.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from ...recordings.dataset import open_dataset
from ...errors import DatasetError
from ...synth.generate import RenderedEpisode, SynthOptions
from ...synth.tactile_corpus import export_chain
from ...synth.world import CONTACT_SHAPES

__all__ = ["TaskFrames", "load_task_frames", "render_task_frames", "concat_task_frames"]

_SIDES = (("tactile_left", 1), ("tactile_right", 2))


@dataclass
class TaskFrames:
    """Frames ``(N, H, W, 3)`` with backgrounds, labels (as :class:`TactileCorpus`, ``shape`` indexing
    :data:`CONTACT_SHAPES`, -1 none), ``episode (N,)`` index into ``episodes``, and the reproduction count."""

    episodes: list[str]
    episode: np.ndarray
    frames: np.ndarray
    backgrounds: np.ndarray
    side: np.ndarray
    contact: np.ndarray
    shape: np.ndarray
    force: np.ndarray
    shear: np.ndarray
    twist: np.ndarray
    offset: np.ndarray
    reproduced: int
    checked: int

    def __len__(self) -> int:
        return int(self.frames.shape[0])


def _match(schedule_stamps: np.ndarray, stamps: np.ndarray) -> np.ndarray | None:
    idx = np.clip(np.searchsorted(schedule_stamps, stamps), 0, len(schedule_stamps) - 1)
    return idx if np.array_equal(schedule_stamps[idx], stamps) else None


def _append(parts: dict[str, list[np.ndarray]], frames: np.ndarray, background: np.ndarray, episode: int,
            side: int, states: Sequence[Any]) -> None:
    """Add one sensor's frames of one episode and their contact labels (as that sensor sees them: the
    right sensor's mirrored) to ``parts``."""
    shown = [s.mirrored() if side == 1 else s for s in states]
    parts["frames"].append(frames)
    parts["backgrounds"].append(np.repeat(background[None], len(frames), axis=0))
    parts["episode"].append(np.full(len(frames), episode, np.int64))
    parts["side"].append(np.full(len(frames), side, np.int64))
    parts["contact"].append(np.array([s.in_contact for s in shown], bool))
    parts["shape"].append(np.array([CONTACT_SHAPES.index(s.shape) if s.in_contact else -1 for s in shown], np.int64))
    parts["force"].append(np.array([s.force for s in shown], np.float32))
    parts["shear"].append(np.array([s.shear_px for s in shown], np.float32).reshape(-1, 2))
    parts["twist"].append(np.array([s.twist_rad for s in shown], np.float32))
    parts["offset"].append(np.array([s.offset_px for s in shown], np.float32).reshape(-1, 2))


def load_task_frames(export_root: str | Path, max_episodes: int | None = None, tick_stride: int = 2,
                     check_per_episode: int = 4) -> TaskFrames:
    """Labelled tactile frames of up to ``max_episodes`` episodes of one export root (every
    ``tick_stride``-th tick, both sensors). Episodes whose bag manifest is gone are skipped."""
    parts: dict[str, list[np.ndarray]] = {k: [] for k in ("episode", "frames", "backgrounds", "side", "contact",
                                                          "shape", "force", "shear", "twist", "offset")}
    names: list[str] = []
    reproduced = checked = 0
    rng = np.random.default_rng(0)
    for data in open_dataset(export_root):
        if max_episodes is not None and len(names) >= max_episodes:
            break
        manifest_path = Path(data.meta["source_bag"]) / "synth.json"
        if not manifest_path.is_file():
            continue
        manifest = json.loads(manifest_path.read_text())
        options = SynthOptions.from_dict(manifest["options"])
        rendered = RenderedEpisode(manifest["task"], int(manifest["index"]), int(manifest["seed"]), options)
        size = tuple(data.meta["tactile_size"])
        ticks = np.arange(0, int(data.meta["num_ticks"]), tick_stride)
        e = len(names)
        names.append(str(data.meta["episode"]))
        for side, (stream, column) in enumerate(_SIDES):
            schedule = rendered.schedules[stream]
            stamps = np.asarray(data.stamps_ns[:, column])
            idx = _match(schedule.stamp_ns, stamps)
            if idx is None:
                idx = _match(schedule.log_time_ns, stamps)
            if idx is None:
                raise DatasetError(f"{data.path}: {stream} stamps match neither the header stamps nor the log "
                                   "times of the bag's generator schedule")
            array = getattr(data, stream)
            frames = np.asarray(array[ticks])
            states = [rendered.script.contact_state(float(schedule.capture_s[i])) for i in idx[ticks]]
            _append(parts, frames, np.asarray(array[0]), e, side, states)
            for t in rng.choice(len(idx), size=min(check_per_episode, len(idx)), replace=False):
                i = int(idx[t])
                image = rendered.gelsights[stream].render(
                    rendered.script.contact_state(float(schedule.capture_s[i])), frame_index=i)
                again = export_chain(image, size, options.compressed_tactile, options.jpeg_quality)
                reproduced += int(np.array_equal(again, np.asarray(array[t])))
                checked += 1
    if not names:
        raise DatasetError(f"{export_root}: no exported episode with its bag's synth.json")
    cat = {k: np.concatenate(v) for k, v in parts.items()}
    return TaskFrames(episodes=names, reproduced=reproduced, checked=checked, **cat)


def concat_task_frames(parts: list[TaskFrames]) -> TaskFrames:
    """Several roots' frames as one set (episode indices renumbered)."""
    names: list[str] = []
    episode = []
    for p in parts:
        episode.append(p.episode + len(names))
        names.extend(p.episodes)
    fields = ("frames", "backgrounds", "side", "contact", "shape", "force", "shear", "twist", "offset")
    return TaskFrames(episodes=names, episode=np.concatenate(episode),
                      reproduced=sum(p.reproduced for p in parts), checked=sum(p.checked for p in parts),
                      **{f: np.concatenate([getattr(p, f) for p in parts]) for f in fields})


def render_task_frames(task: str, seed: int, episodes: int, frame_stride: int = 3,
                       options: SynthOptions | None = None, size: tuple[int, int] = (64, 48)) -> TaskFrames:
    """Labelled tactile frames of ``episodes`` task episodes rendered in memory by the task generator
    (nothing is written), every ``frame_stride``-th sensor frame, through the export's chain
    (:func:`export_chain`, proven byte-identical to exported frames by :func:`load_task_frames`).

    For tasks with no export at hand; ``options`` default to the paper-scale set's (JPEG topics)."""
    options = options if options is not None else SynthOptions.paper_scale()
    parts: dict[str, list[np.ndarray]] = {k: [] for k in ("episode", "frames", "backgrounds", "side", "contact",
                                                          "shape", "force", "shear", "twist", "offset")}
    names = []
    for e in range(episodes):
        rendered = RenderedEpisode(task, e, seed, options)
        names.append(rendered.name)
        for side, (stream, _) in enumerate(_SIDES):
            schedule, renderer = rendered.schedules[stream], rendered.gelsights[stream]

            def frame(i: int) -> tuple[np.ndarray, object]:
                state = rendered.script.contact_state(float(schedule.capture_s[i]))
                image = renderer.render(state, frame_index=i)
                return export_chain(image, size, options.compressed_tactile, options.jpeg_quality), state

            background, _ = frame(0)
            picked = range(0, len(schedule), frame_stride)
            frames, states = zip(*(frame(i) for i in picked))
            _append(parts, np.stack(frames), background, e, side, states)
    cat = {k: np.concatenate(v) for k, v in parts.items()}
    return TaskFrames(episodes=names, reproduced=0, checked=0, **cat)
