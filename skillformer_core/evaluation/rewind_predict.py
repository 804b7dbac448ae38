"""The ReWiND baseline at inference: causal clips of frozen frame features, every skill queried per tick.

Training (:mod:`skillformer_core.training.rewind_trainer`) and evaluation
(:mod:`skillformer_core.evaluation.run`) read ReWiND's clips and features through these functions, so the
model is evaluated exactly on the context it was trained on.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch
from torch import Tensor, nn

from ..recordings.dataset import episode_stream
from ..errors import ModelError
from ..tasks import TaskSpec
from ..model.inputs import frames_to_tensor
from ..model.rewind import clip_indices

__all__ = ["causal_clip", "episode_features", "rewind_predict_episode"]


def causal_clip(t: int, clip_frames: int, frame_stride: int) -> np.ndarray:
    """Frames ``(n <= clip_frames,)`` of the clip ending at tick ``t``: ``frame_stride`` apart, oldest first."""
    start = max(0, t - (clip_frames - 1) * frame_stride)
    return clip_indices(start, t, clip_frames, frame_stride)


@torch.inference_mode()
def episode_features(model: nn.Module, episode: Any, batch_frames: int = 64,
                     device: torch.device | None = None, perturbation: Any = None) -> Tensor:
    """Frozen features ``(T, F)`` of every RGB frame of ``episode`` (the encoder resizes the frames).

    ``perturbation`` (a :class:`~skillformer_core.estimator.perturbations.Perturbation`): its ``frames`` hook is
    applied to each tick's exported frames first -- the same pixels the window models see perturbed.
    """
    device = device or next(model.parameters()).device
    frames = episode_stream(episode, "rgb")
    if perturbation is not None:
        left, right = episode_stream(episode, "tactile_left"), episode_stream(episode, "tactile_right")
        frames = np.stack([perturbation.frames(np.asarray(frames[t]), np.asarray(left[t]), np.asarray(right[t]))[0]
                           for t in range(int(episode.num_ticks))])  # (T, H, W, 3)
    parts = []
    for start in range(0, int(episode.num_ticks), batch_frames):
        batch = frames_to_tensor(np.asarray(frames[start : start + batch_frames]), device)  # (n, 3, H, W)
        parts.append(model.encode_frames(batch).float())  # (n, F)
    return torch.cat(parts)  # (T, F)


@torch.inference_mode()
def rewind_predict_episode(
    model: nn.Module,
    episode: Any,
    task: TaskSpec,
    skill_embeddings: Tensor,
    frame_stride: int = 4,
    clip_frames: int | None = None,
    features: Tensor | np.ndarray | None = None,
    batch_size: int = 256,
    perturbation: Any = None,
) -> np.ndarray:
    """Causal ReWiND progress ``(T, S)`` float32 of every skill at every tick of ``episode``.

    Tick t's value for skill k is the model's output at the newest frame of the clip
    :func:`causal_clip` ``(t, clip_frames, frame_stride)`` -- frames up to t only -- with skill k's
    embedding as the instruction. ``clip_frames`` defaults to the model's ``max_frames``;
    ``features (T, F)`` may be given when already computed (else :func:`episode_features`). Use the
    values a checkpoint records in ``metadata["rewind"]`` to evaluate it as it was trained.

    ``perturbation`` (robustness suite) acts through the hooks that exist for a clip model: ``frames``
    on the wrist images before the frozen encoder (tactile ones are not its input), ``stride`` on the
    clip's frame spacing (sampling speed) and ``window`` on each clip's order (frame reversal; the value
    is still read at the clip's last position). It has no event memory, so memory blackout and event
    jitter leave it unchanged. Precomputed ``features`` cannot be combined with a frame perturbation.
    """
    if skill_embeddings.ndim != 2 or skill_embeddings.shape[0] != task.num_skills:
        raise ModelError(f"skill_embeddings must be ({task.num_skills}, E), got {tuple(skill_embeddings.shape)}")
    clip_frames = clip_frames or model.config.max_frames
    if not 1 <= clip_frames <= model.config.max_frames:
        raise ModelError(f"clip_frames must be in [1, {model.config.max_frames}], got {clip_frames}")
    was_training = model.training
    model.eval()
    try:
        device = next(model.parameters()).device
        changes_frames = perturbation is not None and _changes_frames(perturbation)
        if features is None:
            features = episode_features(model, episode, device=device,
                                        perturbation=perturbation if changes_frames else None)
        elif changes_frames:
            raise ModelError(f"perturbation {perturbation.label!r} changes the frames: pass features=None")
        if perturbation is not None:
            frame_stride = perturbation.stride(frame_stride)
        feats = torch.as_tensor(np.asarray(features) if not isinstance(features, Tensor) else features,
                                dtype=torch.float32, device=device)
        num_ticks = int(episode.num_ticks)
        if feats.shape[0] != num_ticks:
            raise ModelError(f"features have {feats.shape[0]} rows, the episode {num_ticks} ticks")
        index = np.zeros((num_ticks, clip_frames), dtype=np.int64)
        lengths = np.zeros(num_ticks, dtype=np.int64)
        for t in range(num_ticks):
            clip = causal_clip(t, clip_frames, frame_stride)
            if perturbation is not None:
                clip = perturbation.window(clip)
            index[t, : clip.size] = clip
            lengths[t] = clip.size
        embeddings = skill_embeddings.to(device=device, dtype=torch.float32)
        out = np.zeros((num_ticks, task.num_skills), dtype=np.float32)
        for lo in range(0, num_ticks, batch_size):
            rows = slice(lo, min(lo + batch_size, num_ticks))
            n = rows.stop - rows.start
            width = int(lengths[rows].max())
            clips = feats[torch.from_numpy(index[rows, :width]).to(device)]  # (n, width, F)
            length_t = torch.from_numpy(lengths[rows]).to(device)
            last = length_t - 1  # (n,) position of tick t in its clip
            for k in range(task.num_skills):
                text = embeddings[k].unsqueeze(0).expand(n, -1)  # (n, E)
                predicted = model(clips, text, length_t)  # (n, width)
                out[rows, k] = predicted[torch.arange(n, device=device), last].float().cpu().numpy()
        return out
    finally:
        model.train(was_training)


def _changes_frames(perturbation: Any) -> bool:
    """Whether ``perturbation`` overrides the identity ``frames`` hook."""
    from ..estimator.perturbations import Perturbation

    return type(perturbation).frames is not Perturbation.frames
