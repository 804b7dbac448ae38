"""Loading a checkpoint: a directory back into a CPU model in eval mode, with everything checked.

:func:`load_checkpoint` reads the validated ``config.json`` (:mod:`.checkpoint_document`), checks the
weight files' sizes and SHA-256, compares the stored config with an expected one
(:func:`config_differences`), builds the model, restores weights stored by reference, refuses weights
that do not fit, and returns a :class:`LoadedCheckpoint` with the task vocabularies' embeddings.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping, Sequence

from torch import Tensor, nn

from ..errors import CheckpointError, ConfigError
from ..tasks import TaskSpec
from .checkpoint_document import CONFIG_FILE, EMBEDDINGS_FILE, WEIGHTS_FILE, read_checkpoint_config
from .checkpoint_weights import check_state_fits, restore_packaged_weights
from .config import ModelConfig
from .shipped_weights import file_sha256
from .text import SkillEmbeddings

__all__ = ["LoadedCheckpoint", "load_checkpoint", "config_differences"]

# Encoder fields that describe where pretrained weights were found, not the network: they may differ
# between the training machine and the robot.
_LOCATION_FIELDS = ("weights_dir",)


@dataclass
class LoadedCheckpoint:
    """What :func:`load_checkpoint` returns; the model is on CPU in eval mode."""

    model: nn.Module
    config: Any  # ModelConfig (skillformer / film) or RewindConfig (rewind)
    skill_embeddings: dict[str, SkillEmbeddings]
    metadata: dict[str, Any]
    model_type: str
    path: Path
    extra: dict[str, Any] = field(default_factory=dict)

    def embeddings_for(self, task: TaskSpec) -> Tensor:
        """``(S, E)`` embeddings in ``task.skill_names`` order; CheckpointError if the task or vocabulary differs."""
        if task.name not in self.skill_embeddings:
            raise CheckpointError(
                f"{self.path}: no skill embeddings for task {task.name!r}; stored: {sorted(self.skill_embeddings)}"
            )
        try:
            return self.skill_embeddings[task.name].for_task(task)
        except CheckpointError as exc:
            raise CheckpointError(f"{self.path}: {exc}") from None


def _flatten(value: Any, prefix: str = "") -> dict[str, Any]:
    if isinstance(value, dict):
        out: dict[str, Any] = {}
        for k, v in value.items():
            out.update(_flatten(v, f"{prefix}{k}."))
        return out or {prefix.rstrip("."): {}}
    return {prefix.rstrip("."): value}


def config_differences(stored: Mapping[str, Any], expected: Mapping[str, Any]) -> list[str]:
    """``"field: stored X, expected Y"`` for each differing field of two config dicts.

    Encoder ``weights_dir`` (a location, not the network) is ignored, and so is ``backbone_config``
    when the expected config leaves it unset (it is filled in when a model is built).
    """
    flat_stored, flat_expected = _flatten(dict(stored)), _flatten(dict(expected))
    diffs = []
    for key in sorted(set(flat_stored) | set(flat_expected)):
        leaf = key.rsplit(".", 1)[-1]
        if leaf in _LOCATION_FIELDS:
            continue
        parts = key.split(".")
        if "backbone_config" in parts:
            head = ".".join(parts[: parts.index("backbone_config") + 1])
            if head in flat_expected and flat_expected[head] is None:
                continue
        a, b = flat_stored.get(key, "<absent>"), flat_expected.get(key, "<absent>")
        if isinstance(a, tuple):
            a = list(a)
        if isinstance(b, tuple):
            b = list(b)
        if a != b:
            diffs.append(f"{key}: stored {a!r}, expected {b!r}")
    return diffs


def _build(model_type: str, config_dict: Mapping[str, Any], source: Path) -> tuple[nn.Module, Any]:
    try:
        if model_type == "rewind":
            from .rewind import ReWiNDModel, RewindConfig

            config = RewindConfig.from_dict(config_dict)
            return ReWiNDModel(config, load_pretrained=False), config
        from .skillformer import build_model

        config = ModelConfig.from_dict(config_dict)
        want = "film" if config.fusion == "film" else "skillformer"
        if want != model_type:
            raise CheckpointError(f"{source}: model_type {model_type!r} but model_config.fusion={config.fusion!r}")
        return build_model(config, load_pretrained=False), config
    except ConfigError as exc:
        raise CheckpointError(f"{source}: stored model_config is invalid: {exc}") from exc


def load_checkpoint(
    path: str | Path,
    expected_config: Any | None = None,
    expected_vocabularies: Mapping[str, Sequence[str]] | None = None,
    verify_hashes: bool = True,
) -> LoadedCheckpoint:
    """Load a checkpoint directory into a CPU model in eval mode.

    ``expected_config`` (a ModelConfig / RewindConfig or its dict): refuse a checkpoint whose config
    differs (listing the fields). ``expected_vocabularies`` ``{task: skill names}``: refuse unless each
    task's stored vocabulary is exactly that (same skills, same order). ``verify_hashes``: compare the
    files' SHA-256 with config.json (detects corruption that safetensors' header check cannot).
    Every refusal (a missing, corrupted or mismatched file, config or vocabulary) is a CheckpointError.
    """
    from safetensors import SafetensorError
    from safetensors.torch import load_file

    path = Path(path)
    document = read_checkpoint_config(path)
    source = path / CONFIG_FILE

    for name in (WEIGHTS_FILE, EMBEDDINGS_FILE):
        file_path = path / name
        if not file_path.is_file():
            raise CheckpointError(f"{path}: missing {name}")
        info = document["files"].get(name)
        if not isinstance(info, dict) or "sha256" not in info:
            raise CheckpointError(f"{source}: no hash recorded for {name}")
        if file_path.stat().st_size != info.get("bytes"):
            raise CheckpointError(
                f"{file_path} is corrupted: {file_path.stat().st_size} bytes, config.json records {info.get('bytes')}"
            )
        if verify_hashes and file_sha256(file_path) != info["sha256"]:
            raise CheckpointError(f"{file_path} is corrupted: SHA-256 differs from the one in config.json")

    if expected_config is not None:
        expected = expected_config.to_dict() if hasattr(expected_config, "to_dict") else dict(expected_config)
        diffs = config_differences(document["model_config"], expected)
        if diffs:
            raise CheckpointError(f"{path}: config differs from the expected one: " + "; ".join(diffs))

    model, config = _build(document["model_type"], document["model_config"], source)
    try:
        state = load_file(str(path / WEIGHTS_FILE))
        emb_tensors = load_file(str(path / EMBEDDINGS_FILE))
    except (SafetensorError, OSError, ValueError) as exc:
        raise CheckpointError(f"{path}: could not read the weights: {exc}") from exc
    if "packaged_weights" in document:
        restore_packaged_weights(model, document["packaged_weights"], state, path)

    check_state_fits(model, state, path)
    # Keep the stored precision (a bf16 checkpoint loads as a bf16 model) so the round trip is exact.
    float_dtypes = {v.dtype for v in state.values() if v.is_floating_point()}
    if len(float_dtypes) == 1:
        model.to(next(iter(float_dtypes)))
    model.load_state_dict(state, strict=True)
    model.eval()

    vocabularies = document["skill_vocabularies"]
    embeddings: dict[str, SkillEmbeddings] = {}
    if set(vocabularies) != set(emb_tensors):
        raise CheckpointError(
            f"{path}: skill vocabularies {sorted(vocabularies)} do not match the stored embeddings {sorted(emb_tensors)}"
        )
    for task, names in vocabularies.items():
        if not isinstance(names, list) or not all(isinstance(n, str) for n in names):
            raise CheckpointError(f"{source}: skill_vocabularies[{task!r}] must be a list of names")
        try:
            embeddings[task] = SkillEmbeddings(task, tuple(names), emb_tensors[task])
        except Exception as exc:  # noqa: BLE001 - ModelError from the shape check
            raise CheckpointError(f"{path}: skill embeddings of task {task!r}: {exc}") from exc
    if expected_vocabularies is not None:
        for task, names in expected_vocabularies.items():
            if task not in embeddings:
                raise CheckpointError(f"{path}: no skill vocabulary for task {task!r}; stored: {sorted(embeddings)}")
            stored = list(embeddings[task].skill_names)
            if stored != list(names):
                missing_names = [n for n in names if n not in stored]
                extra = [n for n in stored if n not in names]
                detail = f"missing {missing_names}, extra {extra}" if missing_names or extra else "different order"
                raise CheckpointError(
                    f"{path}: task {task!r} vocabulary {stored} differs from the requested {list(names)} ({detail})"
                )

    return LoadedCheckpoint(
        model=model,
        config=getattr(model, "config", config),
        skill_embeddings=embeddings,
        metadata=dict(document["metadata"]),
        model_type=document["model_type"],
        path=path,
        extra={"skillformer_version": document.get("skillformer_version")},
    )
