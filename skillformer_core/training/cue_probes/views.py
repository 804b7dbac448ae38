"""The features a probe reads for each labelled tick, per view, and the frozen features of a checkpoint's
encoders that they come from.

Views (features of a tick ``t``): ``timing`` (seconds since the instance started and since the episode's
first tick: what a cue readable from timing alone gives away), ``rgb`` / ``tactile`` / ``rgb+tactile``,
each as ``frame`` (the frame at ``t``; tactile: both sensors) and ``window`` (the frames of the model's
observation window at ``t``, :func:`~skillformer_core.estimator.windows.window_indices_batch` with the
checkpoint's horizon and stride, so motion and trend cues are visible as to the model). Features are the
checkpoint's frozen encoders' through :class:`~skillformer_core.training.feature_cache.FrozenFeatures`
(the trainer's cached-feature path; tactile with its background subtraction against each sensor's first
frame).
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Sequence

import numpy as np
import torch

from ...errors import DatasetError
from ...estimator.windows import window_indices_batch
from ...recordings.dataset import episode_stream
from ..feature_cache import FrozenFeatures
from ..tactile_pretraining.probe import pixel_features
from .cues import CueSamples

__all__ = ["VIEWS", "PIXEL_SIZE", "with_change", "ModalityFeatures", "view_features", "frozen_modalities"]

#: The views of :func:`view_features`, in report order: encoder features, then the pixel baseline.
VIEWS = ("timing", "rgb frame", "rgb window", "tactile frame", "tactile window", "rgb+tactile frame",
         "rgb+tactile window", "rgb pixels frame", "rgb pixels window", "tactile pixels frame",
         "tactile pixels window")
#: (W, H) of the pixel baseline: each frame area-averaged to this size (as the tactile pretraining probes).
PIXEL_SIZE = (16, 12)


def with_change(window: Any) -> Any:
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
        (:func:`with_change`): ``(N, streams * (2H - 1) * F)``."""
        frames = self._frames(samples, window)
        n, horizon = frames.shape
        parts = []
        for s in range(len(self.frozen.streams)):
            refs = np.stack([np.repeat(samples.episode, horizon), np.full(n * horizon, s), frames.reshape(-1)], 1)
            parts.append(with_change(self.frozen.rows(refs).cpu().numpy().reshape(n, horizon, -1)))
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
        return with_change(pixels.reshape(n * streams, horizon, -1)).reshape(n, -1)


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



def frozen_modalities(checkpoint: str | Path, episodes: Sequence[Any], cache_dir: Path,
                      device: torch.device = torch.device("cpu")
                      ) -> tuple[ModalityFeatures, ModalityFeatures | None, dict[str, Any]]:
    """The frozen RGB and tactile features of ``episodes`` from the encoders of a SkillFormer checkpoint,
    through the trainer's :class:`FrozenFeatures` (cached under ``cache_dir/<modality>``), with the
    model's window horizon and stride; and a description of the checkpoint for the report."""
    from ...model.checkpoint import load_checkpoint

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

