"""Every field of every config dataclass survives its serialised form.

A config that leaves a field out of ``to_dict`` is saved (checkpoint, run directory) without it and
comes back with the default: the model then runs differently from how it was trained, silently (a
tactile encoder trained on background-subtracted frames once ran on raw ones). For each config class
below, an instance with *every* field set away from its default must round-trip exactly, and a new
config class (anything in the core with both ``to_dict`` and ``from_dict``) must be added here.
"""

from __future__ import annotations

import dataclasses
import importlib
import inspect
import json
import pkgutil
from pathlib import Path
from typing import Any, Callable

import pytest

import skillformer_core
from skillformer_core.recordings.dataset import SplitRule
from skillformer_core.model.config import EncoderConfig, ModelConfig, TextConfig
from skillformer_core.model.rewind import RewindConfig
from skillformer_core.synth.generate import SynthOptions
from skillformer_core.synth.tactile_corpus import CorpusConfig
from skillformer_core.training.tactile_pretraining import PretrainConfig
from skillformer_core.training.config import EvalConfig, RewindTrainConfig, TrainConfig, train_config_from_dict

CONV_BG = EncoderConfig(kind="conv", weights_dir="/tmp/unused", image_size=(48, 32), channels=(8, 16, 24),
                        norm_groups=4, freeze=True, background_subtraction=True,
                        backbone_config={"hidden_size": 8}, init_weights="some_weights_v1",
                        init_weights_sha256="0123456789abcdef" * 4)
TEXT = TextConfig(kind="clip", weights_dir="/tmp/clip", max_length=33)
MODEL = ModelConfig(
    d_model=48, n_heads=3, n_layers=3, ff_mult=2, dropout=0.25, rgb_horizon=3, rgb_stride=5,
    tactile_horizon=4, tactile_stride=3, memory_slots=2, use_tactile=True, use_memory=False, memory_gate=True,
    memory_event_tags=True,
    fusion="film", output_activation="clamp",
    rgb_encoder=EncoderConfig(kind="conv", image_size=(40, 30), channels=(8, 16), norm_groups=2, freeze=True),
    tactile_encoder=CONV_BG, text=TEXT, text_dim=512,
)
REWIND = RewindConfig(image_encoder=EncoderConfig(kind="conv", channels=(8, 8), norm_groups=2, freeze=True,
                                                  image_size=(32, 24)),
                      text=TEXT, text_dim=512, d_model=40, n_heads=5, n_layers=3, ff_mult=3, dropout=0.3,
                      max_frames=9)
CORPUS = CorpusConfig(seed=5, sensors=3, frames_per_sensor=17, size=(32, 24), no_contact_fraction=0.3,
                      pair_fraction=0.4, raw_fraction=0.5, jpeg_quality=70, variants_per_family=2,
                      families=("ring", "sphere"))
PRETRAIN = PretrainConfig(corpus=CORPUS, encoder=dataclasses.replace(CONV_BG, freeze=False), steps=7, batch_size=5,
                          lr=1e-3, weight_decay=0.3, warmup_steps=2, regression_weights=(1, 2, 3, 4, 5, 6), family_weight=0.25, seed=4, num_threads=2,
                          log_every=3)
SYNTH = SynthOptions(storage="sqlite3", rgb_size=(320, 240), rgb_rate_hz=15.0, rgb_topic="/cam/image",
                     compressed_rgb=True, tactile_size=(160, 120), tactile_rate_hz=20.0, tactile_encoding="rgb8",
                     tactile_left_topic="/gs/l", tactile_right_topic="/gs/r", compressed_tactile=True,
                     jpeg_quality=70, tactile_drop_rate=0.05, tactile_lag_ms=(5.0, 20.0), motion_time_scale=0.5,
                     min_repeats=3, max_repeats=4, overwrite=True)


def _train() -> TrainConfig:
    return TrainConfig(
        task="bottle_capping", model_kind="skillformer", model=MODEL.with_updates(fusion="attention",
                                                                                  use_memory=True,
                                                                                  context_attention="skill_independent"),
        data=Path("/data/x"), out=Path("/runs/y"), batch_size=7, stage1_epochs=2, stage2_epochs=3,
        samples_per_epoch=70, lr=3e-4, encoder_lr=2e-5, weight_decay=0.2, grad_clip=0.5, schedule="cosine",
        warmup_steps=5, min_lr_ratio=0.1, alpha=0.6, queries_per_tick=2, terminal_weight=4.0,
        continuous_terminal_weight=3.0, post_terminal_weight=2.5, post_terminal_ticks=7, hard_negative_weight=4.0,
        hard_negative_level=0.3,
        stage2_events="annotated", conditional_targets="ramp", ramp_frames=2, init_from=Path("/runs/a/model"), encoder_epochs=2, event_refresh_every=4, memory_grad=True, event_dropout=0.25, event_max_lead=7,
        selection_thresholds={"align cap": 0.4},
        seed=3, num_threads=2,
        device="cpu", precision="bf16", checkpoint_every=9, keep_checkpoints=3, log_every=4,
        progress_bar=False, eval=EvalConfig(every_epochs=2, split="train", max_episodes=5),
        rewind=RewindTrainConfig(clip_frames=8, frame_stride=2, mismatch_prob=0.3, rewind_prob=0.5,
                                 feature_batch=16),
        source="configs/x.yaml",
    )


def _round_trip_json(config: Any, from_dict: Callable[[Any], Any]) -> Any:
    return from_dict(json.loads(json.dumps(config.to_dict())))


#: (instance with every field changed, how to read its to_dict back, fields allowed at their default)
CASES: dict[str, tuple[Any, Callable[[Any], Any], tuple[str, ...]]] = {
    # background_subtraction exists only for kind="conv" (the default kind); TextConfig covers kinds.
    "EncoderConfig": (CONV_BG, EncoderConfig.from_dict, ("kind",)),
    "TextConfig": (TEXT, TextConfig.from_dict, ()),
    # context_attention needs fusion="attention" (MODEL is FiLM): TrainConfig's model changes it.
    "ModelConfig": (MODEL, ModelConfig.from_dict, ("use_tactile", "context_attention")),
    "RewindConfig": (REWIND, RewindConfig.from_dict, ()),
    "SynthOptions": (SYNTH, SynthOptions.from_dict, ()),
    # The held-out rule an export records in index.json (plus the derived "kind").
    "SplitRule": (SplitRule(test_fraction=0.3, test_episodes=("day3_*", "ep_7"), source="split.yaml"),
                  SplitRule.from_dict, ()),
    "CorpusConfig": (CORPUS, CorpusConfig.from_dict, ()),
    # The pretrained encoder is trainable (freeze is the one field it must keep at its default).
    "PretrainConfig": (PRETRAIN, PretrainConfig.from_dict, ()),
    # ``source`` is informative (where the YAML came from) and not part of the serialised form.
    "TrainConfig": (_train(), lambda d: train_config_from_dict(d, source="configs/x.yaml"), ()),
}


def _default_instance(cls: type) -> Any | None:
    required = [f for f in dataclasses.fields(cls)
                if f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING]
    return None if required else cls()


@pytest.mark.parametrize("name", sorted(CASES))
def test_every_field_round_trips(name: str) -> None:
    config, from_dict, allowed_default = CASES[name]
    cls = type(config)
    again = _round_trip_json(config, from_dict)
    assert again == config
    for f in dataclasses.fields(cls):
        assert getattr(again, f.name) == getattr(config, f.name), f.name
    # The case really exercises every field: each differs from the default (the flag that once went
    # missing, background_subtraction, defaults to False; a case at the default could not catch it).
    default = _default_instance(cls)
    if default is not None:
        same = [f.name for f in dataclasses.fields(cls)
                if getattr(config, f.name) == getattr(default, f.name) and f.name not in allowed_default]
        assert same == [], f"{name}: fields left at their default in the test case: {same}"


@pytest.mark.parametrize("name", ["EncoderConfig", "TextConfig", "ModelConfig", "RewindConfig", "SynthOptions",
                                  "CorpusConfig", "PretrainConfig"])
def test_to_dict_holds_exactly_the_fields(name: str) -> None:
    config = CASES[name][0]
    assert sorted(config.to_dict()) == sorted(f.name for f in dataclasses.fields(type(config)))


def test_train_config_keeps_the_nested_model_fields() -> None:
    data = _train().to_dict()
    assert data["model"]["tactile_encoder"]["background_subtraction"] is True
    assert data["model"]["context_attention"] == "skill_independent"
    assert sorted(data["model"]) == sorted(["kind", *(f.name for f in dataclasses.fields(ModelConfig))])


def _config_classes_of_the_core() -> set[type]:
    found = set()
    for info in pkgutil.walk_packages(skillformer_core.__path__, "skillformer_core."):
        module = importlib.import_module(info.name)
        for cls_name, cls in inspect.getmembers(module, inspect.isclass):
            if (cls.__module__ == info.name and dataclasses.is_dataclass(cls) and cls_name.endswith(("Config", "Options"))
                    and callable(getattr(cls, "to_dict", None))):
                found.add(cls)
    return found


def test_every_config_class_of_the_core_is_covered() -> None:
    # Node configs serialise with dataclasses.asdict and read back from ROS parameters: covered by
    # tests/core/live/test_node_config.py; OnlineConfig-like runtime summaries are not stored configs.
    elsewhere = {"SyncNodeConfig", "InferNodeConfig"}
    found = {cls for cls in _config_classes_of_the_core() if cls.__name__ not in elsewhere}
    covered = {type(case[0]) for case in CASES.values()}
    missing = sorted(cls.__qualname__ for cls in found - covered)
    assert missing == [], f"config classes without a field round-trip case: {missing}"
