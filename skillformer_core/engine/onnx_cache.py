"""ONNX graphs of a checkpoint, exported on first use and cached, never run stale.

Layout: ``<root>/<key[:16]>/<graph>.onnx`` plus ``<graph>.onnx.json`` beside it, where ``root`` is
``<checkpoint>/onnx`` (:data:`CACHE_DIRNAME`) or a directory the user gives (for read-only checkpoint
directories; several checkpoints can share it), and ``key`` is :func:`checkpoint_key`: the SHA-256 of
the checkpoint's ``config.json`` and ``model.safetensors``. The JSON records the key, the graph format
version, the exporting torch version and opset, and the ONNX file's size and SHA-256; a graph is used
only when all of them match, so a changed checkpoint (or a truncated, edited or half-copied file) is
exported again, never silently run. Every file is written atomically (:mod:`..fsutil`): the ONNX file
first, its JSON last, so a reader never pairs a new graph with an old record it would trust.

Export is ``torch.onnx.export(..., dynamo=False, opset_version=17)`` of the modules in :mod:`.graphs`.
"""

from __future__ import annotations

import hashlib
import io
import json
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping, Sequence

import torch
from torch import Tensor, nn

from ..errors import EngineError
from ..fsutil import atomic_write_bytes, atomic_write_text

__all__ = [
    "CACHE_DIRNAME",
    "GRAPH_FORMAT",
    "GRAPH_VERSION",
    "OPSET",
    "GraphRecord",
    "OnnxCache",
    "checkpoint_key",
    "model_key",
]

CACHE_DIRNAME = "onnx"
GRAPH_FORMAT = "skillformer.onnx_graph"
#: Bumped whenever the exported modules compute differently: older graphs are then exported again.
GRAPH_VERSION = 1
OPSET = 17
_HASHED_FILES = ("config.json", "model.safetensors")


def _digest_files(paths: Sequence[Path]) -> str:
    digest = hashlib.sha256()
    for path in paths:
        digest.update(f"{path.name}\0{path.stat().st_size}\0".encode())
        with open(path, "rb") as fh:
            for block in iter(lambda: fh.read(1 << 20), b""):
                digest.update(block)
    return digest.hexdigest()


def checkpoint_key(checkpoint_dir: str | Path) -> str:
    """SHA-256 of a checkpoint's ``config.json`` and ``model.safetensors`` (names, sizes and bytes)."""
    directory = Path(checkpoint_dir)
    paths = [directory / name for name in _HASHED_FILES]
    try:
        return _digest_files(paths)
    except OSError as exc:
        raise EngineError(f"Could not hash checkpoint {directory} for its ONNX cache: {exc}") from exc


def model_key(model: nn.Module) -> str:
    """SHA-256 of an in-memory model's config and every tensor of its state dict (no checkpoint files)."""
    digest = hashlib.sha256()
    config = getattr(model, "config", None)
    digest.update(json.dumps(config.to_dict() if hasattr(config, "to_dict") else repr(config),
                             sort_keys=True, default=str).encode())
    for name, tensor in sorted(model.state_dict().items()):
        value = tensor.detach().to("cpu").contiguous()
        digest.update(f"{name}\0{value.dtype}\0{tuple(value.shape)}\0".encode())
        digest.update(value.view(torch.uint8).numpy().tobytes() if value.numel() else b"")
    return digest.hexdigest()


def _sha256_bytes(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


@dataclass(frozen=True)
class GraphRecord:
    """One cached graph: its file and how it came to be (``exported``: now, ``reason``: why not reused)."""

    name: str
    path: Path
    exported: bool
    reason: str = ""


class OnnxCache:
    """The graphs of one model (``key``) under ``root/<key[:16]>``; ``what`` names the model in messages
    and ``option`` the setting that moves the cache (for the read-only error)."""

    def __init__(self, root: str | Path, key: str, what: str, option: str = "onnx_cache_dir") -> None:
        self.root = Path(root)
        self.key = key
        self.what = what
        self.option = option
        self.directory = self.root / key[:16]

    def onnx_path(self, name: str) -> Path:
        return self.directory / f"{name}.onnx"

    def record_path(self, name: str) -> Path:
        return self.directory / f"{name}.onnx.json"

    def _expected_record(self) -> dict[str, Any]:
        return {"format": GRAPH_FORMAT, "version": GRAPH_VERSION, "key": self.key, "opset": OPSET,
                "torch": torch.__version__}

    def stale_reason(self, name: str) -> str:
        """Why the cached graph ``name`` cannot be used ("" when it can)."""
        onnx_path, record_path = self.onnx_path(name), self.record_path(name)
        if not onnx_path.is_file() or not record_path.is_file():
            return "not exported yet"
        try:
            record = json.loads(record_path.read_text())
        except (OSError, ValueError) as exc:
            return f"unreadable record {record_path.name} ({exc})"
        if not isinstance(record, dict):
            return f"malformed record {record_path.name}"
        for field, value in self._expected_record().items():
            if record.get(field) != value:
                return (f"exported for {field} {record.get(field)!r}, not {value!r}"
                        if field != "key" else "exported from another checkpoint (its hash differs)")
        try:
            data = onnx_path.read_bytes()
        except OSError as exc:
            return f"unreadable {onnx_path.name} ({exc})"
        if len(data) != record.get("bytes") or _sha256_bytes(data) != record.get("sha256"):
            return f"{onnx_path.name} is corrupted (size or SHA-256 differs from its record)"
        return ""

    def export(self, name: str, module: nn.Module, example: Sequence[Tensor], input_names: Sequence[str],
               output_names: Sequence[str], dynamic_axes: Mapping[str, Mapping[int, str]] | None = None) -> Path:
        """Export ``module`` on ``example`` inputs to ``name`` (atomically, record last) and return its path."""
        was_training = module.training
        module.eval()
        buffer = io.BytesIO()
        try:
            with torch.no_grad(), warnings.catch_warnings():
                # Shape checks in the model's Python code are constant for the traced shapes.
                warnings.simplefilter("ignore", torch.jit.TracerWarning)
                warnings.filterwarnings("ignore", category=UserWarning)
                warnings.filterwarnings("ignore", category=DeprecationWarning)
                torch.onnx.export(module, tuple(example), buffer, dynamo=False, opset_version=OPSET,
                                  input_names=list(input_names), output_names=list(output_names),
                                  dynamic_axes=dict(dynamic_axes) if dynamic_axes else None)
        except ImportError as exc:
            raise EngineError(f"exporting {self.what} to ONNX needs the onnx package (pinned in requirements.txt): "
                              f"{exc}; or set engine: torch") from exc
        except Exception as exc:  # noqa: BLE001 - the exporter raises many kinds for unsupported models
            raise EngineError(f"Could not export {name} of {self.what} to ONNX: {exc}; set engine: torch to run "
                              "it with torch") from exc
        finally:
            # torch.onnx.export puts the module back in the mode it found it in, and a fresh wrapper
            # module starts in training mode: leave the model in eval mode (dropout off) regardless.
            module.train(was_training)
            module.eval()
        data = buffer.getvalue()
        record = {**self._expected_record(), "graph": name, "bytes": len(data), "sha256": _sha256_bytes(data),
                  "inputs": list(input_names), "outputs": list(output_names)}
        try:
            atomic_write_bytes(self.onnx_path(name), data)
            atomic_write_text(self.record_path(name), json.dumps(record, indent=1) + "\n")
        except OSError as exc:
            raise EngineError(
                f"Could not write the ONNX cache of {self.what} in {self.directory}: {exc}; set {self.option} "
                "to a writable directory (e.g. when the checkpoint directory is read-only), or set engine: torch"
            ) from exc
        return self.onnx_path(name)

    def discard(self, name: str) -> None:
        """Remove the graph ``name`` and its record (a file that passed its record but will not load)."""
        for path in (self.record_path(name), self.onnx_path(name)):
            try:
                path.unlink(missing_ok=True)
            except OSError:
                pass
