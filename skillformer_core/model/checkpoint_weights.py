"""The tensors of a checkpoint: their digest, weights stored by reference, and the fit to a model.

A frozen encoder whose weights are exactly those an installed package ships is written as a reference
(:func:`split_packaged_weights`) and read back from the package, checked against the recorded
:func:`tensor_digest` (:func:`restore_packaged_weights`). :func:`check_state_fits` refuses a state dict
that is not exactly the one a model expects, naming the missing, unexpected and misshapen tensors.
"""

from __future__ import annotations

import hashlib
from pathlib import Path
from typing import Any, Mapping, Sequence

import torch
from torch import Tensor, nn

from ..errors import CheckpointError, ConfigError
from .checkpoint_document import CONFIG_FILE
from .encoders import FrameEncoder, PackagedWeights

__all__ = ["tensor_digest", "split_packaged_weights", "restore_packaged_weights", "check_state_fits"]


def tensor_digest(tensors: Mapping[str, Tensor]) -> str:
    """SHA-256 over the names, dtypes, shapes and bytes of ``tensors`` (order-independent)."""
    digest = hashlib.sha256()
    for key in sorted(tensors):
        t = tensors[key].detach().cpu().contiguous()
        digest.update(f"{key}|{t.dtype}|{tuple(t.shape)}\n".encode())
        digest.update(t.reshape(-1).view(torch.uint8).numpy().tobytes())
    return digest.hexdigest()


_FLOAT_DTYPES = {"float32": torch.float32, "bfloat16": torch.bfloat16, "float16": torch.float16,
                 "float64": torch.float64}


def _packaged_encoders(model: nn.Module) -> dict[str, PackagedWeights]:
    """``{module name: PackagedWeights}`` of the model's frozen encoders whose weights a package ships."""
    out: dict[str, PackagedWeights] = {}
    for name, module in model.named_modules():
        if isinstance(module, FrameEncoder) and module.config.freeze:
            packaged = module.packaged_weights()
            if packaged is not None:
                out[name] = packaged
    return out


def _as_dtype(weights: Mapping[str, Tensor], dtype: torch.dtype) -> dict[str, Tensor]:
    return {k: (v.to(dtype) if v.is_floating_point() else v) for k, v in weights.items()}


def split_packaged_weights(model: nn.Module, state: dict[str, Tensor]) -> dict[str, dict[str, Any]]:
    """Remove from ``state`` the tensors of each frozen encoder that are exactly its package's weights
    (in the model's precision) and return the references that replace them."""
    references: dict[str, dict[str, Any]] = {}
    for name, packaged in _packaged_encoders(model).items():
        try:
            shipped = packaged.load()
        except (ConfigError, CheckpointError):
            continue  # the package is not installed here: keep the weights inline
        keys = {f"{name}.{k}": v for k, v in shipped.items()}
        own = {k: state[k] for k in keys if k in state}
        float_dtypes = {v.dtype for v in own.values() if v.is_floating_point()}
        if len(own) != len(keys) or len(float_dtypes) != 1:
            continue
        dtype = next(iter(float_dtypes))
        expected = _as_dtype(keys, dtype)
        if not all(own[k].shape == expected[k].shape and torch.equal(own[k], expected[k]) for k in keys):
            continue  # changed since it was loaded (not frozen from the start): store it inline
        dtype_name = next(n for n, d in _FLOAT_DTYPES.items() if d == dtype)
        references[name] = {"source": packaged.source, "float_dtype": dtype_name, "tensors": len(own),
                            "sha256": tensor_digest(own)}
        for k in keys:
            del state[k]
    return references


def restore_packaged_weights(model: nn.Module, references: Any, state: dict[str, Tensor], path: Path) -> None:
    """Add to ``state`` the weights ``references`` (config.json's ``packaged_weights``) point to,
    after checking each against its recorded SHA-256; CheckpointError if a reference is malformed, its
    package cannot be read or its weights differ."""
    if not isinstance(references, dict):
        raise CheckpointError(f"{path / CONFIG_FILE}: field 'packaged_weights' must be an object")
    available = _packaged_encoders(model)
    for name, ref in references.items():
        if not (isinstance(ref, dict) and isinstance(ref.get("source"), str) and isinstance(ref.get("sha256"), str)
                and ref.get("float_dtype") in _FLOAT_DTYPES):
            raise CheckpointError(f"{path / CONFIG_FILE}: packaged_weights[{name!r}] needs 'source', 'sha256' and "
                                  f"'float_dtype' (one of {sorted(_FLOAT_DTYPES)})")
        if name not in available:
            raise CheckpointError(
                f"{path}: config.json stores the weights of {name!r} by reference to {ref['source']}, but the model "
                "its config describes has no frozen packaged encoder there"
            )
        try:
            shipped = available[name].load()
        except (ConfigError, CheckpointError) as exc:
            raise CheckpointError(
                f"{path}: the weights of {name!r} are stored by reference to the package {ref['source']} "
                f"(pip install {ref['source']}), which could not be read: {exc}"
            ) from exc
        weights = _as_dtype({f"{name}.{k}": v for k, v in shipped.items()}, _FLOAT_DTYPES[ref["float_dtype"]])
        if tensor_digest(weights) != ref["sha256"]:
            raise CheckpointError(
                f"{path}: the weights of {name!r} are stored by reference to {ref['source']}, but the installed "
                f"package ({available[name].source}) ships different weights (SHA-256 differs); "
                f"install {ref['source']}"
            )
        both = sorted(set(weights) & set(state))
        if both:
            raise CheckpointError(f"{path}: tensors both stored and referenced: {_describe(both)}")
        state.update(weights)


def _describe(names: Sequence[str], limit: int = 12) -> str:
    """All names when few; otherwise per top-level module with counts (``tactile_encoder.* (24)``)."""
    names = sorted(names)
    if len(names) <= limit:
        return ", ".join(names)
    groups: dict[str, int] = {}
    for name in names:
        head = name.split(".", 1)[0] if "." in name.split(" ", 1)[0] else name
        groups[head] = groups.get(head, 0) + 1
    return f"{len(names)} in all: " + ", ".join(
        f"{head}.* ({count})" if count > 1 or head not in names else head for head, count in groups.items()
    )


def check_state_fits(model: nn.Module, state: Mapping[str, Tensor], path: Path) -> None:
    """CheckpointError for ``path`` unless ``state`` holds exactly the tensors of ``model``'s state dict,
    each of the model's shape."""
    own = model.state_dict()
    missing = [k for k in own if k not in state]
    unexpected = [k for k in state if k not in own]
    mismatched = [f"{k} {tuple(state[k].shape)} vs model {tuple(own[k].shape)}"
                  for k in own if k in state and state[k].shape != own[k].shape]
    if missing or unexpected or mismatched:
        parts = []
        if missing:
            parts.append(f"missing tensors: {_describe(missing)}")
        if unexpected:
            parts.append(f"unexpected tensors: {_describe(unexpected)}")
        if mismatched:
            parts.append(f"shape mismatches: {_describe(mismatched)}")
        raise CheckpointError(f"{path}: weights do not match the stored config: " + "; ".join(parts))
