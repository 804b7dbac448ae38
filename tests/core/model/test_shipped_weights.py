"""Shipped encoder weights: named by file and SHA-256, refused when they are not the named ones."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest
import torch
from safetensors.torch import load_file

from skillformer_core.errors import CheckpointError, ConfigError
from skillformer_core.model import EncoderConfig, build_model
from skillformer_core.model import shipped_weights
from skillformer_core.model.checkpoint import WEIGHTS_FILE, load_checkpoint, save_checkpoint
from skillformer_core.model.encoders import build_encoder
from skillformer_core.model.shipped_weights import (
    conv_architecture,
    file_sha256,
    load_shipped_weights,
    read_shipped_metadata,
    write_shipped_weights,
)

from .builders import small_config
from .test_checkpoint import vocabularies

TINY = EncoderConfig(kind="conv", image_size=(64, 48), channels=(8, 16), norm_groups=4, background_subtraction=True)

#: The pretrained tactile encoder this repository ships (docs/tactile_pretraining.md). A shipped file is
#: never rewritten: if this fails, new weights were written under the old name.
SHIPPED_NAME = "gelsight_contact_conv_v1"
SHIPPED_SHA256 = "44ab5175ac42d55a4f7bbcc0386102b61c667a7908942be0402ee7547fca3396"


@pytest.fixture
def weights_dir(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    """A private shipped-weights directory holding ``tiny_v1`` (random weights of TINY)."""
    monkeypatch.setattr(shipped_weights, "SHIPPED_WEIGHTS_DIR", tmp_path)
    torch.manual_seed(3)
    encoder = build_encoder(TINY)
    write_shipped_weights(encoder.state_dict(), "tiny_v1", conv_architecture(TINY), {"how": "test"})
    return tmp_path


def _config(weights_dir: Path, **changes) -> EncoderConfig:
    sha = file_sha256(weights_dir / "tiny_v1.safetensors")
    return dataclasses.replace(TINY, init_weights="tiny_v1", init_weights_sha256=sha, **changes)


def test_encoder_starts_from_the_shipped_weights(weights_dir: Path) -> None:
    config = _config(weights_dir)
    stored = load_file(str(weights_dir / "tiny_v1.safetensors"))
    assert all(v.dtype == torch.float16 for v in stored.values())
    torch.manual_seed(99)  # a different random init underneath
    encoder = build_encoder(config)
    for key, value in encoder.state_dict().items():
        assert value.dtype == torch.float32 and torch.equal(value, stored[key].float()), key
    assert read_shipped_metadata(weights_dir / "tiny_v1.safetensors")["provenance"] == {"how": "test"}
    assert config.pretrained


def test_a_wrong_hash_is_refused(weights_dir: Path) -> None:
    config = dataclasses.replace(_config(weights_dir), init_weights_sha256="f" * 64)
    with pytest.raises(CheckpointError, match="SHA-256 is [0-9a-f]{64}, the config names f{64}"):
        build_encoder(config)


def test_a_missing_file_is_refused_naming_what_is_there(weights_dir: Path) -> None:
    config = dataclasses.replace(_config(weights_dir), init_weights="other_v1")
    with pytest.raises(CheckpointError, match=r"'other_v1' not found.*known here: \['tiny_v1'\]"):
        build_encoder(config)


def test_weights_for_another_architecture_are_refused(weights_dir: Path) -> None:
    config = _config(weights_dir, background_subtraction=False)
    with pytest.raises(CheckpointError, match="were made for"):
        build_encoder(config)


def test_building_from_a_checkpoint_never_reads_the_file(weights_dir: Path) -> None:
    config = dataclasses.replace(_config(weights_dir), init_weights="gone_v1")
    build_encoder(config, load_pretrained=False)  # architecture only: no file needed


def test_shipped_weights_are_never_rewritten(weights_dir: Path) -> None:
    other = build_encoder(TINY)
    with torch.no_grad():
        next(other.parameters()).add_(1.0)
    with pytest.raises(CheckpointError, match="never rewritten"):
        write_shipped_weights(other.state_dict(), "tiny_v1", conv_architecture(TINY), {"how": "test"})


def test_checkpoint_stores_them_inline_and_loads_without_the_file(weights_dir: Path, tmp_path: Path,
                                                                   monkeypatch: pytest.MonkeyPatch) -> None:
    tactile = _config(weights_dir, freeze=True)
    torch.manual_seed(0)
    model = build_model(small_config(tactile_encoder=tactile)).eval()
    path = save_checkpoint(tmp_path / "ckpt", model, vocabularies())
    assert "tactile_encoder.stages.0.down.weight" in load_file(str(path / WEIGHTS_FILE))
    monkeypatch.setattr(shipped_weights, "SHIPPED_WEIGHTS_DIR", tmp_path / "empty")
    loaded = load_checkpoint(path, expected_config=model.config)
    assert loaded.model.config.tactile_encoder.init_weights == "tiny_v1"
    frames, background = torch.rand(2, 3, 48, 64), torch.rand(1, 3, 48, 64)
    with torch.no_grad():
        assert torch.equal(model.encode_tactile(frames, background=background),
                           loaded.model.encode_tactile(frames, background=background))


def test_a_checkpoint_written_before_init_weights_existed_still_loads(tmp_path: Path) -> None:
    import json

    from skillformer_core.model.checkpoint import CONFIG_FILE, read_checkpoint_config

    torch.manual_seed(0)
    model = build_model(small_config()).eval()
    path = save_checkpoint(tmp_path / "ckpt", model, vocabularies())
    document = json.loads((path / CONFIG_FILE).read_text())
    for name in ("rgb_encoder", "tactile_encoder"):
        for field_name in ("init_weights", "init_weights_sha256"):
            del document["model_config"][name][field_name]
    (path / CONFIG_FILE).write_text(json.dumps(document))
    assert read_checkpoint_config(path)["model_config"]["tactile_encoder"]["init_weights"] is None
    assert load_checkpoint(path, expected_config=model.config).model.config == model.config
    # Any other missing field is still refused.
    del document["model_config"]["tactile_encoder"]["background_subtraction"]
    (path / CONFIG_FILE).write_text(json.dumps(document))
    with pytest.raises(CheckpointError, match="lacks tactile_encoder.background_subtraction"):
        load_checkpoint(path)


@pytest.mark.parametrize("changes, message", [
    ({"init_weights": "x_v1"}, "init_weights_sha256 must be"),
    ({"init_weights_sha256": "0" * 64}, "init_weights must name"),
    ({"init_weights": "Bad Name", "init_weights_sha256": "0" * 64}, "init_weights must name"),
    ({"init_weights": "x_v1", "init_weights_sha256": "0" * 63}, "init_weights_sha256 must be"),
    ({"kind": "efficientnet_lite0", "init_weights": "x_v1", "init_weights_sha256": "0" * 64}, "is for kind='conv'"),
])
def test_config_is_validated(changes: dict, message: str) -> None:
    with pytest.raises(ConfigError, match=message):
        EncoderConfig(**changes)


def test_the_shipped_tactile_encoder_is_the_documented_one() -> None:
    path = shipped_weights.shipped_weights_path(SHIPPED_NAME)
    assert path.is_file() and file_sha256(path) == SHIPPED_SHA256
    config = EncoderConfig(kind="conv", image_size=(64, 48), channels=(16, 32, 64, 128), norm_groups=8,
                           background_subtraction=True, init_weights=SHIPPED_NAME, init_weights_sha256=SHIPPED_SHA256)
    assert len(load_shipped_weights(SHIPPED_NAME, SHIPPED_SHA256, conv_architecture(config))) > 0
    encoder = build_encoder(config)
    assert encoder(torch.rand(2, 3, 48, 64), background=torch.rand(1, 3, 48, 64)).shape == (2, 128)
