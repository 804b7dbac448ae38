"""How a run optimises: the learning-rate schedule, the AdamW parameter groups and the training precision."""

from __future__ import annotations

import math
from typing import Any

import torch
from torch import nn

from ..errors import ConfigError
from .config import TrainConfig

__all__ = ["lr_factor", "resolve_precision", "build_param_groups"]

# Parameters that get no weight decay besides biases and norm weights: learned embeddings/tokens.
_NO_DECAY_NAMES = ("rgb_time", "tactile_time", "modality", "segment", "state_token", "first_frame")
_ENCODER_PREFIXES = ("rgb_encoder.", "tactile_encoder.", "image_encoder.")


def lr_factor(step: int, total_steps: int, config: TrainConfig) -> float:
    """Multiplier of the base learning rates at optimizer step ``step`` (0-based).

    Linear warm-up over ``warmup_steps`` (from 1/warmup to 1), then constant or cosine decay to
    ``min_lr_ratio`` at the last step.
    """
    warmup = config.warmup_steps
    if step < warmup:
        return (step + 1) / warmup
    if config.schedule == "constant":
        return 1.0
    span = max(1, total_steps - warmup - 1)
    progress = min(1.0, (step - warmup) / span)
    floor = config.min_lr_ratio
    return floor + (1.0 - floor) * 0.5 * (1.0 + math.cos(math.pi * progress))


def resolve_precision(precision: str, device: torch.device) -> str:
    """The training precision ``"fp32"`` / ``"bf16"`` that ``precision`` (``auto`` / fp32 / bf16) means on ``device``.

    ``auto`` picks bf16 only where it is computed natively: a CUDA device that supports it, or a CPU on
    which oneDNN has bf16 kernels (AVX512-BF16 / AMX); elsewhere bf16 is emulated and far slower.
    """
    if precision != "auto":
        return precision
    if device.type == "cuda":
        return "bf16" if torch.cuda.is_bf16_supported() else "fp32"
    try:
        native = bool(torch.ops.mkldnn._is_mkldnn_bf16_supported())
    except (AttributeError, RuntimeError):  # a torch build without oneDNN
        native = False
    return "bf16" if native else "fp32"


def build_param_groups(model: nn.Module, lr: float, encoder_lr: float, weight_decay: float) -> list[dict[str, Any]]:
    """AdamW groups: (encoders | rest) x (decay | no decay); frozen parameters are left out.

    No decay for biases, normalisation weights (1-D) and the learned embedding tables / tokens. Each
    group records its ``base_lr`` so the schedule can scale it.
    """
    groups: dict[tuple[bool, bool], list[nn.Parameter]] = {}
    for name, param in model.named_parameters():
        if not param.requires_grad:
            continue
        encoder = name.startswith(_ENCODER_PREFIXES)
        decay = param.ndim >= 2 and name.rsplit(".", 1)[-1] not in _NO_DECAY_NAMES
        groups.setdefault((encoder, decay), []).append(param)
    out = []
    for (encoder, decay), params in sorted(groups.items()):
        base = encoder_lr if encoder else lr
        out.append({"params": params, "lr": base, "base_lr": base, "weight_decay": weight_decay if decay else 0.0,
                    "group": f"{'encoder' if encoder else 'fusion'}/{'decay' if decay else 'no_decay'}"})
    if not out:
        raise ConfigError("the model has no trainable parameters")
    return out
