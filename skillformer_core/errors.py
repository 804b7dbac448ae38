"""Typed errors of the SkillFormer core.

One exception type per subsystem, all deriving from :class:`SkillformerError`, so a caller (a CLI, a
ROS node) can catch the family and report it, and a test can assert the precise kind. Every message
names the file, topic, field or value that caused it.
"""

from __future__ import annotations

__all__ = [
    "SkillformerError",
    "ConfigError",
    "TaskError",
    "AnnotationError",
    "ImageError",
    "BagError",
    "SyncError",
    "DatasetError",
    "CheckpointError",
    "ModelError",
    "TrainingError",
    "EngineError",
]


class SkillformerError(Exception):
    """Base class of every error raised by skillformer_core."""


class ConfigError(SkillformerError, ValueError):
    """A configuration file or dataclass field is missing, mistyped or out of range."""


class TaskError(ConfigError):
    """A task definition (skill graph) is inconsistent, or a skill name is unknown."""


class AnnotationError(SkillformerError, ValueError):
    """An annotation file is malformed or inconsistent (overlap, unknown skill, end < start, ...)."""


class ImageError(SkillformerError, ValueError):
    """An image payload cannot be turned into an RGB array (encoding, size, data length, NaN)."""


class BagError(SkillformerError):
    """A recording cannot be read or written (missing, truncated, missing topic, bad message)."""


class SyncError(SkillformerError, ValueError):
    """Invalid synchronizer configuration or input."""


class DatasetError(SkillformerError):
    """An exported episode directory is missing, incomplete or inconsistent."""


class CheckpointError(SkillformerError):
    """A checkpoint is missing, corrupted, or does not match the expected config / vocabulary."""


class ModelError(SkillformerError, ValueError):
    """Model inputs have the wrong shape, dtype or content."""


class TrainingError(SkillformerError, RuntimeError):
    """Training cannot go on with its inputs and settings (e.g. the loss became NaN or infinite)."""


class EngineError(SkillformerError):
    """An inference engine cannot run a model: its package is missing, the model cannot be exported to
    it, or its compiled graph cannot be read (see :mod:`skillformer_core.engine`)."""
