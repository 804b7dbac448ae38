"""ReWiND baseline: a causal transformer over frozen per-frame features and an instruction embedding.

ReWiND (Zhang et al., 2025) predicts task progress from a video clip and a language instruction:
frozen image features (DINOv2 ViT-B/14, 768-d) and a MiniLM-L12 sentence embedding (384-d) are each
projected to the model width; a 4-layer, 8-head transformer runs over ``[text; frames]`` with a causal
mask and a learned first-frame embedding; a sigmoid head gives one progress value per frame. Clips
hold at most 16 frames. Training appends a reversed ("rewound") segment to 80% of the clips so the
model learns that progress can decrease, and pairs 20% with a mismatched instruction as zero-progress
negatives.

Here: the CPU default uses frozen EfficientNet-Lite0 features (ImageNet weights shipped on PyPI) and
the packaged MiniLM-L6 (MiniLM-L12 is not on PyPI); :meth:`RewindConfig.paper` takes a DINOv2
directory and, if available, a MiniLM-L12 directory (d=512, 8 heads, 4 layers).

Per-skill protocol (how a task-level model is scored on skills, as the paper does). ReWiND is given a
skill's text as its instruction: it is trained on *per-skill clips* -- frames sampled from the skill
instance's annotated start up to a random tick inside it (:func:`sample_clip_indices`), the
instruction is the skill description's embedding and the targets are that skill's progress targets
(clipped to [0, 1]: a sigmoid head cannot express a conditional skill's -1 failure). At evaluation
the progress of skill k at tick t is the last output for the clip from a start tick to t
(:meth:`ReWiNDModel.predict_sequence`; the caller picks the start, e.g. the skill instance's annotated
start, which favours the baseline, or 0 for the task-level reading).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import torch
from torch import Tensor, nn

from ..errors import ConfigError, ModelError
from .config import EncoderConfig, TextConfig, _check_int, _from_mapping, fields_to_dict
from .encoders import FrameEncoder, build_encoder

__all__ = [
    "RewindConfig",
    "ReWiNDModel",
    "AugmentedClip",
    "clip_indices",
    "sample_clip_indices",
    "rewind_indices",
    "rewind_augment",
    "mismatched_instruction",
    "augment_clip",
]


@dataclass(frozen=True)
class RewindConfig:
    """The ReWiND baseline's architecture (defaults: CPU; :meth:`paper`: the paper's setting)."""

    #: Frozen per-frame image encoder (must have freeze=True: ReWiND's features are fixed and cached).
    image_encoder: EncoderConfig = field(
        default_factory=lambda: EncoderConfig(kind="efficientnet_lite0", freeze=True)
    )
    #: Instruction encoder (ReWiND: MiniLM-L12; default: the packaged MiniLM-L6).
    text: TextConfig = field(default_factory=TextConfig)
    #: Width of the instruction embeddings.
    text_dim: int = 384
    #: Transformer width (ReWiND: 512).
    d_model: int = 128
    #: Attention heads (ReWiND: 8); must divide d_model.
    n_heads: int = 4
    #: Transformer layers (ReWiND: 4).
    n_layers: int = 4
    #: Feed-forward width as a multiple of d_model.
    ff_mult: int = 4
    #: Dropout inside the transformer.
    dropout: float = 0.1
    #: Longest clip (ReWiND: 16 frames).
    max_frames: int = 16

    def __post_init__(self) -> None:
        owner = "RewindConfig"
        if not isinstance(self.image_encoder, EncoderConfig):
            raise ConfigError(f"{owner}.image_encoder must be an EncoderConfig, got {type(self.image_encoder).__name__}")
        if not self.image_encoder.freeze:
            raise ConfigError(f"{owner}.image_encoder.freeze must be True (ReWiND uses frozen, cached frame features)")
        if not isinstance(self.text, TextConfig):
            raise ConfigError(f"{owner}.text must be a TextConfig, got {type(self.text).__name__}")
        for name, minimum in (("text_dim", 1), ("d_model", 8), ("n_heads", 1), ("n_layers", 1), ("ff_mult", 1),
                              ("max_frames", 2)):
            _check_int(owner, name, getattr(self, name), minimum)
        if self.d_model % self.n_heads:
            raise ConfigError(f"{owner}.n_heads={self.n_heads} must divide d_model={self.d_model}")
        if isinstance(self.dropout, bool) or not isinstance(self.dropout, (int, float)) or not 0.0 <= self.dropout < 1.0:
            raise ConfigError(f"{owner}.dropout must be a float in [0, 1), got {self.dropout!r}")
        if self.text.kind == "minilm" and self.text_dim != 384:
            raise ConfigError(f"{owner}.text_dim must be 384 for a MiniLM text encoder, got {self.text_dim}")

    def to_dict(self) -> dict[str, Any]:
        return fields_to_dict(self)

    @classmethod
    def from_dict(cls, data: Any) -> "RewindConfig":
        values = _from_mapping(cls, data, "RewindConfig")
        if "image_encoder" in values and not isinstance(values["image_encoder"], EncoderConfig):
            values["image_encoder"] = EncoderConfig.from_dict(values["image_encoder"])
        if "text" in values and not isinstance(values["text"], TextConfig):
            values["text"] = TextConfig.from_dict(values["text"])
        return cls(**values)

    @classmethod
    def paper(cls, dinov2_dir: str, minilm_l12_dir: str | None = None, **overrides: Any) -> "RewindConfig":
        """ReWiND as the paper trained it: frozen DINOv2 ViT-B/14, MiniLM text, d=512, 8 heads, 4 layers."""
        values: dict[str, Any] = dict(
            image_encoder=EncoderConfig(kind="dinov2", weights_dir=dinov2_dir, freeze=True),
            text=TextConfig(kind="minilm", weights_dir=minilm_l12_dir),
            d_model=512,
            n_heads=8,
            n_layers=4,
        )
        values.update(overrides)
        return cls(**values)



class ReWiNDModel(nn.Module):
    """``[text; frames]`` -> causal transformer -> per-frame sigmoid progress."""

    def __init__(self, config: RewindConfig, load_pretrained: bool = True) -> None:
        super().__init__()
        d = config.d_model
        self.image_encoder: FrameEncoder = build_encoder(config.image_encoder, load_pretrained)
        assert config.image_encoder.freeze
        self.feature_dim = self.image_encoder.feature_dim
        self.frame_proj = nn.Linear(self.feature_dim, d)
        self.text_proj = nn.Linear(config.text_dim, d)
        # Added to the first frame's token only: with a causal mask it tells every later frame where the
        # clip started (ReWiND's only positional signal).
        self.first_frame = nn.Parameter(torch.zeros(d))
        layer = nn.TransformerEncoderLayer(
            d_model=d, nhead=config.n_heads, dim_feedforward=config.ff_mult * d, dropout=config.dropout,
            activation="gelu", batch_first=True, norm_first=True,
        )
        self.transformer = nn.TransformerEncoder(layer, num_layers=config.n_layers, enable_nested_tensor=False)
        self.out_norm = nn.LayerNorm(d)
        self.head = nn.Linear(d, 1)
        nn.init.normal_(self.first_frame, std=0.02)
        self.config = dataclasses.replace(
            config,
            image_encoder=dataclasses.replace(config.image_encoder, backbone_config=self.image_encoder.backbone_config),
        )
        # Causal mask of the longest sequence (text + max_frames); sliced per call.
        length = config.max_frames + 1
        mask = torch.triu(torch.ones(length, length, dtype=torch.bool), diagonal=1)  # True = may not attend
        self.register_buffer("causal_mask", mask, persistent=False)

    @property
    def dtype(self) -> torch.dtype:
        return self.first_frame.dtype

    @torch.no_grad()
    def encode_frames(self, frames: Tensor) -> Tensor:
        """``(N, 3, H, W)`` float in [0, 1] -> ``(N, F)`` frozen features (cache them: they never change)."""
        self.image_encoder.eval()
        return self.image_encoder(frames.to(self.dtype))

    def forward(self, frame_feats: Tensor, text_emb: Tensor, lengths: Tensor | None = None) -> Tensor:
        """Per-frame progress ``(B, T)`` in (0, 1) for clips ``frame_feats (B, T, F)`` and instructions
        ``text_emb (B, E)``. ``lengths (B,)``: valid frames per clip (padding at the end); outputs past a
        clip's length are 0. Padding never changes valid outputs: attention is causal."""
        if frame_feats.ndim != 3 or frame_feats.shape[-1] != self.feature_dim:
            raise ModelError(f"frame_feats must be (B, T, {self.feature_dim}), got {tuple(frame_feats.shape)}")
        batch, frames = frame_feats.shape[:2]
        if not 1 <= frames <= self.config.max_frames:
            raise ModelError(f"clips must hold 1..{self.config.max_frames} frames, got {frames}")
        if text_emb.shape != (batch, self.config.text_dim):
            raise ModelError(f"text_emb must be ({batch}, {self.config.text_dim}), got {tuple(text_emb.shape)}")
        tokens = self.frame_proj(frame_feats.to(self.dtype))  # (B, T, d)
        first = torch.zeros(frames, 1, dtype=tokens.dtype, device=tokens.device)
        first[0] = 1.0
        tokens = tokens + first * self.first_frame  # (B, T, d): first frame marked
        text = self.text_proj(text_emb.to(self.dtype)).unsqueeze(1)  # (B, 1, d)
        sequence = torch.cat([text, tokens], dim=1)  # (B, 1 + T, d)
        hidden = self.transformer(sequence, mask=self.causal_mask[: frames + 1, : frames + 1])  # (B, 1 + T, d)
        progress = torch.sigmoid(self.head(self.out_norm(hidden[:, 1:])).squeeze(-1))  # (B, T)
        if lengths is not None:
            if lengths.shape != (batch,):
                raise ModelError(f"lengths must be ({batch},), got {tuple(lengths.shape)}")
            valid = torch.arange(frames, device=progress.device)[None, :] < lengths.to(progress.device)[:, None]
            progress = progress * valid.to(progress.dtype)  # (B, T)
        return progress

    @torch.no_grad()
    def predict_sequence(self, frame_feats: Tensor, text_emb: Tensor, start: int = 0, stride: int = 1,
                         batch_size: int = 256) -> Tensor:
        """Progress at every tick ``t >= start`` of one episode: ``frame_feats (T, F)``, ``text_emb (E,)``
        -> ``(T - start,)``. Tick t's value is the last output for the clip :func:`clip_indices`
        (start, t, max_frames, stride): causal, no future frames."""
        if frame_feats.ndim != 2 or text_emb.ndim != 1:
            raise ModelError(f"predict_sequence needs frame_feats (T, F) and text_emb (E,), got "
                             f"{tuple(frame_feats.shape)}, {tuple(text_emb.shape)}")
        total = frame_feats.shape[0]
        if not 0 <= start < total:
            raise ModelError(f"start={start} must be in [0, {total})")
        max_frames = self.config.max_frames
        outputs = []
        ticks = list(range(start, total))
        for chunk_start in range(0, len(ticks), batch_size):
            chunk = ticks[chunk_start: chunk_start + batch_size]
            index = np.zeros((len(chunk), max_frames), dtype=np.int64)
            lengths = np.zeros(len(chunk), dtype=np.int64)
            for row, t in enumerate(chunk):
                idx = clip_indices(start, t, max_frames, stride)
                index[row, : idx.size] = idx
                lengths[row] = idx.size
            width = int(lengths.max())
            clips = frame_feats[torch.from_numpy(index[:, :width])]  # (n, width, F)
            text = text_emb.unsqueeze(0).expand(len(chunk), -1)  # (n, E)
            pred = self.forward(clips, text, torch.from_numpy(lengths))  # (n, width)
            outputs.append(pred[torch.arange(len(chunk)), torch.from_numpy(lengths - 1)])  # (n,)
        return torch.cat(outputs)


# ------------------------------------------------------------------------------ clip sampling
def clip_indices(start: int, end: int, max_frames: int, stride: int = 1) -> np.ndarray:
    """Frame indices of the clip ending at ``end`` (inclusive), at most ``max_frames`` long, oldest first.

    Frames ``stride`` apart going back from ``end`` but not before ``start``; when more than
    ``max_frames`` remain, ``max_frames`` are spread uniformly over ``[start, end]`` (both kept), so a
    clip always shows where the segment began and where it is now.
    """
    if end < start or max_frames < 1 or stride < 1:
        raise ModelError(f"clip_indices: need start <= end, max_frames >= 1, stride >= 1; got {start}, {end}, "
                         f"{max_frames}, {stride}")
    idx = np.arange(end, start - 1, -stride)[::-1]
    if idx.size <= max_frames:
        return idx.astype(np.int64)
    if max_frames == 1:
        return np.array([end], dtype=np.int64)
    return np.unique(np.round(np.linspace(start, end, max_frames)).astype(np.int64))


def sample_clip_indices(start: int, end: int, rng: np.random.Generator, max_frames: int) -> np.ndarray:
    """A training clip from a segment ``[start, end]``: from ``start`` to a uniformly drawn tick in it."""
    if end < start:
        raise ModelError(f"sample_clip_indices: end {end} < start {start}")
    last = int(rng.integers(start, end + 1))
    return clip_indices(start, last, max_frames)


def rewind_indices(length: int, rng: np.random.Generator, max_frames: int = 16) -> np.ndarray:
    """Positions into a clip of ``length`` frames for a rewound clip: the first ``L`` frames forward,
    then ``R >= 1`` of them backwards (``L-2, L-3, ...``), ``L + R <= max_frames``.

    A clip of fewer than 2 frames cannot be rewound and is returned unchanged.
    """
    if length < 2 or max_frames < 3:
        return np.arange(length, dtype=np.int64)
    forward = int(rng.integers(2, min(length, max_frames - 1) + 1))  # L in [2, min(length, max-1)]
    back = int(rng.integers(1, min(forward - 1, max_frames - forward) + 1))  # R in [1, min(L-1, max-L)]
    reverse = np.arange(forward - 2, forward - 2 - back, -1)
    return np.concatenate([np.arange(forward), reverse]).astype(np.int64)


def rewind_augment(clip_feats: Any, progress: Any, rng: np.random.Generator, max_frames: int = 16) -> tuple[Any, Any]:
    """ReWiND's video rewinding: append a reversed segment so progress decreases along it.

    ``clip_feats (T, F)`` and ``progress (T,)`` (numpy or torch, indexed the same way) -> the rewound
    pair ``(T', F)``, ``(T',)``; pure (the randomness comes from ``rng``).
    """
    if len(clip_feats) != len(progress):
        raise ModelError(f"rewind_augment: {len(clip_feats)} frames but {len(progress)} progress values")
    index = rewind_indices(len(clip_feats), rng, max_frames)
    if isinstance(clip_feats, Tensor):
        t_index = torch.from_numpy(index).to(clip_feats.device)
        return clip_feats[t_index], progress[t_index.to(progress.device)]
    return clip_feats[index], progress[index]


def mismatched_instruction(index: int, num_instructions: int, rng: np.random.Generator) -> int:
    """Uniformly one of the other instructions (a negative: its targets are zero progress)."""
    if num_instructions < 2:
        raise ModelError(f"mismatched_instruction needs at least 2 instructions, got {num_instructions}")
    if not 0 <= index < num_instructions:
        raise ModelError(f"instruction index {index} out of range [0, {num_instructions})")
    other = int(rng.integers(0, num_instructions - 1))
    return other + 1 if other >= index else other


@dataclass(frozen=True)
class AugmentedClip:
    """One training clip after augmentation. ``kind``: "plain", "rewound" or "mismatched"."""

    feats: Any  # (T', F)
    progress: Any  # (T',)
    instruction: int
    kind: str


def augment_clip(
    clip_feats: Any,
    progress: Any,
    instruction: int,
    num_instructions: int,
    rng: np.random.Generator,
    rewind_prob: float = 0.8,
    mismatch_prob: float = 0.2,
    max_frames: int = 16,
) -> AugmentedClip:
    """ReWiND's per-clip augmentation: with ``mismatch_prob`` pair the clip with another instruction and
    zero targets; otherwise rewind it with ``rewind_prob``. (A mismatched clip is not also rewound: its
    target is zero everywhere, so rewinding would teach nothing.)"""
    if not 0.0 <= rewind_prob <= 1.0 or not 0.0 <= mismatch_prob <= 1.0:
        raise ConfigError(f"augment_clip: probabilities must be in [0, 1], got rewind={rewind_prob}, "
                          f"mismatch={mismatch_prob}")
    if num_instructions >= 2 and rng.random() < mismatch_prob:
        other = mismatched_instruction(instruction, num_instructions, rng)
        zeros = progress * 0
        return AugmentedClip(clip_feats, zeros, other, "mismatched")
    if rng.random() < rewind_prob:
        feats, prog = rewind_augment(clip_feats, progress, rng, max_frames)
        return AugmentedClip(feats, prog, instruction, "rewound")
    return AugmentedClip(clip_feats, progress, instruction, "plain")
