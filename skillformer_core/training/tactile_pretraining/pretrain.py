"""Pretraining the CPU conv tactile encoder on the generic contact corpus (FAF's role; issue 18 item 5).

The encoder is the class :func:`~skillformer_core.model.encoders.build_encoder` makes for the model's
tactile ``EncoderConfig`` (by default the CPU model's: conv, 64x48, channels 16-32-64-128, GroupNorm 8,
with FAF's background subtraction), fed exactly as the model feeds it: uint8 export frames through
:func:`~skillformer_core.model.inputs.frames_to_tensor`, the sensor's no-contact frame as
``background=``. A linear :class:`ContactHead` on its pooled feature predicts what the renderer was
told: contact or not, normal force, shear (x, y), torsion, contact position (x, y), and the indenter
family. A *linear* head, because the model reads the feature through a linear projection: what the
head can read, the fusion can.

Losses: binary cross-entropy of contact on every frame; on contact frames the mean squared error of
the standardised regression targets (statistics of the training corpus, stored with the head) and the
cross-entropy of the family. AdamW, linear warm-up, cosine decay; fp32 on CPU; deterministic for a seed.
"""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass, field
from typing import Any, Callable, Mapping

import numpy as np
import torch
import torch.nn.functional as F
from torch import Tensor, nn

from ...errors import ConfigError
from ...model.config import EncoderConfig
from ...model.encoders import ConvEncoder, build_encoder
from ...synth.tactile_corpus import CorpusConfig, TactileCorpus
from ...model.inputs import frames_to_tensor

__all__ = [
    "REGRESSION_TARGETS",
    "DEFAULT_TACTILE_ENCODER",
    "PretrainConfig",
    "ContactHead",
    "PretrainResult",
    "regression_targets",
    "pretrain_encoder",
    "encode_corpus",
]

#: Regression outputs of the head, in order.
REGRESSION_TARGETS = ("force", "shear_x", "shear_y", "twist", "offset_x", "offset_y")

#: The CPU model's tactile encoder (config/train/_base_cpu.yaml) with FAF's background subtraction.
DEFAULT_TACTILE_ENCODER = EncoderConfig(kind="conv", image_size=(64, 48), channels=(16, 32, 64, 128), norm_groups=8,
                                        background_subtraction=True)


def regression_targets(corpus: TactileCorpus, index: np.ndarray | slice | None = None) -> np.ndarray:
    """``(n, 6)`` float32 targets in :data:`REGRESSION_TARGETS` order."""
    sl = slice(None) if index is None else index
    return np.concatenate([corpus.force[sl, None], corpus.shear[sl], corpus.twist[sl, None], corpus.offset[sl]],
                          axis=1).astype(np.float32)


@dataclass(frozen=True)
class PretrainConfig:
    """A pretraining run: the corpus, the encoder and the optimisation. Every field is validated."""

    corpus: CorpusConfig = field(default_factory=lambda: CorpusConfig(seed=0, sensors=64, frames_per_sensor=256))
    encoder: EncoderConfig = DEFAULT_TACTILE_ENCODER
    steps: int = 2400
    batch_size: int = 64
    lr: float = 2e-3
    weight_decay: float = 1e-4
    warmup_steps: int = 100
    #: Weight of each regression target (REGRESSION_TARGETS order) in the regression loss. Shear and
    #: torsion are the subtle cues of the tasks (twisting, sliding, slip): weighted up against the easy
    #: force and position.
    regression_weights: tuple[float, ...] = (1.0, 3.0, 3.0, 3.0, 1.0, 1.0)
    #: Weight of the family cross-entropy against the contact and regression losses.
    family_weight: float = 0.5
    seed: int = 0
    num_threads: int = 1
    log_every: int = 100

    def __post_init__(self) -> None:
        owner = "PretrainConfig"
        if not isinstance(self.corpus, CorpusConfig):
            raise ConfigError(f"{owner}.corpus must be a CorpusConfig, got {type(self.corpus).__name__}")
        if not isinstance(self.encoder, EncoderConfig) or self.encoder.kind != "conv":
            raise ConfigError(f"{owner}.encoder must be a conv EncoderConfig, got {self.encoder!r}")
        if self.encoder.freeze:
            raise ConfigError(f"{owner}.encoder must not be frozen (it is what is trained)")
        for name, minimum in (("steps", 1), ("batch_size", 2), ("warmup_steps", 0), ("seed", 0),
                              ("num_threads", 1), ("log_every", 1)):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < minimum:
                raise ConfigError(f"{owner}.{name} must be an int >= {minimum}, got {value!r}")
        for name in ("lr", "weight_decay", "family_weight"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) or value < 0:
                raise ConfigError(f"{owner}.{name} must be a finite number >= 0, got {value!r}")
        if self.lr <= 0:
            raise ConfigError(f"{owner}.lr must be > 0, got {self.lr!r}")
        weights = self.regression_weights
        if (not isinstance(weights, (tuple, list)) or len(weights) != len(REGRESSION_TARGETS)
                or any(isinstance(w, bool) or not isinstance(w, (int, float)) or not w >= 0 for w in weights)):
            raise ConfigError(f"{owner}.regression_weights must be {len(REGRESSION_TARGETS)} numbers >= 0 "
                              f"({', '.join(REGRESSION_TARGETS)}), got {weights!r}")
        object.__setattr__(self, "regression_weights", tuple(float(w) for w in weights))

    def to_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {}
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            out[f.name] = value.to_dict() if hasattr(value, "to_dict") else list(value) if isinstance(value, tuple) else value
        return out

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> "PretrainConfig":
        if not isinstance(data, Mapping):
            raise ConfigError(f"PretrainConfig must be a mapping, got {type(data).__name__}")
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(data) - known)
        if unknown:
            raise ConfigError(f"PretrainConfig: unknown field(s) {unknown}; known: {sorted(known)}")
        values = dict(data)
        if "corpus" in values:
            values["corpus"] = CorpusConfig.from_dict(values["corpus"])
        if "encoder" in values:
            values["encoder"] = EncoderConfig.from_dict(values["encoder"])
        if isinstance(values.get("regression_weights"), list):
            values["regression_weights"] = tuple(values["regression_weights"])
        return cls(**values)


class ContactHead(nn.Module):
    """Linear read-out of the encoder feature: contact logit, standardised regressions, family logits."""

    def __init__(self, feature_dim: int, families: int, target_mean: Tensor, target_std: Tensor) -> None:
        super().__init__()
        self.families = int(families)
        self.linear = nn.Linear(feature_dim, 1 + len(REGRESSION_TARGETS) + self.families)
        self.register_buffer("target_mean", target_mean.float().view(1, -1))
        self.register_buffer("target_std", target_std.float().view(1, -1))

    def forward(self, features: Tensor) -> tuple[Tensor, Tensor, Tensor]:
        """``(N, F)`` -> contact logit ``(N,)``, standardised regressions ``(N, 6)``, family logits ``(N, C)``."""
        out = self.linear(features)
        r = len(REGRESSION_TARGETS)
        return out[:, 0], out[:, 1:1 + r], out[:, 1 + r:]

    def standardise(self, targets: Tensor) -> Tensor:
        return (targets - self.target_mean) / self.target_std


@dataclass
class PretrainResult:
    encoder: ConvEncoder
    head: ContactHead
    losses: list[float]  # mean total loss per logged window
    log: list[dict[str, float]]
    seconds: float


def _losses(encoder: ConvEncoder, head: ContactHead, corpus: TactileCorpus, index: np.ndarray,
            config: PretrainConfig, device: torch.device) -> tuple[Tensor, dict[str, float]]:
    frames = frames_to_tensor(corpus.frames[index], device)
    background = frames_to_tensor(corpus.frame_backgrounds(index), device)
    contact_logit, reg, fam_logit = head(encoder(frames, background=background))
    contact = torch.from_numpy(corpus.contact[index]).to(device)
    loss_contact = F.binary_cross_entropy_with_logits(contact_logit, contact.float())
    total = loss_contact
    parts = {"contact": float(loss_contact.detach())}
    if bool(contact.any()):
        target = head.standardise(torch.from_numpy(regression_targets(corpus, index)).to(device))
        weights = torch.tensor(config.regression_weights, device=device)
        loss_reg = ((reg[contact] - target[contact]) ** 2 * weights).sum(1).mean() / weights.sum()
        loss_fam = F.cross_entropy(fam_logit[contact], torch.from_numpy(corpus.family[index]).to(device)[contact])
        total = total + loss_reg + config.family_weight * loss_fam
        parts.update(regression=float(loss_reg.detach()), family=float(loss_fam.detach()))
    parts["total"] = float(total.detach())
    return total, parts


def pretrain_encoder(config: PretrainConfig, corpus: TactileCorpus,
                     log: Callable[[str], None] | None = None) -> PretrainResult:
    """Train a fresh encoder of ``config.encoder`` and its head on ``corpus`` for ``config.steps`` steps."""
    if corpus.config != config.corpus:
        raise ConfigError(f"pretrain_encoder: the corpus was generated with {corpus.config}, the config names "
                          f"{config.corpus}")
    torch.set_num_threads(config.num_threads)
    torch.manual_seed(config.seed)
    device = torch.device("cpu")
    encoder = build_encoder(config.encoder)
    if not isinstance(encoder, ConvEncoder):  # pragma: no cover - PretrainConfig requires kind conv
        raise ConfigError("pretraining needs a conv encoder")
    if not encoder.needs_background:
        raise ConfigError("pretraining feeds background-subtracted frames (FAF's preprocessing): set "
                          "encoder.background_subtraction: true")
    targets = regression_targets(corpus)[corpus.contact]
    head = ContactHead(encoder.feature_dim, len(corpus.families), torch.from_numpy(targets.mean(0)),
                       torch.from_numpy(targets.std(0) + 1e-6))
    params = list(encoder.parameters()) + list(head.parameters())
    optimizer = torch.optim.AdamW(params, lr=config.lr, weight_decay=config.weight_decay)

    def factor(step: int) -> float:
        if step < config.warmup_steps:
            return (step + 1) / config.warmup_steps
        progress = (step - config.warmup_steps) / max(1, config.steps - config.warmup_steps)
        return 0.02 + 0.98 * 0.5 * (1.0 + math.cos(math.pi * min(progress, 1.0)))

    scheduler = torch.optim.lr_scheduler.LambdaLR(optimizer, factor)
    rng = np.random.default_rng(config.seed)
    encoder.train()
    head.train()
    window: list[dict[str, float]] = []
    history: list[dict[str, float]] = []
    losses: list[float] = []
    start = time.perf_counter()
    for step in range(config.steps):
        index = np.sort(rng.choice(len(corpus), size=config.batch_size, replace=False))
        loss, parts = _losses(encoder, head, corpus, index, config, device)
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(params, 1.0)
        optimizer.step()
        scheduler.step()
        window.append(parts)
        if (step + 1) % config.log_every == 0 or step + 1 == config.steps:
            keys = sorted({k for w in window for k in w})
            mean = {k: float(np.mean([w[k] for w in window if k in w])) for k in keys}
            mean.update(step=step + 1, seconds=time.perf_counter() - start)
            history.append(mean)
            losses.append(mean["total"])
            window = []
            if log is not None:
                log(f"step {step + 1}/{config.steps}  " + "  ".join(f"{k} {mean[k]:.4f}" for k in keys)
                    + f"  {mean['seconds']:.0f}s")
    encoder.eval()
    head.eval()
    return PretrainResult(encoder, head, losses, history, time.perf_counter() - start)


@torch.no_grad()
def encode_corpus(encoder: nn.Module, frames: np.ndarray, backgrounds: np.ndarray | None,
                  batch: int = 256) -> np.ndarray:
    """Features ``(N, F)`` float32 of uint8 frames ``(N, H, W, 3)`` with per-frame backgrounds (or None for
    an encoder without background subtraction), fed as the model feeds them."""
    encoder.eval()
    device = torch.device("cpu")
    out = []
    for start in range(0, len(frames), batch):
        x = frames_to_tensor(frames[start:start + batch], device)
        if backgrounds is not None:
            out.append(encoder(x, background=frames_to_tensor(backgrounds[start:start + batch], device)))
        else:
            out.append(encoder(x))
    return torch.cat(out).numpy().astype(np.float32) if out else np.zeros((0, 0), np.float32)
