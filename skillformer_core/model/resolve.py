"""What an evaluation is given, resolved to a model and its skill embeddings.

A checkpoint directory, a loaded checkpoint or a model module (:func:`resolve_model`), and the skill
embeddings of a task in its vocabulary order from whatever a checkpoint stores (:func:`skill_embeddings_for`).
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from typing import Any, Mapping

from torch import Tensor, nn

from ..errors import CheckpointError
from ..tasks import TaskSpec

__all__ = ["ResolvedModel", "resolve_model", "skill_embeddings_for", "is_rewind"]


def skill_embeddings_for(source: Any, task: TaskSpec) -> Tensor:
    """``(S, E)`` embeddings of ``task``'s vocabulary in its order, from what a checkpoint stores.

    Accepts a :class:`~skillformer_core.model.text.SkillEmbeddings`, a mapping ``task name -> that``
    (a checkpoint serving several tasks), or an ``(S, E)`` tensor already in task order. CheckpointError
    when there are none for ``task`` or they do not fit its vocabulary.
    """
    if source is None:
        raise CheckpointError(f"no skill embeddings for task {task.name!r}: pass skill_embeddings=")
    if isinstance(source, Tensor):
        if source.ndim != 2 or source.shape[0] != task.num_skills:
            raise CheckpointError(
                f"skill embeddings of shape {tuple(source.shape)} do not fit task {task.name!r} "
                f"({task.num_skills} skills)"
            )
        return source
    if hasattr(source, "for_task"):
        return source.for_task(task)
    if isinstance(source, Mapping):
        if task.name not in source:
            raise CheckpointError(
                f"the checkpoint has no skill embeddings for task {task.name!r}; it has {sorted(source)}"
            )
        return skill_embeddings_for(source[task.name], task)
    raise CheckpointError(f"unsupported skill embeddings {type(source).__name__} for task {task.name!r}")


@dataclass(frozen=True)
class ResolvedModel:
    model: nn.Module
    skill_embeddings: Any
    checkpoint: str | None
    metadata: dict[str, Any]


def resolve_model(source: Any, skill_embeddings: Any = None, clip_models: bool = False) -> ResolvedModel:
    """A model and its skill embeddings from a checkpoint directory, a loaded checkpoint or a module.

    ``clip_models``: also accept the ReWiND baseline (a clip model, not a per-tick window model).
    CheckpointError for a checkpoint that does not load or a source that is not a per-tick window model.
    """
    if isinstance(source, ResolvedModel):
        if skill_embeddings is None:
            return source
        return ResolvedModel(source.model, skill_embeddings, source.checkpoint, source.metadata)
    checkpoint: str | None = None
    if isinstance(source, (str, os.PathLike)):
        from .checkpoint import load_checkpoint

        checkpoint = str(source)
        source = load_checkpoint(source)
    if isinstance(source, nn.Module):
        model, metadata, embeddings = source, {}, skill_embeddings
    else:
        model = getattr(source, "model", None)
        if not isinstance(model, nn.Module):
            raise CheckpointError(f"cannot evaluate a {type(source).__name__}: expected a checkpoint directory, "
                                  "a loaded checkpoint (.model) or a model")
        metadata = dict(getattr(source, "metadata", None) or {})
        embeddings = skill_embeddings if skill_embeddings is not None else getattr(source, "skill_embeddings", None)
        if checkpoint is None and getattr(source, "path", None) is not None:
            checkpoint = str(source.path)
    missing = [name for name in ("encode_rgb", "encode_tactile", "fuse") if not callable(getattr(model, name, None))]
    if missing and not (clip_models and is_rewind(model)):
        raise CheckpointError(
            f"{checkpoint or type(model).__name__}: a {type(model).__name__} is not a per-tick window model "
            f"(no {', '.join(missing)}); score its predictions with report_from_predictions()"
        )
    return ResolvedModel(model, embeddings, checkpoint, metadata)


def is_rewind(model: Any) -> bool:
    from .rewind import ReWiNDModel

    return isinstance(model, ReWiNDModel)

