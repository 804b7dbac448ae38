"""The ``config.json`` document of a checkpoint: its format constants, its checks, and older versions.

:func:`read_checkpoint_config` reads and validates the document (format, version, model type, sections,
every config field present) without touching the weights. A version-1 document is brought up to
version 2 where the missing values are certain (:func:`migrate_v1_document`) and refused with a message
that says what to do otherwise; :func:`migrate_checkpoint` rewrites such a file for good.
"""

from __future__ import annotations

import json
import os
import uuid
from pathlib import Path
from typing import Any, Mapping

from ..errors import CheckpointError
from ..formats import check_header
from ..fsutil import fsync_file
from .config import ModelConfig

__all__ = [
    "CHECKPOINT_FORMAT",
    "CHECKPOINT_VERSION",
    "CONFIG_FILE",
    "WEIGHTS_FILE",
    "EMBEDDINGS_FILE",
    "read_checkpoint_config",
    "incomplete_config_fields",
    "migrate_v1_document",
    "migrate_checkpoint",
]

CHECKPOINT_FORMAT = "skillformer.checkpoint"
CHECKPOINT_VERSION = 2
#: Version 1 stored encoder configs without ``background_subtraction`` (the model was then run on raw
#: frames, silently). Version 2 stores every field of every config and loading requires all of them.
#: A version-1 checkpoint is migrated on load where the missing value is certain (see
#: :func:`migrate_v1_document`) and refused otherwise; :func:`migrate_checkpoint` rewrites one for good.
#: Model fields added while version 1 was current, with the behaviour of the code before them (certain).
_V1_MODEL_FIELDS_ADDED = {"output_activation": "tanh"}
#: Encoder fields added while version 2 was current, with the value every checkpoint written before them
#: had. Certain, and harmless either way: they name the weights training *started* from, while a
#: checkpoint always holds the weights it runs with, so they never change what a stored model computes.
_V2_ENCODER_FIELDS_ADDED = {"init_weights": None, "init_weights_sha256": None}
#: ModelConfig fields added while version 2 was current, with the behaviour of the code before them
#: (certain: no earlier model had a memory gate, event tags or any attention but the full one, and its weights
#: hold no parameter of the first two).
_V2_MODEL_FIELDS_ADDED = {"memory_gate": False, "memory_event_tags": False, "context_attention": "full"}
CONFIG_FILE = "config.json"
WEIGHTS_FILE = "model.safetensors"
EMBEDDINGS_FILE = "skill_embeddings.safetensors"
_MODEL_TYPES = ("skillformer", "film", "rewind")


def _read_document(path: Path) -> dict[str, Any]:
    """``config.json`` of a checkpoint directory, its envelope checked (format, version, model type, sections)."""
    config_path = path / CONFIG_FILE
    if not config_path.is_file():
        raise CheckpointError(f"{path} is not a checkpoint: no {CONFIG_FILE}")
    try:
        document = json.loads(config_path.read_text())
    except (OSError, UnicodeDecodeError, ValueError) as exc:
        raise CheckpointError(f"Could not read {config_path}: {exc}") from exc
    check_header(document, CHECKPOINT_FORMAT, (1, CHECKPOINT_VERSION), str(config_path), CheckpointError)
    if document.get("model_type") not in _MODEL_TYPES:
        raise CheckpointError(f"{config_path}: model_type {document.get('model_type')!r} is not one of {_MODEL_TYPES}")
    for key, kind in (("model_config", dict), ("skill_vocabularies", dict), ("metadata", dict), ("files", dict)):
        if not isinstance(document.get(key), kind):
            raise CheckpointError(f"{config_path}: field {key!r} missing or not an object")
    return document


def read_checkpoint_config(path: str | Path) -> dict[str, Any]:
    """The validated ``config.json`` document of a checkpoint directory (no weights are read).

    A version-1 document comes back migrated to version 2 where that is certain, else CheckpointError;
    a missing, unreadable or incomplete document is a CheckpointError too.
    """
    path = Path(path)
    config_path = path / CONFIG_FILE
    document = _read_document(path)
    if document["version"] == 1:
        document = migrate_v1_document(document, config_path)
    _complete_added_fields(document)
    missing = incomplete_config_fields(document["model_type"], document["model_config"])
    if missing:
        raise CheckpointError(
            f"{config_path}: model_config lacks {', '.join(missing)}; a checkpoint must store every config field "
            "(a default filled in here could run the model differently from how it was trained)"
        )
    return document


def _complete_added_fields(document: dict[str, Any]) -> None:
    """Fill in :data:`_V2_ENCODER_FIELDS_ADDED` where an encoder config (of the model, and of the training
    config copy in the metadata) predates them, and :data:`_V2_MODEL_FIELDS_ADDED` where a SkillFormer or
    FiLM model config does."""
    names = ("image_encoder", "rgb_encoder", "tactile_encoder")
    configs = [document.get("model_config")]
    metadata = document.get("metadata")
    train_config = metadata.get("train_config") if isinstance(metadata, dict) else None
    if isinstance(train_config, dict):
        configs.append(train_config.get("model"))
    for config_dict in configs:
        if not isinstance(config_dict, dict):
            continue
        if document.get("model_type") in ("skillformer", "film"):
            for field_name, before in _V2_MODEL_FIELDS_ADDED.items():
                config_dict.setdefault(field_name, before)
        for name in names:
            encoder = config_dict.get(name)
            if isinstance(encoder, dict):
                for field_name, before in _V2_ENCODER_FIELDS_ADDED.items():
                    encoder.setdefault(field_name, before)


def _config_classes(model_type: str) -> tuple[type, dict[str, type]]:
    """The config dataclass of ``model_type`` and its nested config fields -> their dataclasses."""
    from .config import EncoderConfig, TextConfig

    if model_type == "rewind":
        from .rewind import RewindConfig

        return RewindConfig, {"image_encoder": EncoderConfig, "text": TextConfig}
    return ModelConfig, {"rgb_encoder": EncoderConfig, "tactile_encoder": EncoderConfig, "text": TextConfig}


def incomplete_config_fields(model_type: str, config_dict: Mapping[str, Any]) -> list[str]:
    """Dotted names of the config fields a stored ``model_config`` does not hold (empty when complete)."""
    from .config import missing_fields

    cls, nested = _config_classes(model_type)
    out = list(missing_fields(cls, config_dict))
    for name, sub in nested.items():
        if isinstance(config_dict.get(name), Mapping):
            out += [f"{name}.{f}" for f in missing_fields(sub, config_dict[name])]
    return sorted(out)


def _encoder_uses_background(model_type: str, config_dict: Mapping[str, Any], name: str) -> bool | None:
    """What a version-1 encoder's missing ``background_subtraction`` must have been, or None if unknowable.

    Only a conv tactile encoder that the model uses could have been trained with it (the config refuses
    it for every other encoder), so everything else is certainly False.
    """
    encoder = config_dict.get(name)
    if not isinstance(encoder, Mapping) or "background_subtraction" in encoder:
        return None if not isinstance(encoder, Mapping) else bool(encoder["background_subtraction"])
    if model_type == "rewind" or name != "tactile_encoder" or encoder.get("kind") != "conv":
        return False
    if config_dict.get("use_tactile") is False:
        return False
    return None


def migrate_v1_document(document: Mapping[str, Any], source: Path | str,
                        background_subtraction: bool | None = None) -> dict[str, Any]:
    """A version-1 ``config.json`` document as version 2, or CheckpointError where a missing field is unknowable.

    Version 1 left ``background_subtraction`` out of every encoder config, and its early checkpoints
    predate ``output_activation`` (then always tanh, which is filled in). For encoders that cannot use it
    the value is False; for the conv tactile encoder of a model that uses touch it is unknowable, so it
    must be given (``background_subtraction``, from the training config the model was trained with).
    The training config copy in ``metadata.train_config`` is completed the same way.
    """
    doc = json.loads(json.dumps(dict(document)))
    model_type = doc["model_type"]
    names = ("image_encoder",) if model_type == "rewind" else ("rgb_encoder", "tactile_encoder")

    def complete(config_dict: dict[str, Any]) -> None:
        for name in names:
            encoder = config_dict.get(name)
            if not isinstance(encoder, dict) or "background_subtraction" in encoder:
                continue
            value = _encoder_uses_background(model_type, config_dict, name)
            if value is None:
                value = background_subtraction
            if value is None:
                raise CheckpointError(
                    f"{source}: a version-1 checkpoint, written before {name}.background_subtraction was saved; "
                    "whether the model was trained on background-subtracted tactile frames is not recorded, and "
                    "running it the other way gives wrong progress silently. Rewrite it with the value its "
                    "training config had: skillformer-bag migrate-checkpoint "
                    f"{Path(source).parent} --background-subtraction true|false"
                )
            encoder["background_subtraction"] = bool(value)

    def complete_model(config_dict: dict[str, Any]) -> None:
        if model_type != "rewind":
            for name, before in _V1_MODEL_FIELDS_ADDED.items():
                config_dict.setdefault(name, before)
        complete(config_dict)

    complete_model(doc["model_config"])
    train_model = doc.get("metadata", {}).get("train_config", {}).get("model")
    if isinstance(train_model, dict):
        complete_model(train_model)
    doc["version"] = CHECKPOINT_VERSION
    return doc


def migrate_checkpoint(path: str | Path, background_subtraction: bool | None = None) -> bool:
    """Rewrite a version-1 checkpoint's config.json as version 2 in place (atomically); False if already 2.

    The weights are not touched (their hashes stay valid). CheckpointError, before anything is written,
    if the document is invalid or a missing field is unknowable (see :func:`migrate_v1_document`).
    """
    path = Path(path)
    config_path = path / CONFIG_FILE
    raw = _read_document(path)
    if raw["version"] == CHECKPOINT_VERSION:
        read_checkpoint_config(path)  # complete, or CheckpointError
        return False
    document = migrate_v1_document(raw, config_path, background_subtraction)
    _complete_added_fields(document)
    missing = incomplete_config_fields(document["model_type"], document["model_config"])
    if missing:  # checked before anything is written
        raise CheckpointError(f"{config_path}: cannot migrate: model_config lacks {', '.join(missing)}")
    tmp = config_path.with_name(f".{CONFIG_FILE}.tmp-{os.getpid()}-{uuid.uuid4().hex[:8]}")
    try:
        tmp.write_text(json.dumps(document, indent=2, sort_keys=False) + "\n")
        fsync_file(tmp)
        os.replace(tmp, config_path)
    finally:
        tmp.unlink(missing_ok=True)
    read_checkpoint_config(path)
    return True
