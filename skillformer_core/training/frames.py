"""Frames from memory-mapped episodes to encoder input tensors, the way the online estimator does it.

Training must feed the encoders exactly what inference feeds them, or the model learns one input
distribution and is deployed on another. The online estimator (:mod:`skillformer_core.estimator.online`) resizes a
frame that is not at the encoder's input size with :func:`skillformer_core.images.resize`, then turns
uint8 ``(N, H, W, 3)`` into float ``(N, 3, H, W) / 255``; :func:`prepare_frames` and
:func:`skillformer_core.model.inputs.frames_to_tensor` (the one conversion, which the estimator calls
too) are the same two steps for batches.

Batches gather each distinct frame once (:func:`gather_unique`): a batch of B windows with horizon H
references up to B * H frames, but ticks drawn from the same episode share frames, and memory windows
of one episode are the same few event windows, so encoding unique frames is never more and often much
less work. Reading is a sorted fancy index per episode into the memmap, which touches only those pages.
"""

from __future__ import annotations

from typing import Any, Sequence

import numpy as np

from ..recordings.dataset import episode_stream
from ..errors import DatasetError
from ..model.inputs import prepare_frames

__all__ = ["unique_refs", "read_frames", "gather_unique"]


def unique_refs(
    episode_index: np.ndarray, frame_index: np.ndarray, num_streams: int
) -> tuple[np.ndarray, np.ndarray]:
    """Distinct ``(episode, stream, frame)`` references and the inverse map.

    ``episode_index`` and ``frame_index`` are int arrays broadcastable to ``(*L, num_streams)`` (a last
    axis of 1 means "the same frame of every stream"): entry ``[..., s]`` refers to frame ``f`` of
    stream ``s`` of episode ``e``. Returns ``(refs (U, 3) int64 rows (episode, stream, frame), inverse
    (*L, num_streams))``. Rows are sorted by episode, stream, frame: each (episode, stream) is one
    contiguous run with ascending frames, i.e. one sorted memmap read.
    """
    e = np.asarray(episode_index, dtype=np.int64)
    f = np.asarray(frame_index, dtype=np.int64)
    shape = np.broadcast_shapes(e.shape, f.shape)
    if shape and shape[-1] == 1:
        shape = shape[:-1] + (num_streams,)  # the same (episode, frame) for every stream
    if not shape or shape[-1] != num_streams:
        raise DatasetError(f"frame references: last axis must index the {num_streams} streams, got shape {shape}")
    e, f = np.broadcast_to(e, shape), np.broadcast_to(f, shape)
    s = np.broadcast_to(np.arange(num_streams, dtype=np.int64), shape)
    if f.size and int(f.min()) < 0:
        raise DatasetError(f"frame references: negative frame index {int(f.min())}")
    stacked = np.stack([e.reshape(-1), s.reshape(-1), f.reshape(-1)], axis=1)  # (N, 3)
    refs, inverse = np.unique(stacked, axis=0, return_inverse=True)  # lexicographic: episode, stream, frame
    return refs, inverse.reshape(shape)


def read_frames(episodes: Sequence[Any], streams: Sequence[str], refs: np.ndarray,
                size: tuple[int, int]) -> np.ndarray:
    """uint8 ``(U, H, W, 3)`` frames at ``size`` for ``refs`` rows (episode, stream index, frame)."""
    out: list[np.ndarray] = []
    if len(refs):
        # Boundaries of the runs of equal (episode, stream): one fancy-indexed memmap read per run.
        change = np.flatnonzero((np.diff(refs[:, 0]) != 0) | (np.diff(refs[:, 1]) != 0)) + 1
        for run in np.split(np.arange(len(refs)), change):
            ep, st = int(refs[run[0], 0]), int(refs[run[0], 1])
            array = episode_stream(episodes[ep], streams[st])
            rows = refs[run, 2]
            if rows[-1] >= array.shape[0]:
                raise DatasetError(
                    f"episode {getattr(episodes[ep], 'episode', ep)!r}: frame {int(rows[-1])} of {streams[st]} is "
                    f"out of range (T={array.shape[0]})"
                )
            out.append(prepare_frames(np.asarray(array[rows]), size))
    return np.concatenate(out) if out else np.zeros((0, size[1], size[0], 3), dtype=np.uint8)


def gather_unique(
    episodes: Sequence[Any],
    streams: Sequence[str],
    episode_index: np.ndarray,
    frame_index: np.ndarray,
    size: tuple[int, int],
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`unique_refs` + :func:`read_frames`: ``(frames (U, H, W, 3), inverse, refs (U, 3))``."""
    refs, inverse = unique_refs(episode_index, frame_index, len(streams))
    return read_frames(episodes, streams, refs, size), inverse, refs
