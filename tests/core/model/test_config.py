from __future__ import annotations

import json

import pytest

from skillformer_core.errors import ConfigError
from skillformer_core.model.config import EncoderConfig, ModelConfig, TextConfig


def test_defaults_are_the_cpu_configuration() -> None:
    config = ModelConfig()
    assert (config.d_model, config.rgb_horizon, config.tactile_horizon) == (128, 2, 6)
    assert config.rgb_encoder.kind == "conv" and config.rgb_encoder.image_size == (64, 48)
    assert config.text.kind == "minilm" and config.text.max_length == 256 and config.text_dim == 384
    assert config.has_memory


def test_kind_default_image_sizes_are_resolved() -> None:
    assert EncoderConfig(kind="efficientnet_lite0", freeze=True).image_size == (128, 96)
    assert EncoderConfig(kind="dinov2", weights_dir="/x").image_size == (224, 224)
    assert EncoderConfig(kind="conv", image_size=(32, 32)).image_size == (32, 32)


@pytest.mark.parametrize(
    "build, field, value",
    [
        (lambda: ModelConfig(d_model=130, n_heads=4), "n_heads", "4"),
        (lambda: ModelConfig(dropout=1.5), "dropout", "1.5"),
        (lambda: ModelConfig(tactile_horizon=0), "tactile_horizon", "0"),
        (lambda: ModelConfig(fusion="cross"), "fusion", "'cross'"),
        (lambda: ModelConfig(output_activation="relu"), "output_activation", "'relu'"),
        (lambda: ModelConfig(text_dim=512), "text_dim", "512"),
        (lambda: ModelConfig(use_memory=True, memory_slots=0), "memory_slots", "0"),
        (lambda: EncoderConfig(kind="resnet"), "kind", "'resnet'"),
        (lambda: EncoderConfig(kind="clip"), "weights_dir", "clip"),
        (lambda: EncoderConfig(image_size=(4, 48)), "image_size", "(4, 48)"),
        (lambda: EncoderConfig(channels=(32, 60)), "norm_groups", "60"),
        (lambda: EncoderConfig(freeze="yes"), "freeze", "'yes'"),
        (lambda: TextConfig(kind="clip"), "weights_dir", "clip"),
        (lambda: TextConfig(max_length=1), "max_length", "1"),
        (lambda: ModelConfig(rgb_encoder=EncoderConfig(kind="efficientnet_lite0")), "efficientnet_lite0", "freeze"),
    ],
)
def test_invalid_fields_name_field_and_value(build, field: str, value: str) -> None:
    with pytest.raises(ConfigError) as info:
        build()
    assert field in str(info.value) and value in str(info.value)


def test_round_trip_through_json() -> None:
    config = ModelConfig(
        d_model=64, n_heads=2, tactile_horizon=2, use_memory=False, fusion="film",
        rgb_encoder=EncoderConfig(channels=(16, 32, 48, 64)),
        tactile_encoder=EncoderConfig(kind="dinov2", weights_dir="/models/dino", freeze=True),
    )
    again = ModelConfig.from_dict(json.loads(json.dumps(config.to_dict())))
    assert again == config
    assert again.tactile_encoder.image_size == (224, 224)


def test_from_dict_rejects_unknown_fields() -> None:
    with pytest.raises(ConfigError, match="'d_modle'"):
        ModelConfig.from_dict({"d_modle": 64})
    with pytest.raises(ConfigError, match="'chanels'"):
        ModelConfig.from_dict({"rgb_encoder": {"chanels": [1]}})


def test_paper_preset() -> None:
    config = ModelConfig.paper(clip_dir="/m/clip", faf_dir="/m/faf")
    assert (config.d_model, config.n_heads, config.n_layers, config.text_dim) == (512, 8, 4, 512)
    assert config.rgb_encoder.kind == "clip" and config.tactile_encoder.kind == "faf"
    assert config.text == TextConfig(kind="clip", weights_dir="/m/clip")
