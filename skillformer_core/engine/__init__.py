"""Inference engines: what computes a tick's frame encodings and fusion for the online estimator.

- ``"torch"`` (:class:`TorchEngine`): the model's own modules; any device and precision.
- ``"onnxruntime"`` (:class:`~.onnxruntime_engine.OnnxRuntimeEngine`): ONNX graphs exported from the
  checkpoint (:mod:`.graphs`: the encoders with their input conversion, and the fusion of all S skills
  with the shared context and state-token-only last layer), cached keyed by the checkpoint's hash
  (:mod:`.onnx_cache`), run on ONNX Runtime's CPU provider in float32.

Both give the same progress to float rounding (``tests/core/engine``). An engine implements
:class:`TickEngine`; :func:`make_engine` builds one by name.
"""

from __future__ import annotations

from pathlib import Path
from typing import Protocol

import numpy as np
import torch
from torch import Tensor, nn

from ..errors import ConfigError
from ..model.skillformer import WindowTokens
from .torch_engine import TorchEngine

__all__ = ["ENGINES", "DEFAULT_ENGINE", "TickEngine", "TorchEngine", "make_engine",
           "check_engine"]

ENGINES = ("torch", "onnxruntime")
#: The engine the nodes, ``skillformer-bag eval`` and the benchmarks use unless told otherwise: the faster
#: per-tick compute measured on the project's CPU machines (docs/performance.md).
DEFAULT_ENGINE = "onnxruntime"


class TickEngine(Protocol):
    """The three calls of an online tick."""

    name: str
    version: str  # of the package that computes (torch, onnxruntime)

    def prepare(self, num_skills: int, memory_slots: int | None) -> None:
        """Build what :meth:`fuse` needs for ``num_skills`` queries and K memory slots (None: no memory)."""

    def encode_rgb(self, frames: np.ndarray) -> Tensor:
        """uint8 ``(N, H, W, 3)`` at the encoder's input size -> tokens ``(N, d)``."""

    def encode_tactile(self, frames: np.ndarray, background: np.ndarray | None = None) -> Tensor:
        """uint8 ``(N, h, w, 3)`` (+ each frame's no-contact background, same shape) -> tokens ``(N, d)``."""

    def fuse(self, current: WindowTokens, memory: WindowTokens | None, skill_embeddings: Tensor) -> Tensor:
        """Progress ``(S,)`` of every skill for one window and memory (batch 1)."""


def check_engine(name: str, device: str | torch.device = "cpu", precision: str = "fp32") -> None:
    """ConfigError unless ``name`` is an engine that can run on ``device`` in ``precision``."""
    if name not in ENGINES:
        raise ConfigError(f"engine must be one of {list(ENGINES)}, got {name!r}")
    if name == "onnxruntime":
        if torch.device(device).type != "cpu":
            raise ConfigError(f"engine 'onnxruntime' runs on the CPU only; device {str(device)!r} needs engine: torch")
        if precision != "fp32":
            raise ConfigError(f"engine 'onnxruntime' computes in fp32; precision {precision!r} needs engine: torch")


def make_engine(name: str, model: nn.Module, checkpoint_dir: str | Path | None = None,
                cache_dir: str | Path | None = None, num_threads: int | None = None) -> "TickEngine | None":
    """The engine ``name`` for ``model``; None for "torch" (the estimator builds its own on its device).

    "onnxruntime": graphs cached next to ``checkpoint_dir`` (or in ``cache_dir``); a model without a
    checkpoint directory needs ``cache_dir``. ConfigError for an unknown engine or a missing cache
    directory; EngineError where the engine cannot run the model.
    """
    check_engine(name)
    if name == "torch":
        return None
    from .onnxruntime_engine import OnnxRuntimeEngine

    if checkpoint_dir is not None:
        return OnnxRuntimeEngine.for_checkpoint(checkpoint_dir, model, cache_dir, num_threads)
    if cache_dir is None:
        raise ConfigError("engine 'onnxruntime' for a model without a checkpoint directory needs a cache directory")
    return OnnxRuntimeEngine.for_model(model, cache_dir, num_threads)
