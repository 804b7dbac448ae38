"""The model package: encoders, SkillFormer fusion, FiLM and ReWiND baselines, text embeddings, checkpoints.

Files: ``config.py`` (dataclasses), ``encoders.py`` (per-frame image encoders), ``faf.py`` (FeelAnyForce
tactile encoder and its checkpoint conversion), ``text.py`` (frozen skill-text encoder),
``skillformer.py`` (the fusion model), ``film.py`` / ``rewind.py`` (baselines), ``checkpoint.py``
(JSON + safetensors; its parts ``checkpoint_document.py``, ``checkpoint_weights.py``, ``checkpoint_save.py``
and ``checkpoint_load.py``), ``torch_import.py`` (the only reader of third-party torch files).
"""

from __future__ import annotations

from .checkpoint import LoadedCheckpoint, load_checkpoint, read_checkpoint_config, save_checkpoint
from .config import EncoderConfig, ModelConfig, TextConfig
from .encoders import FrameEncoder, build_encoder
from .film import FiLMBaseline
from .rewind import ReWiNDModel, RewindConfig
from .skillformer import SkillFormer, VisuotactileBase, WindowFrames, WindowTokens, build_model
from .text import SkillEmbeddings, SkillTextEncoder

__all__ = [
    "EncoderConfig",
    "TextConfig",
    "ModelConfig",
    "FrameEncoder",
    "build_encoder",
    "WindowTokens",
    "WindowFrames",
    "VisuotactileBase",
    "SkillFormer",
    "FiLMBaseline",
    "build_model",
    "RewindConfig",
    "ReWiNDModel",
    "SkillEmbeddings",
    "SkillTextEncoder",
    "LoadedCheckpoint",
    "save_checkpoint",
    "load_checkpoint",
    "read_checkpoint_config",
]
