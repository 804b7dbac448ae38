"""FeelAnyForce (FAF) tactile encoder: DINOv2 ViT backbone, FAF preprocessing, FAF checkpoint layout.

FAF (Shahidzadeh et al., 2024) fine-tunes a DINOv2 ViT-B/14 (from ``facebookresearch/dinov2``) on
GelSight images to regress contact force; SkillFormer uses its backbone's post-LN CLS token as the
tactile feature. Facts about FAF this module reproduces:

- Input: the sensor frame minus a no-contact *background* frame of the same sensor, plus 127, computed
  in uint8 arithmetic (so values wrap modulo 256, exactly as FAF's reference code does), zero-padded to
  a square (320x240 -> 320x320), resized to 224, normalised with FAF's dataset statistics.
- Checkpoint: a ``torch.save`` dict with ``state_dict`` (keys ``tactile_backbone.<dinov2 hub keys>``,
  plus FAF's force ``regressor.*`` and depth ``decoder.*`` heads, which we drop) and ``config`` (the
  training arguments, e.g. ``tactile_model: dinov2_vitb14``).

Loading without unpickling. :func:`convert_faf_checkpoint` is an explicit one-time step that reads
the original file with ``torch.load(weights_only=True)`` (torch's tensor-only unpickler, see
:mod:`.torch_import`) and writes a *FAF directory*::

    <dir>/faf_config.json          {"format": "skillformer.faf", "version": 1, "source": ..., "config": {...}}
    <dir>/state_dict.safetensors   FAF's state_dict, keys unchanged

The encoder (``EncoderConfig(kind="faf", weights_dir=<dir>)``) only ever reads that directory:
:func:`faf_to_dinov2_state_dict` maps the backbone keys (any prefix such as ``tactile_backbone.``,
``backbone.``, ``dino.``, an optional DDP ``module.``; torch-hub layout with fused ``qkv`` or an already
transformers-style layout) into a transformers ``Dinov2Model`` and derives its config from the shapes.

Command line: ``python -m skillformer_core.model.faf convert checkpoint_v1.pth.tar faf_dir/``.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import re
import shutil
import sys
from pathlib import Path
from typing import Any, Mapping, Sequence

import torch
from torch import Tensor

from ..fsutil import replace_directory
from ..errors import CheckpointError, ConfigError, ModelError
from ..formats import check_header
from .config import EncoderConfig
from .encoders import DINOv2Encoder, batched_background, check_frames, resize_frames
from .torch_import import read_torch_file_weights_only

__all__ = [
    "FAF_MEAN",
    "FAF_STD",
    "FAF_FORMAT",
    "FAF_VERSION",
    "FAF_CONFIG_FILE",
    "FAF_WEIGHTS_FILE",
    "FAFEncoder",
    "faf_preprocess",
    "faf_to_dinov2_state_dict",
    "write_faf_directory",
    "read_faf_directory",
    "convert_faf_checkpoint",
    "main",
]

#: FAF's "nobg" training-set statistics (mean_and_std.json of the FAF release).
FAF_MEAN = (0.36541664600372314, 0.3716222047805786, 0.36927229166030884)
FAF_STD = (0.21197719871997833, 0.2151239663362503, 0.21367691457271576)
FAF_FORMAT = "skillformer.faf"
FAF_VERSION = 1
FAF_CONFIG_FILE = "faf_config.json"
FAF_WEIGHTS_FILE = "state_dict.safetensors"

# (width, heads) of the DINOv2 hub models by name. All have 64-d heads, which is how the head count is
# inferred from tensor shapes when FAF's config does not name the model.
_HUB_MODELS = {"dinov2_vits14": (384, 6), "dinov2_vitb14": (768, 12), "dinov2_vitl14": (1024, 16),
               "dinov2_vitg14": (1536, 24)}


# ---------------------------------------------------------------------------------- preprocessing
def faf_preprocess(frames: Tensor, background: Tensor, size_wh: tuple[int, int]) -> Tensor:
    """FAF's input transform before normalisation: ``(N, 3, h, w)`` in [0, 1] -> ``(N, 3, S, S)`` in [0, 1].

    ``background`` is ``(N | 1, 3, h, w)``: the no-contact frame of the same sensor. The difference is
    taken on 0..255 levels with uint8 wrap-around, then the frame is zero-padded to a square of its
    longer side (centred) and resized to ``size_wh``.
    """
    if background.shape[-3:] != frames.shape[-3:]:
        raise ModelError(
            f"FAF background shape {tuple(background.shape)} does not match tactile frames {tuple(frames.shape)}"
        )
    levels = torch.round(frames.float() * 255.0)  # (N, 3, h, w) 0..255
    bg_levels = torch.round(background.float() * 255.0)  # (N | 1, 3, h, w)
    # FAF computes PIL(frame) - bg + 127 on uint8 arrays: negative differences wrap modulo 256.
    diff = torch.remainder(levels - bg_levels + 127.0, 256.0) / 255.0  # (N, 3, h, w)
    height, width = diff.shape[-2:]
    side = max(height, width)
    pad_h, pad_w = side - height, side - width
    # F.pad order: (left, right, top, bottom); FAF pads 240-high frames 40 above and 40 below.
    diff = torch.nn.functional.pad(diff, (pad_w // 2, pad_w - pad_w // 2, pad_h // 2, pad_h - pad_h // 2))
    return resize_frames(diff.to(frames.dtype), size_wh)  # (N, 3, S, S)


# ---------------------------------------------------------------------------------- key mapping
_HUB_BLOCK = re.compile(r"^blocks\.(?:\d+\.)?(\d+)\.(.+)$")  # "blocks.3.x" or chunked "blocks.0.3.x"
_HUB_BLOCK_KEYS = {
    "norm1.weight": "norm1.weight",
    "norm1.bias": "norm1.bias",
    "attn.proj.weight": "attention.o_proj.weight",
    "attn.proj.bias": "attention.o_proj.bias",
    "ls1.gamma": "layer_scale1.lambda1",
    "norm2.weight": "norm2.weight",
    "norm2.bias": "norm2.bias",
    "mlp.fc1.weight": "mlp.fc1.weight",
    "mlp.fc1.bias": "mlp.fc1.bias",
    "mlp.fc2.weight": "mlp.fc2.weight",
    "mlp.fc2.bias": "mlp.fc2.bias",
    "ls2.gamma": "layer_scale2.lambda1",
}
_HUB_TOP_KEYS = {
    "cls_token": "embeddings.cls_token",
    "mask_token": "embeddings.mask_token",
    "pos_embed": "embeddings.position_embeddings",
    "patch_embed.proj.weight": "embeddings.patch_embeddings.projection.weight",
    "patch_embed.proj.bias": "embeddings.patch_embeddings.projection.bias",
    "norm.weight": "layernorm.weight",
    "norm.bias": "layernorm.bias",
}


def _find_backbone_prefix(keys: Sequence[str], source: str) -> tuple[str, str]:
    """(prefix, layout) of the DINOv2 backbone inside a state dict; layout is "hub" or "hf"."""
    candidates: list[tuple[str, str]] = []
    for key in keys:
        if key.endswith("embeddings.cls_token"):
            candidates.append((key[: -len("embeddings.cls_token")], "hf"))
        elif key.endswith("cls_token"):
            candidates.append((key[: -len("cls_token")], "hub"))
    if not candidates:
        raise CheckpointError(f"{source}: no DINOv2 backbone found (no '*cls_token' key among {len(keys)} keys)")
    if len(candidates) > 1:
        raise CheckpointError(f"{source}: several DINOv2 backbones found at prefixes {[c[0] for c in candidates]}")
    return candidates[0]


def faf_to_dinov2_state_dict(
    state_dict: Mapping[str, Tensor],
    faf_config: Mapping[str, Any] | None = None,
    source: str = "<state_dict>",
) -> tuple[dict[str, Tensor], dict[str, Any], list[str]]:
    """Map a FAF state dict onto transformers ``Dinov2Model``.

    Returns ``(dinov2_state_dict, dinov2_config_kwargs, skipped_keys)``: the skipped keys are those
    outside the backbone (FAF's regressor / decoder heads). CheckpointError naming the key for anything
    inside the backbone that cannot be mapped (registers, SwiGLU FFNs, unknown names, bad shapes).
    """
    keys = list(state_dict)
    prefix, layout = _find_backbone_prefix(keys, source)
    backbone = {k[len(prefix):]: v for k, v in state_dict.items() if k.startswith(prefix)}
    skipped = sorted(k for k in keys if not k.startswith(prefix))
    mapped: dict[str, Tensor] = {}
    if layout == "hf":
        mapped = {k: v for k, v in backbone.items()}
        # Older transformers names (attention.attention.query ...) -> the q/k/v/o_proj names of v5.
        renames = {
            ".attention.attention.query.": ".attention.q_proj.",
            ".attention.attention.key.": ".attention.k_proj.",
            ".attention.attention.value.": ".attention.v_proj.",
            ".attention.output.dense.": ".attention.o_proj.",
        }
        for old, new in renames.items():
            mapped = {k.replace(old, new): v for k, v in mapped.items()}
        hidden = int(mapped["embeddings.cls_token"].shape[-1])
        layer_ids = {int(m.group(1)) for k in mapped if (m := re.match(r"^encoder\.layer\.(\d+)\.", k))}
        fc1 = mapped.get("encoder.layer.0.mlp.fc1.weight")
        patch_w = mapped.get("embeddings.patch_embeddings.projection.weight")
        pos = mapped.get("embeddings.position_embeddings")
    else:
        if "register_tokens" in backbone:
            raise CheckpointError(f"{source}: DINOv2 with register tokens is not supported (key {prefix}register_tokens)")
        layer_ids = set()
        for key, value in backbone.items():
            if key in _HUB_TOP_KEYS:
                mapped[_HUB_TOP_KEYS[key]] = value
                continue
            match = _HUB_BLOCK.match(key)
            if match is None:
                raise CheckpointError(f"{source}: cannot map backbone key {prefix + key!r} onto Dinov2Model")
            layer, rest = int(match.group(1)), match.group(2)
            layer_ids.add(layer)
            target = f"encoder.layer.{layer}."
            if rest in ("attn.qkv.weight", "attn.qkv.bias"):
                # The hub fuses q, k, v into one (3D, D) projection, in that order.
                if value.shape[0] % 3:
                    raise CheckpointError(f"{source}: {prefix + key} has shape {tuple(value.shape)}, not (3D, ...)")
                suffix = rest.rsplit(".", 1)[1]
                for name, part in zip(("q_proj", "k_proj", "v_proj"), value.chunk(3, dim=0)):
                    mapped[f"{target}attention.{name}.{suffix}"] = part.contiguous()
            elif rest in _HUB_BLOCK_KEYS:
                mapped[target + _HUB_BLOCK_KEYS[rest]] = value
            elif rest.startswith("mlp.w12") or rest.startswith("mlp.w3"):
                raise CheckpointError(f"{source}: SwiGLU DINOv2 (ViT-g) is not supported (key {prefix + key})")
            else:
                raise CheckpointError(f"{source}: cannot map backbone key {prefix + key!r} onto Dinov2Model")
        if "embeddings.cls_token" not in mapped:
            raise CheckpointError(f"{source}: backbone has no cls_token")
        hidden = int(mapped["embeddings.cls_token"].shape[-1])
        fc1 = mapped.get("encoder.layer.0.mlp.fc1.weight")
        patch_w = mapped.get("embeddings.patch_embeddings.projection.weight")
        pos = mapped.get("embeddings.position_embeddings")
        # The hub's mask_token is (1, D); transformers expects the same. A missing one (not used at
        # inference) is filled with zeros so strict loading still checks every other tensor.
        mapped.setdefault("embeddings.mask_token", torch.zeros(1, hidden, dtype=mapped["embeddings.cls_token"].dtype))

    for name, tensor in (("mlp.fc1.weight of layer 0", fc1), ("patch embedding", patch_w), ("position embedding", pos)):
        if tensor is None:
            raise CheckpointError(f"{source}: backbone has no {name}")
    assert fc1 is not None and patch_w is not None and pos is not None
    if not layer_ids or sorted(layer_ids) != list(range(len(layer_ids))):
        raise CheckpointError(f"{source}: backbone blocks are not numbered 0..L-1: {sorted(layer_ids)}")
    num_patches = int(pos.shape[1]) - 1
    grid = math.isqrt(num_patches)
    if grid * grid != num_patches:
        raise CheckpointError(f"{source}: position embedding holds {num_patches} patches, not a square grid")
    patch = int(patch_w.shape[-1])
    heads = max(hidden // 64, 1)
    model_name = (faf_config or {}).get("tactile_model")
    if isinstance(model_name, str) and model_name in _HUB_MODELS:
        width, heads = _HUB_MODELS[model_name]
        if width != hidden:
            raise CheckpointError(
                f"{source}: config names {model_name} ({width}-d) but the backbone tensors are {hidden}-d"
            )
    if hidden % heads:
        raise CheckpointError(f"{source}: hidden size {hidden} is not divisible by {heads} heads")
    layerscale = "encoder.layer.0.layer_scale1.lambda1" in mapped
    if not layerscale:
        # A backbone without LayerScale is the same network with lambda = 1.
        for layer in layer_ids:
            for which in (1, 2):
                mapped[f"encoder.layer.{layer}.layer_scale{which}.lambda1"] = torch.ones(hidden, dtype=fc1.dtype)
    config = dict(
        hidden_size=hidden,
        num_hidden_layers=len(layer_ids),
        num_attention_heads=heads,
        mlp_ratio=int(fc1.shape[0]) // hidden,
        patch_size=patch,
        image_size=grid * patch,
        layer_norm_eps=1e-6,
        qkv_bias="encoder.layer.0.attention.q_proj.bias" in mapped,
        layerscale_value=1.0,
    )
    return mapped, config, skipped


# ------------------------------------------------------------------------------------ directory io
def write_faf_directory(
    directory: str | Path,
    state_dict: Mapping[str, Tensor],
    faf_config: Mapping[str, Any],
    source: str = "",
) -> Path:
    """Write a FAF directory (config JSON + safetensors of the unchanged state dict), atomically.

    The backbone mapping is checked first, so a file that could not be loaded is never written.
    """
    from safetensors.torch import save_file

    directory = Path(directory)
    faf_to_dinov2_state_dict(state_dict, faf_config, source=source or str(directory))
    try:
        config_text = json.dumps(
            {"format": FAF_FORMAT, "version": FAF_VERSION, "source": source, "config": dict(faf_config)},
            indent=2, sort_keys=True, default=str,
        )
    except (TypeError, ValueError) as exc:
        raise CheckpointError(f"{source}: FAF config is not JSON-serialisable: {exc}") from exc
    tmp = directory.parent / f".{directory.name}.tmp-{os.getpid()}"
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir(parents=True)
    try:
        tensors = {k: v.detach().cpu().contiguous() for k, v in state_dict.items()}
        save_file(tensors, str(tmp / FAF_WEIGHTS_FILE), metadata={"format": FAF_FORMAT})
        (tmp / FAF_CONFIG_FILE).write_text(config_text + "\n")
        replace_directory(tmp, directory)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return directory


def read_faf_directory(directory: str | Path) -> tuple[dict[str, Tensor], dict[str, Any]]:
    """(state_dict, faf_config) of a FAF directory written by :func:`write_faf_directory`."""
    from safetensors.torch import load_file

    directory = Path(os.path.expanduser(str(directory)))
    config_path, weights_path = directory / FAF_CONFIG_FILE, directory / FAF_WEIGHTS_FILE
    if not config_path.is_file() or not weights_path.is_file():
        raise CheckpointError(
            f"{directory} is not a FAF directory (needs {FAF_CONFIG_FILE} and {FAF_WEIGHTS_FILE}); "
            "convert the original checkpoint once with `python -m skillformer_core.model.faf convert SRC DST`"
        )
    try:
        meta = json.loads(config_path.read_text())
    except (OSError, ValueError) as exc:
        raise CheckpointError(f"Could not read {config_path}: {exc}") from exc
    check_header(meta, FAF_FORMAT, FAF_VERSION, str(config_path), CheckpointError)
    try:
        state = load_file(str(weights_path))
    except Exception as exc:  # noqa: BLE001 - safetensors raises SafetensorError / OSError
        raise CheckpointError(f"Could not read {weights_path}: {exc}") from exc
    config = meta.get("config")
    return state, dict(config) if isinstance(config, dict) else {}


def convert_faf_checkpoint(source: str | Path, directory: str | Path) -> Path:
    """One-time conversion of FAF's original ``torch.save`` checkpoint into a FAF directory.

    Reads ``source`` with the restricted tensor-only unpickler (``torch.load(weights_only=True)``);
    only its ``state_dict`` and ``config`` entries are kept.
    """
    source = Path(source)
    checkpoint = read_torch_file_weights_only(source)
    if not isinstance(checkpoint, Mapping) or "state_dict" not in checkpoint:
        keys = list(checkpoint) if isinstance(checkpoint, Mapping) else type(checkpoint).__name__
        raise CheckpointError(f"{source}: expected a dict with 'state_dict' (and 'config'), got {keys}")
    state_dict = checkpoint["state_dict"]
    if not isinstance(state_dict, Mapping) or not all(isinstance(v, Tensor) for v in state_dict.values()):
        raise CheckpointError(f"{source}: 'state_dict' must map names to tensors")
    config = checkpoint.get("config") or {}
    if not isinstance(config, Mapping):
        raise CheckpointError(f"{source}: 'config' must be a dict, got {type(config).__name__}")
    return write_faf_directory(directory, dict(state_dict), dict(config), source=source.name)


# ------------------------------------------------------------------------------------------ encoder
class FAFEncoder(DINOv2Encoder):
    """DINOv2 CLS features of background-subtracted tactile frames (FAF's preprocessing).

    Each sensor needs its no-contact background frame. Pass it per call (``background``: training
    batches mix episodes), or set it per sensor with :meth:`set_background`; if neither is given for a
    named ``sensor``, the first frame seen for that sensor becomes its background (the default the
    paper's pipeline implies: the gripper starts open, out of contact). Call :meth:`clear_backgrounds`
    at the start of each episode / stream.
    """

    needs_background = True

    def __init__(self, config: EncoderConfig, load_pretrained: bool = True) -> None:
        assert config.kind == "faf"
        super().__init__(config, load_pretrained, mean=FAF_MEAN, std=FAF_STD)
        self._backgrounds: dict[str, Tensor] = {}

    def _build_backbone(self, model_cls: type, config_cls: type, config: EncoderConfig,
                        load_pretrained: bool) -> Any:
        if load_pretrained and config.weights_dir is not None:
            state, faf_config = read_faf_directory(config.weights_dir)
            mapped, hf_kwargs, _ = faf_to_dinov2_state_dict(state, faf_config, source=str(config.weights_dir))
            model = model_cls(config_cls(**hf_kwargs))
            result = model.load_state_dict(mapped, strict=False)
            if result.missing_keys or result.unexpected_keys:
                raise CheckpointError(
                    f"{config.weights_dir}: FAF backbone does not fit Dinov2Model: missing {result.missing_keys}, "
                    f"unexpected {result.unexpected_keys}"
                )
            return model
        if config.backbone_config is not None:
            try:
                return model_cls(config_cls.from_dict(dict(config.backbone_config)))
            except Exception as exc:  # noqa: BLE001
                raise ConfigError(f"EncoderConfig.backbone_config is not a valid Dinov2Config: {exc}") from exc
        if config.weights_dir is not None:
            # Architecture only: derive it from the FAF directory's tensors.
            state, faf_config = read_faf_directory(config.weights_dir)
            _, hf_kwargs, _ = faf_to_dinov2_state_dict(state, faf_config, source=str(config.weights_dir))
            return model_cls(config_cls(**hf_kwargs))
        raise ConfigError("EncoderConfig(kind='faf') needs weights_dir or backbone_config")

    def set_background(self, sensor: str, frame: Tensor) -> None:
        """Use ``frame`` ((3, h, w) or (1, 3, h, w), [0, 1]) as the no-contact background of ``sensor``."""
        if frame.ndim == 3:
            frame = frame.unsqueeze(0)  # (1, 3, h, w)
        check_frames(frame, f"background of {sensor!r}")
        self._backgrounds[sensor] = frame[:1].detach().clone()

    def background(self, sensor: str) -> Tensor | None:
        return self._backgrounds.get(sensor)

    def clear_backgrounds(self) -> None:
        self._backgrounds.clear()

    def forward(self, frames: Tensor, background: Tensor | None = None, sensor: str | None = None) -> Tensor:
        check_frames(frames, "tactile frames")
        if background is None:
            if sensor is None:
                raise ModelError("the FAF tactile encoder needs a background frame: pass background= or sensor=")
            if sensor not in self._backgrounds:
                self.set_background(sensor, frames[:1])
            background = self._backgrounds[sensor]
        background = batched_background(frames, background)  # (1 | N, 3, h, w)
        pixels = faf_preprocess(frames, background.to(frames.device), self.input_size)  # (N, 3, S, S)
        pixels = (pixels - self.pixel_mean.to(pixels.dtype)) / self.pixel_std.to(pixels.dtype)
        if self.config.freeze:
            with torch.no_grad():
                return self.encode(pixels)
        return self.encode(pixels)


# -------------------------------------------------------------------------------------------- CLI
def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m skillformer_core.model.faf", description=__doc__.split("\n")[0])
    sub = parser.add_subparsers(dest="command", required=True)
    convert = sub.add_parser("convert", help="convert FAF's torch checkpoint into a FAF directory (safetensors)")
    convert.add_argument("source", help="FAF checkpoint, e.g. checkpoint_v1.pth.tar")
    convert.add_argument("directory", help="output FAF directory")
    args = parser.parse_args(argv)
    try:
        out = convert_faf_checkpoint(args.source, args.directory)
    except CheckpointError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
