"""SkillFormer training batches: from sampled ticks to window tokens, as the online estimator builds them.

A batch of B samples references, per modality, the frames of B current windows and of up to B x K
memory windows. :class:`WindowBatcher` collects the *distinct* frames (:func:`.frames.unique_refs`),
reads them once from the memory-mapped export (or, for a frozen encoder, takes their cached features,
:mod:`.feature_cache`) and records index tensors that gather the encoded tokens back into windows.
:class:`SkillFormerStep` does the encoding and the fusion in one ``forward`` (so DDP sees every
parameter use inside it).

Tokens are exactly what the online estimator computes: ``encode_rgb`` / ``encode_tactile`` of the
prepared frames, or, for a frozen encoder, its projection applied to the cached encoder features
(``P_m f_m(o)``; equal by construction, checked in ``tests/core/training/test_batches.py``).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Sequence

import numpy as np
import torch
from torch import Tensor, nn

from ..errors import ModelError
from ..estimator.windows import window_indices_batch
from .feature_cache import FrozenFeatures
from ..model.inputs import frames_to_tensor
from ..model.inputs import prepare_frames
from .frames import read_frames, unique_refs
from .sampler import TickSamples
from ..streams import TACTILE_STREAMS

__all__ = ["FrameSet", "WindowBatch", "WindowBatcher", "SkillFormerStep", "TACTILE_STREAMS", "event_code"]


def event_code(skill_index: int, outcome: int) -> int:
    """One integer for the event that retained a memory window (skill and outcome), as the event schedules
    of training hold it: ``2 * skill + (outcome > 0)``; -1 is an empty slot."""
    return 2 * int(skill_index) + (1 if outcome > 0 else 0)



@dataclass
class FrameSet:
    """Distinct frames of one modality in a batch: pixels to encode, or cached frozen-encoder features."""

    frames: Tensor | None = None  # (U, 3, H, W) float in [0, 1]
    background: Tensor | None = None  # (U, 3, H, W): FAF no-contact frame of each frame's sensor
    features: Tensor | None = None  # (U, F) frozen encoder output

    @property
    def size(self) -> int:
        data = self.features if self.features is not None else self.frames
        return 0 if data is None else int(data.shape[0])


@dataclass
class WindowBatch:
    """One training batch on the training device. ``*_index`` gather the FrameSet's tokens into windows;
    memory indices use -1 for an empty slot (zero features)."""

    rgb: FrameSet
    rgb_index: Tensor  # (B, H_rgb)
    tactile: FrameSet | None  # left and right frames together
    tactile_index: Tensor | None  # (B, H_tac, 2): [..., 0] left, [..., 1] right
    memory_rgb: FrameSet | None
    memory_rgb_index: Tensor | None  # (B, K, H_rgb)
    memory_tactile: FrameSet | None
    memory_tactile_index: Tensor | None  # (B, K, H_tac, 2)
    skill: Tensor  # (B,) queried skill
    target: Tensor  # (B,) float32 annotated progress of the queried skill
    queries: Tensor | None = None  # (B, q) skills queried per sample (samples with several queries)
    query_targets: Tensor | None = None  # (B, q) float32 their annotated progress
    query_weights: Tensor | None = None  # (B, q) float32 their loss weights (rows sum to 1)
    memory_event: Tensor | None = None  # (B, K) event_code of the event that retained each slot (-1 empty)


class WindowBatcher:
    """Builds :class:`WindowBatch` from samples: window indices, distinct frames, memory slots."""

    def __init__(
        self,
        episodes: Sequence[Any],
        model_config: Any,
        capacity: int,
        device: torch.device,
        needs_background: bool,
        frozen: dict[str, FrozenFeatures] | None = None,
    ) -> None:
        self.episodes = list(episodes)
        self.config = model_config
        self.capacity = capacity
        self.device = device
        self.use_tactile = bool(model_config.use_tactile)
        self.rgb_size = tuple(model_config.rgb_encoder.image_size)
        self.tactile_size = tuple(model_config.tactile_encoder.image_size)
        self.frozen = dict(frozen or {})  # "rgb" / "tactile" -> cached features of a frozen encoder
        self.targets = [np.asarray(ep.targets, dtype=np.float32) for ep in self.episodes]  # small: (T, S) each
        self.backgrounds: list[np.ndarray] | None = None
        if needs_background and self.use_tactile and "tactile" not in self.frozen:
            # Per episode, the first frame of each sensor (the gripper starts open), as online.
            self.backgrounds = [
                np.stack([prepare_frames(np.asarray(getattr(ep, stream)[:1]), self.tactile_size)[0]
                          for stream in TACTILE_STREAMS])
                for ep in self.episodes
            ]  # each (2, h, w, 3)

    def _long(self, array: np.ndarray) -> Tensor:
        return torch.from_numpy(np.ascontiguousarray(array, dtype=np.int64)).to(self.device)

    def _frame_set(self, modality: str, episode: np.ndarray, frames: np.ndarray) -> tuple[FrameSet, np.ndarray]:
        """Distinct frames of windows ``frames (N, H)`` of episodes ``episode (N,)``; inverse ``(N, H, n_streams)``."""
        streams = ("rgb",) if modality == "rgb" else TACTILE_STREAMS
        refs, inverse = unique_refs(episode[:, None, None], frames[:, :, None], len(streams))
        if modality in self.frozen:
            return FrameSet(features=self.frozen[modality].rows(refs)), inverse
        size = self.rgb_size if modality == "rgb" else self.tactile_size
        pixels = frames_to_tensor(read_frames(self.episodes, streams, refs, size), self.device)
        background = None
        if modality == "tactile" and self.backgrounds is not None:
            bg = np.stack([self.backgrounds[e][s] for e, s, _ in refs]) if len(refs) else \
                np.zeros((0, size[1], size[0], 3), dtype=np.uint8)
            background = frames_to_tensor(bg, self.device)
        return FrameSet(frames=pixels, background=background), inverse

    def build(self, samples: TickSamples, schedules: Sequence[np.ndarray],
              event_codes: Sequence[np.ndarray] | None = None) -> WindowBatch:
        """``schedules[e]`` is episode e's ``(T, K)`` retained event ticks per tick (-1 empty), and
        ``event_codes[e]`` (optional) the :func:`event_code` of each slot's event in the same layout.

        Samples with several queries per tick (``samples.queries``) also get ``queries`` /
        ``query_targets`` / ``query_weights``.
        """
        cfg = self.config
        e, t = samples.episode, samples.tick
        rgb, rgb_inv = self._frame_set("rgb", e, window_indices_batch(t, cfg.rgb_horizon, cfg.rgb_stride))
        tactile = tactile_index = None
        if self.use_tactile:
            tactile, tac_inv = self._frame_set("tactile", e, window_indices_batch(t, cfg.tactile_horizon,
                                                                                  cfg.tactile_stride))
            tactile_index = self._long(tac_inv)  # (B, H_tac, 2)
        memory = self._memory(samples, schedules)
        if event_codes is not None and self.capacity > 0:
            memory["memory_event"] = self._long(np.stack([event_codes[ei][ti] for ei, ti in zip(e, t)]))  # (B, K)
        target = np.array([self.targets[ei][ti, k] for ei, ti, k in zip(e, t, samples.skill)], dtype=np.float32)
        extra: dict[str, Tensor] = {}
        if samples.queries is not None and samples.query_weights is not None:
            rows = np.stack([self.targets[ei][ti, ks] for ei, ti, ks in zip(e, t, samples.queries)])  # (B, q)
            extra["queries"] = self._long(samples.queries)
            extra["query_targets"] = torch.from_numpy(rows.astype(np.float32)).to(self.device)
            extra["query_weights"] = torch.from_numpy(np.asarray(samples.query_weights, np.float32)).to(self.device)
        return WindowBatch(
            rgb=rgb, rgb_index=self._long(rgb_inv[..., 0]), tactile=tactile, tactile_index=tactile_index,
            **memory, skill=self._long(samples.skill), target=torch.from_numpy(target).to(self.device), **extra,
        )

    def _memory(self, samples: TickSamples, schedules: Sequence[np.ndarray]) -> dict[str, Any]:
        out: dict[str, Any] = dict.fromkeys(("memory_rgb", "memory_rgb_index", "memory_tactile",
                                             "memory_tactile_index"))
        k = self.capacity
        if k == 0:
            return out
        cfg = self.config
        batch = len(samples)
        slots = np.stack([schedules[ei][ti] for ei, ti in zip(samples.episode, samples.tick)])  # (B, K)
        rows, cols = np.nonzero(slots >= 0)  # (V,) each: the filled slots
        owners, ticks = samples.episode[rows], slots[rows, cols]
        rgb_index = np.full((batch, k, cfg.rgb_horizon), -1, dtype=np.int64)
        tac_index = np.full((batch, k, cfg.tactile_horizon, 2), -1, dtype=np.int64)
        if rows.size:
            out["memory_rgb"], inv = self._frame_set("rgb", owners,
                                                     window_indices_batch(ticks, cfg.rgb_horizon, cfg.rgb_stride))
            rgb_index[rows, cols] = inv[..., 0]  # (V, H_rgb)
            if self.use_tactile:
                out["memory_tactile"], inv = self._frame_set(
                    "tactile", owners, window_indices_batch(ticks, cfg.tactile_horizon, cfg.tactile_stride))
                tac_index[rows, cols] = inv  # (V, H_tac, 2)
        out["memory_rgb_index"] = self._long(rgb_index)
        if self.use_tactile:
            out["memory_tactile_index"] = self._long(tac_index)
        return out


def _gather_padded(tokens: Tensor | None, index: Tensor, like: Tensor) -> Tensor:
    """``tokens (U, d)`` gathered by ``index`` (any shape, -1 = zero row) -> ``(*index.shape, d)``."""
    d = like.shape[-1]
    if tokens is None:
        tokens = like.new_zeros((0, d))
    padded = torch.cat([tokens, tokens.new_zeros((1, d))])  # (U + 1, d): row U is the empty slot
    return padded[torch.where(index < 0, torch.full_like(index, tokens.shape[0]), index)]


def _repeat(tensor: Tensor | None, times: int) -> Tensor | None:
    return None if tensor is None else tensor.repeat_interleave(times, dim=0)


class SkillFormerStep(nn.Module):
    """Encode a :class:`WindowBatch` and fuse: ``forward(batch, skill_embeddings (B, E)) -> (B,)``.

    With ``skill_embeddings (B, q, E)`` every sample's windows are fused with each of its q queries
    (the encoders still run once per distinct frame; with ``context_attention = "skill_independent"``
    the window's transformer layers too) and the result is ``(B, q)``.
    """

    def __init__(self, model: nn.Module, capacity: int, memory_grad: bool,
                 skill_embeddings: Tensor | None = None) -> None:
        super().__init__()
        self.model = model
        self.capacity = capacity
        self.memory_grad = memory_grad
        # (S, E) text embeddings of the task's skills: what the model's event tags are computed from
        self.skill_embeddings = skill_embeddings

    def tokens(self, frames: FrameSet | None, modality: str) -> Tensor | None:
        """``(U, d)`` tokens of a FrameSet, ``None`` when it is empty."""
        if frames is None or frames.size == 0:
            return None
        model = self.model
        if frames.features is not None:
            # A frozen encoder: only its projection P_m runs (encode_* = P_m(f_m(frames))).
            projection = model.rgb_proj if modality == "rgb" else model.tactile_proj
            return projection(frames.features.to(model.dtype))
        if modality == "rgb":
            return model.encode_rgb(frames.frames)
        if frames.background is not None:
            return model.encode_tactile(frames.frames, background=frames.background)
        return model.encode_tactile(frames.frames)

    def _tagged(self, memory: Any, codes: Tensor | None) -> Any:
        """``memory`` with the model's event tag of each filled slot added to its tokens, as
        :func:`~skillformer_core.estimator.memory.event_tagger` adds it at retention (with gradients here)."""
        from ..model import WindowTokens

        if codes is None or self.skill_embeddings is None:
            raise ModelError("a model with event tags trains with the events of its memory slots: the batch "
                             "needs memory_event and the step the skill embeddings")
        filled = codes >= 0  # (B, K)
        skill = torch.where(filled, codes // 2, torch.zeros_like(codes))
        embedding = self.skill_embeddings[skill] * filled.unsqueeze(-1).to(self.skill_embeddings.dtype)  # (B, K, E)
        outcome = torch.where(codes % 2 == 1, 1.0, -1.0) * filled  # (B, K): 0 for an empty slot
        tag = self.model.event_tag(embedding, outcome).unsqueeze(2)  # (B, K, 1, d)
        return WindowTokens(*(None if f is None else f + tag.to(f.dtype)
                              for f in (memory.rgb, memory.tactile_left, memory.tactile_right)))

    def forward(self, batch: WindowBatch, skill_embeddings: Tensor) -> Tensor:
        from ..model import WindowTokens

        rgb_tokens = self.tokens(batch.rgb, "rgb")  # (U_rgb, d)
        assert rgb_tokens is not None
        current_rgb = rgb_tokens[batch.rgb_index]  # (B, H_rgb, d)
        left = right = None
        if batch.tactile is not None and batch.tactile_index is not None:
            gathered = self.tokens(batch.tactile, "tactile")[batch.tactile_index]  # (B, H_tac, 2, d)
            left, right = gathered[:, :, 0], gathered[:, :, 1]  # (B, H_tac, d) each
        memory = None
        if self.capacity > 0 and batch.memory_rgb_index is not None:
            # Without memory_grad the memory windows are encoded like at inference (no graph kept).
            with torch.set_grad_enabled(self.memory_grad and torch.is_grad_enabled()):
                mem_rgb = self.tokens(batch.memory_rgb, "rgb")
                mem_tac = self.tokens(batch.memory_tactile, "tactile")
            mem_left = mem_right = None
            if batch.memory_tactile_index is not None:
                gathered = _gather_padded(mem_tac, batch.memory_tactile_index, current_rgb)  # (B, K, H_tac, 2, d)
                mem_left, mem_right = gathered[..., 0, :], gathered[..., 1, :]  # (B, K, H_tac, d) each
            memory = WindowTokens(_gather_padded(mem_rgb, batch.memory_rgb_index, current_rgb),  # (B, K, H_rgb, d)
                                  mem_left, mem_right)
            if getattr(self.model, "has_event_tags", False):
                memory = self._tagged(memory, batch.memory_event)
        if skill_embeddings.ndim == 3:  # (B, q, E): several queries of every sample
            batch_size, queries = skill_embeddings.shape[:2]
            flat_queries = skill_embeddings.reshape(batch_size * queries, -1)
            if getattr(self.model.config, "context_attention", "full") == "skill_independent":
                # The context does not see the query: each window's layers once for its q queries.
                flat = self.model.fuse(WindowTokens(current_rgb, left, right), memory, flat_queries)
                return flat.view(batch_size, queries)
            current = WindowTokens(_repeat(current_rgb, queries), _repeat(left, queries), _repeat(right, queries))
            if memory is not None:
                memory = WindowTokens(_repeat(memory.rgb, queries), _repeat(memory.tactile_left, queries),
                                      _repeat(memory.tactile_right, queries))
            flat = self.model.fuse(current, memory, flat_queries)
            return flat.view(batch_size, queries)
        return self.model.fuse(WindowTokens(current_rgb, left, right), memory, skill_embeddings)
