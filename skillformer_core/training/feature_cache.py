"""Per-frame features of frozen encoders, computed once per run and cached in the run directory.

A frozen encoder maps a frame to the same feature in every epoch, so encoding it again at every step
is pure waste -- and the generic ImageNet EfficientNet-Lite0 (the CPU "w/o FAF" ablation, ReWiND's CPU
image encoder) costs ~10 ms per frame here, 30x a step's budget. Its features for every frame of every
training episode are computed once (under ``torch.inference_mode``, float32, in the frame
preparation the online estimator uses) and stored as ``<dir>/<episode>__<stream>.npy`` with a JSON
sidecar holding a fingerprint of what they depend on (encoder config and weights, the episode's
export metadata, the stream). A mismatching or unreadable cache entry is recomputed, never served.
"""

from __future__ import annotations

import hashlib
import json
import os
import tempfile
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np
import torch
from torch import Tensor, nn

from ..errors import ModelError
from ..recordings.dataset import episode_stream
from ..model.inputs import frames_to_tensor
from ..model.inputs import prepare_frames
from .run_dir import atomic_write_text

__all__ = ["encoder_digest", "fingerprint", "cached_array", "FrozenFeatures"]


def encoder_digest(module: nn.Module, config: dict[str, Any]) -> str:
    """Digest of an encoder: its config (minus weight locations) and every weight."""
    config = {k: v for k, v in config.items() if k != "weights_dir"}  # where weights were found is not what they are
    digest = hashlib.sha256(json.dumps(config, sort_keys=True, default=str).encode())
    for name, value in module.state_dict().items():
        digest.update(name.encode())
        raw = value.detach().cpu().contiguous().reshape(-1).view(torch.uint8)  # the bytes, whatever the dtype
        digest.update(raw.numpy().tobytes())
    return digest.hexdigest()


def fingerprint(encoder: str, episode: Any, extra: str = "") -> str:
    """Cache key of one episode's features: encoder digest, the episode's export metadata, ``extra``."""
    digest = hashlib.sha256(encoder.encode())
    digest.update(json.dumps(getattr(episode, "meta", {}), sort_keys=True, default=str).encode())
    digest.update(extra.encode())
    return digest.hexdigest()[:24]


def cached_array(path: Path, key: str, shape: tuple[int, ...], compute: Callable[[], np.ndarray],
                 write: bool) -> np.ndarray:
    """float32 array ``shape`` from ``path`` if its sidecar says ``key``, else ``compute()`` (cached if ``write``)."""
    sidecar = path.with_suffix(".json")
    if path.is_file() and sidecar.is_file():
        try:
            info = json.loads(sidecar.read_text())
            array = np.load(path, allow_pickle=False)
            if info.get("key") == key and array.shape == shape and array.dtype == np.float32:
                return array
        except (OSError, ValueError):
            pass  # unreadable: recompute below
    array = np.ascontiguousarray(compute(), dtype=np.float32)
    if array.shape != shape:
        raise ModelError(f"{path}: computed features have shape {array.shape}, expected {shape}")
    if write:
        path.parent.mkdir(parents=True, exist_ok=True)
        # Sidecar out first, back last: a run killed in between leaves an array without a sidecar,
        # which is recomputed, never an array that a stale sidecar vouches for.
        sidecar.unlink(missing_ok=True)
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.stem}.", suffix=".npy")
        os.close(fd)
        try:
            np.save(tmp, array, allow_pickle=False)
            os.replace(tmp, path)
        finally:
            Path(tmp).unlink(missing_ok=True)
        atomic_write_text(sidecar, json.dumps({"key": key, "shape": list(shape)}))
    return array


class FrozenFeatures:
    """Features ``(F,)`` of every frame of some streams of some episodes, as one table on the device.

    ``table[offsets[e, s] + t]`` is the feature of frame ``t`` of stream ``streams[s]`` of episode ``e``.
    """

    def __init__(self, table: Tensor, offsets: np.ndarray, streams: Sequence[str], lengths: Sequence[int]) -> None:
        self.table = table  # (R, F)
        self.offsets = offsets  # (E, S) first row of each (episode, stream)
        self.streams = tuple(streams)
        self.lengths = [int(n) for n in lengths]  # (E,) ticks per episode

    @property
    def dim(self) -> int:
        return int(self.table.shape[1])

    def rows(self, refs: np.ndarray) -> Tensor:
        """Features ``(U, F)`` of ``refs`` rows (episode, stream index, frame), as from ``unique_refs``."""
        index = self.offsets[refs[:, 0], refs[:, 1]] + refs[:, 2]
        return self.table[torch.from_numpy(np.ascontiguousarray(index, dtype=np.int64)).to(self.table.device)]

    def episode(self, e: int, stream: str) -> Tensor:
        """``(T, F)`` features of one stream of episode ``e``."""
        s = self.streams.index(stream)
        start = int(self.offsets[e, s])
        stop = start + self.lengths[e]
        return self.table[start:stop]

    @classmethod
    @torch.inference_mode()
    def build(
        cls,
        encoder: nn.Module,
        config: dict[str, Any],
        episodes: Sequence[Any],
        streams: Sequence[str],
        size: tuple[int, int] | None,
        directory: Path,
        device: torch.device,
        write: bool,
        background: bool = False,
        batch_frames: int = 128,
    ) -> "FrozenFeatures":
        """Compute (or load) the features of ``encoder`` for every frame of ``streams`` of ``episodes``.

        Frames are prepared at ``size`` (W, H) as online does; ``None`` feeds them as stored (the encoder
        resizes them itself).

        ``background``: the encoder takes each stream's first frame of the episode as its no-contact
        background (FAF), as the online estimator gives it.
        """
        was_training = encoder.training
        encoder.eval()
        arrays, lengths = [], []
        digest = encoder_digest(encoder, config)
        try:
            for episode in episodes:
                lengths.append(int(episode.num_ticks))
                for stream in streams:
                    source = episode_stream(episode, stream)

                    def prepare(frames: np.ndarray) -> Tensor:
                        frames = np.asarray(frames)
                        return frames_to_tensor(frames if size is None else prepare_frames(frames, size), device)

                    def compute(source: np.ndarray = source) -> np.ndarray:
                        first = prepare(source[:1]) if background else None
                        parts = []
                        for start in range(0, source.shape[0], batch_frames):
                            frames = prepare(source[start:start + batch_frames])
                            out = encoder(frames, background=first) if first is not None else encoder(frames)
                            parts.append(out.float().cpu().numpy())
                        return np.concatenate(parts)

                    key = fingerprint(digest, episode, f"{stream}|{size}|{background}")
                    dim = int(getattr(encoder, "feature_dim"))
                    arrays.append(cached_array(directory / f"{episode.episode}__{stream}.npy", key,
                                               (int(episode.num_ticks), dim), compute, write))
        finally:
            encoder.train(was_training)
        sizes = np.array([a.shape[0] for a in arrays], dtype=np.int64)
        starts = np.concatenate([[0], np.cumsum(sizes)[:-1]]).astype(np.int64)
        table = torch.from_numpy(np.concatenate(arrays)).to(device)
        return cls(table, starts.reshape(len(episodes), len(streams)), streams, lengths)
