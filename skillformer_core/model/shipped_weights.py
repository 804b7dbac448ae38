"""Encoder weights that ship inside this repository (``skillformer_core/model/weights/*.safetensors``).

A config names shipped weights by file name and SHA-256 (``EncoderConfig.init_weights`` and
``init_weights_sha256``); :func:`load_shipped_weights` reads the file and refuses it, with a message that
says what to do, when it is missing, when its SHA-256 (of the file's bytes) is not the one the config
names, or when the architecture recorded in the file is not the config's. A shipped file is never
rewritten: new weights get a new name (``..._v2``), so a config or checkpoint that names a file keeps
meaning the same weights.

The file is a plain safetensors state dict of the encoder (keys as in its ``state_dict()``) whose
metadata holds ``architecture`` (JSON of the encoder fields that fix the tensor shapes) and a free-form
``provenance`` (how the weights were made: corpus, steps, command).
"""

from __future__ import annotations

import hashlib
import json
import re
from pathlib import Path
from typing import Any, Mapping

import torch
from torch import Tensor

from ..errors import CheckpointError, ConfigError

__all__ = [
    "SHIPPED_WEIGHTS_DIR",
    "WEIGHTS_NAME",
    "SHA256_HEX",
    "shipped_weights_path",
    "file_sha256",
    "conv_architecture",
    "read_shipped_metadata",
    "load_shipped_weights",
    "write_shipped_weights",
]

#: Where the shipped weight files live (inside the package, so an installed package has them too).
SHIPPED_WEIGHTS_DIR = Path(__file__).resolve().parent / "weights"
#: A shipped weights name: a file name without its ``.safetensors`` suffix.
WEIGHTS_NAME = re.compile(r"^[a-z0-9][a-z0-9_.-]{0,99}$")
SHA256_HEX = re.compile(r"^[0-9a-f]{64}$")


def shipped_weights_path(name: str, directory: Path | None = None) -> Path:
    if not isinstance(name, str) or not WEIGHTS_NAME.match(name):
        raise ConfigError(f"shipped weights name must match {WEIGHTS_NAME.pattern}, got {name!r}")
    return (SHIPPED_WEIGHTS_DIR if directory is None else Path(directory)) / f"{name}.safetensors"


def file_sha256(path: Path) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def conv_architecture(config: Any) -> dict[str, Any]:
    """The fields of a conv ``EncoderConfig`` that fix its tensors' shapes (and what the weights expect)."""
    return {"kind": config.kind, "image_size": list(config.image_size), "channels": list(config.channels),
            "norm_groups": int(config.norm_groups), "background_subtraction": bool(config.background_subtraction)}


def read_shipped_metadata(path: Path) -> dict[str, Any]:
    from safetensors import safe_open

    with safe_open(str(path), framework="pt") as fh:
        raw = fh.metadata() or {}
    out: dict[str, Any] = {}
    for key, value in raw.items():
        try:
            out[key] = json.loads(value)
        except ValueError:
            out[key] = value
    return out


def load_shipped_weights(name: str, sha256: str, architecture: Mapping[str, Any] | None = None,
                         directory: Path | None = None) -> dict[str, Tensor]:
    """The tensors of shipped weights ``name``, after checking the file's SHA-256 is ``sha256`` and (when
    given) that the file was made for ``architecture`` (:func:`conv_architecture`). CheckpointError if not."""
    from safetensors import SafetensorError
    from safetensors.torch import load_file

    path = shipped_weights_path(name, directory)
    if not path.is_file():
        raise CheckpointError(
            f"shipped encoder weights {name!r} not found at {path}: this checkout does not have them "
            f"(known here: {sorted(p.stem for p in path.parent.glob('*.safetensors'))})"
        )
    actual = file_sha256(path)
    if actual != sha256:
        raise CheckpointError(
            f"shipped encoder weights {path}: SHA-256 is {actual}, the config names {sha256}; these are not "
            "the weights the config was made with (a shipped file is never rewritten: use the name and "
            "SHA-256 the file's docs give, or the checkpoint's own weights)"
        )
    if architecture is not None:
        stored = read_shipped_metadata(path).get("architecture")
        if stored != dict(architecture):
            raise CheckpointError(f"shipped encoder weights {name!r} were made for {stored}, not for this encoder "
                                  f"({dict(architecture)}): set those fields in the EncoderConfig")
    try:
        return load_file(str(path))
    except (SafetensorError, OSError, ValueError) as exc:
        raise CheckpointError(f"shipped encoder weights {path} could not be read: {exc}") from exc


def write_shipped_weights(state: Mapping[str, Tensor], name: str, architecture: Mapping[str, Any],
                          provenance: Mapping[str, Any], directory: Path | None = None,
                          dtype: torch.dtype = torch.float16) -> tuple[Path, str]:
    """Write ``state`` (stored in ``dtype``) as shipped weights ``name``; returns (path, SHA-256).

    Refuses to replace an existing file with different bytes (shipped weights are immutable)."""
    from safetensors.torch import save as save_bytes

    path = shipped_weights_path(name, directory)
    tensors = {k: (v.detach().to(dtype) if v.is_floating_point() else v.detach()).contiguous().cpu()
               for k, v in state.items()}
    metadata = {"architecture": json.dumps(dict(architecture), sort_keys=True),
                "provenance": json.dumps(dict(provenance), sort_keys=True)}
    blob = save_bytes(tensors, metadata=metadata)
    if path.exists() and path.read_bytes() != blob:
        raise CheckpointError(f"{path} exists with other weights: shipped weights are never rewritten, "
                              "choose a new name")
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_bytes(blob)
    tmp.replace(path)
    return path, hashlib.sha256(blob).hexdigest()
