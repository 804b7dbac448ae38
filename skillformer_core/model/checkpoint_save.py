"""Writing a checkpoint: a model, its task vocabularies' embeddings and metadata, to a directory.

:func:`save_checkpoint` writes the weights and embeddings as safetensors, records their SHA-256 and size
in ``config.json`` together with the model's full config, and publishes the directory atomically
(a temporary sibling, renamed into place). Frozen encoder weights that a package ships are written
as references (:mod:`.checkpoint_weights`).
"""

from __future__ import annotations

import json
import os
import shutil
import uuid
from pathlib import Path
from typing import Any, Iterable, Mapping

import torch
from torch import Tensor, nn

from .. import __version__
from ..errors import CheckpointError
from ..fsutil import fsync_file, replace_directory
from .checkpoint_document import CHECKPOINT_FORMAT, CHECKPOINT_VERSION, CONFIG_FILE, EMBEDDINGS_FILE, WEIGHTS_FILE
from .checkpoint_weights import split_packaged_weights
from .shipped_weights import file_sha256
from .text import SkillEmbeddings

__all__ = ["model_type_of", "save_checkpoint"]


def model_type_of(model: nn.Module) -> str:
    """"skillformer", "film" or "rewind" for a model of this package; CheckpointError for any other model."""
    from .film import FiLMBaseline
    from .rewind import ReWiNDModel
    from .skillformer import SkillFormer

    if isinstance(model, SkillFormer):
        return "skillformer"
    if isinstance(model, FiLMBaseline):
        return "film"
    if isinstance(model, ReWiNDModel):
        return "rewind"
    raise CheckpointError(f"cannot checkpoint a {type(model).__name__}: not a SkillFormer, FiLMBaseline or ReWiNDModel")


def _normalize_embeddings(
    skill_embeddings: Mapping[str, Any] | Iterable[SkillEmbeddings] | None,
) -> dict[str, SkillEmbeddings]:
    """Accept ``{task: SkillEmbeddings}``, ``{task: {skill: (E,) tensor}}`` (insertion order = vocabulary
    order) or an iterable of SkillEmbeddings."""
    if skill_embeddings is None:
        return {}
    out: dict[str, SkillEmbeddings] = {}
    items: Iterable[tuple[str, Any]]
    if isinstance(skill_embeddings, Mapping):
        items = skill_embeddings.items()
    else:
        items = ((e.task, e) for e in skill_embeddings)
    for task, value in items:
        if isinstance(value, SkillEmbeddings):
            if value.task != task:
                raise CheckpointError(f"skill embeddings keyed {task!r} belong to task {value.task!r}")
            out[task] = value
        elif isinstance(value, Mapping):
            names = list(value)
            rows = [value[n] for n in names]
            if not rows or not all(isinstance(r, Tensor) and r.ndim == 1 for r in rows):
                raise CheckpointError(f"task {task!r}: skill embeddings must map skill names to (E,) tensors")
            sizes = {n: int(r.shape[0]) for n, r in zip(names, rows)}
            if len(set(sizes.values())) > 1:
                raise CheckpointError(f"task {task!r}: skill embeddings must all have one size E, got {sizes}")
            out[task] = SkillEmbeddings(task, tuple(names), torch.stack(rows))
        else:
            raise CheckpointError(f"task {task!r}: unsupported skill embedding value {type(value).__name__}")
    return out


def save_checkpoint(
    path: str | Path,
    model: nn.Module,
    skill_embeddings: Mapping[str, Any] | Iterable[SkillEmbeddings] | None = None,
    metadata: Mapping[str, Any] | None = None,
    overwrite: bool = True,
) -> Path:
    """Write ``model`` (its resolved config and state dict), the task vocabularies' embeddings and
    JSON ``metadata`` (task names, training info, ...) to the directory ``path``, atomically.

    An existing checkpoint at ``path`` is replaced only when ``overwrite``; otherwise CheckpointError.
    """
    from safetensors.torch import save_file

    path = Path(path)
    model_type = model_type_of(model)
    config = getattr(model, "config")
    embeddings = _normalize_embeddings(skill_embeddings)
    text_dim = int(config.text_dim)
    for task, emb in embeddings.items():
        if emb.dim != text_dim:
            raise CheckpointError(f"task {task!r}: embeddings are {emb.dim}-d but the model expects text_dim={text_dim}")
    try:
        meta_json = json.loads(json.dumps(dict(metadata or {})))
    except (TypeError, ValueError) as exc:
        raise CheckpointError(f"checkpoint metadata must be JSON-serialisable: {exc}") from exc
    if path.exists() and not overwrite:
        raise CheckpointError(f"{path} already exists (pass overwrite=True to replace it)")

    state = {k: v.detach().cpu().contiguous() for k, v in model.state_dict().items()}
    packaged = split_packaged_weights(model, state)
    # safetensors refuses tensors sharing storage; this package's models have no tied weights.
    tmp = path.parent / f".{path.name}.tmp-{os.getpid()}-{uuid.uuid4().hex[:8]}"
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp.mkdir()
    try:
        save_file(state, str(tmp / WEIGHTS_FILE), metadata={"format": CHECKPOINT_FORMAT})
        emb_tensors = {task: e.embeddings.detach().cpu().float().contiguous() for task, e in embeddings.items()}
        save_file(emb_tensors, str(tmp / EMBEDDINGS_FILE), metadata={"format": CHECKPOINT_FORMAT})
        files = {}
        for name in (WEIGHTS_FILE, EMBEDDINGS_FILE):
            fsync_file(tmp / name)
            files[name] = {"sha256": file_sha256(tmp / name), "bytes": (tmp / name).stat().st_size}
        document = {
            "format": CHECKPOINT_FORMAT,
            "version": CHECKPOINT_VERSION,
            "model_type": model_type,
            "model_config": config.to_dict(),
            "skill_vocabularies": {task: list(e.skill_names) for task, e in embeddings.items()},
            "metadata": meta_json,
            "files": files,
            "skillformer_version": __version__,
        }
        if packaged:
            document["packaged_weights"] = packaged
        (tmp / CONFIG_FILE).write_text(json.dumps(document, indent=2, sort_keys=False) + "\n")
        fsync_file(tmp / CONFIG_FILE)
        replace_directory(tmp, path)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return path
