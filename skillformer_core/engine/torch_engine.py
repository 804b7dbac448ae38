"""The ``torch`` engine: a tick's calls run by the model's own modules (any device and precision)."""

from __future__ import annotations

import numpy as np
import torch
from torch import Tensor, nn

from ..model.inputs import frames_to_tensor
from ..model.skillformer import WindowTokens

__all__ = ["TorchEngine"]


class TorchEngine:
    """``model.encode_rgb`` / ``encode_tactile`` / ``fuse`` on ``device``, frames converted to
    ``encoder_dtype``. The model is used as it is (the caller sets its device, precision, eval mode)."""

    name = "torch"

    def __init__(self, model: nn.Module, device: torch.device, encoder_dtype: torch.dtype) -> None:
        self.version = torch.__version__
        self.model = model
        self.device = device
        self.encoder_dtype = encoder_dtype
        # Backgrounds converted once per episode, not per tick: (the array given, its tensor), newest last
        # (a tick's pair and the one-sensor rows that frames encoded ahead use).
        self._backgrounds: list[tuple[np.ndarray, Tensor]] = []

    def prepare(self, num_skills: int, memory_slots: int | None) -> None:
        """Nothing to build ahead of the first tick."""

    def encode_rgb(self, frames: np.ndarray) -> Tensor:
        return self.model.encode_rgb(frames_to_tensor(frames, self.device, self.encoder_dtype))  # (N, d)

    def encode_tactile(self, frames: np.ndarray, background: np.ndarray | None = None) -> Tensor:
        pixels = frames_to_tensor(frames, self.device, self.encoder_dtype)  # (N, 3, h, w)
        if background is None:
            return self.model.encode_tactile(pixels)  # (N, d)
        converted = next((tensor for given, tensor in self._backgrounds if given is background), None)
        if converted is None:
            converted = frames_to_tensor(background, self.device, self.encoder_dtype)
            self._backgrounds = self._backgrounds[-2:] + [(background, converted)]
        return self.model.encode_tactile(pixels, background=converted)  # (N, d)

    def fuse(self, current: WindowTokens, memory: WindowTokens | None, skill_embeddings: Tensor) -> Tensor:
        return self.model.fuse(current, memory, skill_embeddings)  # (S,)
