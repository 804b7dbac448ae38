"""Training configs: YAML loading, base inheritance, validation messages, the shipped files."""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml

from skillformer_core.errors import ConfigError
from skillformer_core.model import ModelConfig
from skillformer_core.model.rewind import RewindConfig
from skillformer_core.training.config import (
    TRAIN_CONFIGS_DIR,
    TrainConfig,
    deep_merge,
    init_config_dict,
    load_config_dict,
    load_train_config,
    resolve_base,
    train_config_from_dict,
)
from skillformer_core.estimator.memory import memory_capacity_for

TRAIN_DIR = Path(__file__).resolve().parents[3] / "config" / "train"
TASKS = ("lamp_replacement", "bottle_capping", "blind_cube_search")
ABLATIONS = ("vision_only", "no_events", "film", "h2", "no_faf", "no_tactile_no_events")


def _write(path: Path, data: dict) -> Path:
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path


def test_deep_merge_merges_mappings_and_replaces_the_rest() -> None:
    base = {"a": 1, "model": {"d_model": 128, "rgb_encoder": {"kind": "conv", "channels": [8, 8]}}, "l": [1, 2]}
    over = {"model": {"rgb_encoder": {"channels": [4]}}, "l": [3]}
    assert deep_merge(base, over) == {"a": 1, "l": [3],
                                      "model": {"d_model": 128, "rgb_encoder": {"kind": "conv", "channels": [4]}}}
    assert base["model"]["rgb_encoder"]["channels"] == [8, 8]  # inputs untouched


def test_inheritance_defaults_and_overrides(tmp_path: Path) -> None:
    _write(tmp_path / "parent.yaml", {"task": "bottle_capping", "model": {"d_model": 64, "n_heads": 4},
                                      "batch_size": 16, "eval": {"every_epochs": 2}})
    child = _write(tmp_path / "child_h2.yaml", {"base": "parent.yaml", "model": {"tactile_horizon": 2},
                                                "eval": {"max_episodes": 3}})
    config = load_train_config(child)
    assert isinstance(config.model, ModelConfig) and config.model_kind == "skillformer"
    assert (config.model.d_model, config.model.n_heads, config.model.tactile_horizon) == (64, 4, 2)
    assert config.batch_size == 16 and config.eval.every_epochs == 2 and config.eval.max_episodes == 3
    assert config.data == Path("data/export/bottle_capping")
    assert config.out == Path("artifacts/runs/child_h2")  # the stem of the file given, not of its base
    assert config.epochs == config.stage1_epochs + config.stage2_epochs
    overridden = load_train_config(child, {"out": "/tmp/x", "model": {"dropout": 0.0}})
    assert overridden.out == Path("/tmp/x") and overridden.model.dropout == 0.0 and overridden.model.d_model == 64
    # A config round-trips through its plain form.
    again = train_config_from_dict(config.to_dict())
    assert again.to_dict() == config.to_dict()


def test_unknown_keys_name_the_key_and_the_file(tmp_path: Path) -> None:
    _write(tmp_path / "parent.yaml", {"task": "lamp_replacement", "model": {}, "bach_size": 3})
    child = _write(tmp_path / "child.yaml", {"base": "parent.yaml"})
    with pytest.raises(ConfigError, match=r"parent\.yaml: unknown key\(s\) 'bach_size'"):
        load_train_config(child)
    bad_section = _write(tmp_path / "section.yaml", {"task": "lamp_replacement", "model": {}, "eval": {"every": 1}})
    with pytest.raises(ConfigError, match=r"section\.yaml: unknown key\(s\) eval\.every"):
        load_train_config(bad_section)
    bad_model = _write(tmp_path / "model.yaml", {"task": "lamp_replacement", "model": {"d_modle": 64}})
    with pytest.raises(ConfigError, match=r"model\.yaml: model: .*unknown field\(s\) 'd_modle'"):
        load_train_config(bad_model)


@pytest.mark.parametrize("changes, message", [
    ({"batch_size": 0}, r"TrainConfig\.batch_size must be an integer >= 1, got 0"),
    ({"alpha": 1.5}, r"TrainConfig\.alpha must be a number in \[0.0, 1.0\], got 1.5"),
    ({"lr": 0}, r"TrainConfig\.lr must be a number in \(0.0, 1.0\]"),
    ({"schedule": "linear"}, r"schedule must be one of constant, cosine, got 'linear'"),
    ({"precision": "fp16"}, r"precision must be one of auto, fp32, bf16, got 'fp16'"),
    ({"samples_per_epoch": 4, "batch_size": 8}, r"samples_per_epoch=4 must be >= batch_size=8"),
    ({"stage1_epochs": 0, "stage2_epochs": 0}, r"stage1_epochs \+ stage2_epochs must be >= 1"),
    ({"memory_grad": "yes"}, r"memory_grad must be a bool, got 'yes'"),
    ({"rewind": {"clip_frames": 1}}, r"rewind\.clip_frames must be an integer >= 2, got 1"),
    ({"model": {"kind": "vit"}}, r"model\.kind must be one of skillformer, rewind, got 'vit'"),
    ({"model": {"n_heads": 3}}, r"model: ModelConfig\.n_heads=3 must divide d_model=128"),
    ({"task": "no_such_task"}, r"task 'no_such_task' is neither a built-in task"),
])
def test_values_are_validated_with_field_and_value(tmp_path: Path, changes: dict, message: str) -> None:
    data = deep_merge({"task": "lamp_replacement", "model": {}}, changes)
    path = _write(tmp_path / "bad.yaml", data)
    with pytest.raises(ConfigError, match=message) as info:
        load_train_config(path)
    assert str(path) in str(info.value)


def test_base_cycles_and_missing_files(tmp_path: Path) -> None:
    _write(tmp_path / "a.yaml", {"base": "b.yaml"})
    _write(tmp_path / "b.yaml", {"base": "a.yaml"})
    with pytest.raises(ConfigError, match="base inheritance cycle"):
        load_train_config(tmp_path / "a.yaml")
    _write(tmp_path / "c.yaml", {"base": "missing.yaml"})
    with pytest.raises(ConfigError, match=r"c\.yaml: base 'missing\.yaml' is neither next to it "
                                          r"\(.*/missing\.yaml\) nor a shipped config \(.*config/train/missing\.yaml\)"):
        load_train_config(tmp_path / "c.yaml")
    with pytest.raises(ConfigError, match="missing required key 'task'"):
        load_train_config(_write(tmp_path / "d.yaml", {"model": {}}))


def test_shipped_configs_by_name() -> None:
    assert load_train_config("cpu_bottle_capping_film").model.fusion == "film"
    with pytest.raises(ConfigError, match=r"no training config 'cpu_nope': .*cpu_lamp_replacement"):
        load_train_config("cpu_nope")


def test_a_task_file_path_and_its_data_default(tmp_path: Path) -> None:
    task_file = tmp_path / "my_task.yaml"
    task_file.write_text(yaml.safe_dump({"name": "pick", "memory_slots": 1, "skills": [
        {"name": "reach", "progress_type": "continuous"}]}))
    config = load_train_config(_write(tmp_path / "run.yaml", {"task": str(task_file), "model": {}}))
    assert config.load_task().name == "pick" and config.data == Path("data/export/pick")


@pytest.mark.parametrize("name", sorted(p.name for p in TRAIN_DIR.glob("*.yaml") if not p.name.startswith("_")))
def test_every_shipped_config_loads(name: str) -> None:
    config = load_train_config(TRAIN_DIR / name)
    assert isinstance(config, TrainConfig)
    assert config.out == Path("artifacts/runs") / Path(name).stem
    assert config.data == Path("data/export") / config.load_task().name


#: (rgb_horizon, rgb_stride, tactile_horizon, tactile_stride) of each task's shipped CPU model: every task's
#: RGB window reaches 24 ticks back (4 frames 8 apart); touch keeps the paper's H_tac = 6.
SHIPPED_WINDOWS = {"lamp_replacement": (4, 8, 6, 2), "bottle_capping": (4, 8, 6, 2),
                   "blind_cube_search": (4, 8, 6, 2)}
#: Fusion layers of each task's shipped CPU model (lamp: the paper's 4, chosen on validation episodes).
SHIPPED_LAYERS = {"lamp_replacement": 4, "bottle_capping": 2, "blind_cube_search": 2}
#: Whether each task's shipped CPU model tags its memory slots with their events (blind search: validation).
SHIPPED_EVENT_TAGS = {"lamp_replacement": False, "bottle_capping": False, "blind_cube_search": True}


def _window(model) -> tuple[int, int, int, int]:
    return (model.rgb_horizon, model.rgb_stride, model.tactile_horizon, model.tactile_stride)


def test_shipped_cpu_configs_match_the_paper_ablations() -> None:
    for task in TASKS:
        full = load_train_config(TRAIN_DIR / f"cpu_{task}.yaml").model
        assert full.d_model == 128 and _window(full) == SHIPPED_WINDOWS[task], task
        assert full.n_layers == SHIPPED_LAYERS[task], task
        assert full.memory_event_tags is SHIPPED_EVENT_TAGS[task], task
        assert full.rgb_encoder.kind == full.tactile_encoder.kind == "conv"
        assert full.rgb_encoder.image_size == (64, 48) and full.use_tactile and full.has_memory
        variants = {a: load_train_config(TRAIN_DIR / f"cpu_{task}_{a}.yaml").model for a in ABLATIONS}
        assert not variants["vision_only"].use_tactile and variants["vision_only"].has_memory
        assert not variants["no_events"].has_memory and variants["no_events"].use_tactile
        assert variants["film"].fusion == "film" and not variants["film"].has_memory
        assert variants["h2"].rgb_horizon == variants["h2"].tactile_horizon == 2 and variants["h2"].has_memory
        no_faf = variants["no_faf"].tactile_encoder
        assert no_faf.kind == "efficientnet_lite0" and no_faf.freeze
        assert not variants["no_tactile_no_events"].use_tactile and not variants["no_tactile_no_events"].has_memory
        # Everything else is the full model's.
        for name, model in variants.items():
            assert model.d_model == full.d_model and model.rgb_encoder == full.rgb_encoder, name
            assert model.n_layers == full.n_layers and model.n_heads == full.n_heads, name
            assert model.rgb_stride == full.rgb_stride and model.tactile_stride == full.tactile_stride, name
            if name != "h2":
                assert _window(model) == _window(full), name
            if model.has_memory:  # an ablation with memory keeps the full model's event tags
                assert model.memory_event_tags is full.memory_event_tags, name
    from skillformer_core.tasks import builtin_task

    blind = builtin_task("blind_cube_search")
    k1 = load_train_config(TRAIN_DIR / "cpu_blind_cube_search_k1.yaml").model
    vision = load_train_config(TRAIN_DIR / "cpu_blind_cube_search_vision_only.yaml").model
    assert memory_capacity_for(k1, blind) == 1 and memory_capacity_for(vision, blind) == 3
    assert k1.memory_event_tags and vision.memory_event_tags


def test_rewind_and_paper_configs() -> None:
    for task in ("lamp_replacement", "bottle_capping", "blind_cube_search"):
        rewind = load_train_config(TRAIN_DIR / f"rewind_{task}.yaml")
        assert rewind.model_kind == "rewind" and isinstance(rewind.model, RewindConfig)
        assert rewind.model.image_encoder.freeze and rewind.rewind.clip_frames == 16
        assert (rewind.rewind.rewind_prob, rewind.rewind.mismatch_prob) == (0.8, 0.2)
        assert rewind.schedule == "cosine" and rewind.min_lr_ratio == pytest.approx(0.1) and rewind.lr == 1e-4
        paper = load_train_config(TRAIN_DIR / f"paper_{task}.yaml")
        m = paper.model
        assert (m.d_model, m.n_heads, m.n_layers) == (512, 8, 4)
        assert (m.rgb_encoder.kind, m.tactile_encoder.kind, m.text.kind) == ("clip", "faf", "clip")
        assert m.rgb_encoder.weights_dir and m.tactile_encoder.weights_dir and m.text.weights_dir
        assert (paper.batch_size, paper.epochs, paper.lr, paper.encoder_lr, paper.alpha) == (45, 100, 1e-4, 1e-5, 0.8)


def test_a_copied_config_finds_its_base_among_the_shipped_ones(tmp_path: Path) -> None:
    # README step 4 used to break here: the copy's `base: _base_cpu.yaml` is not next to it.
    shipped = TRAIN_CONFIGS_DIR / "cpu_lamp_replacement.yaml"
    copy = tmp_path / "elsewhere" / "my_task.yaml"
    copy.parent.mkdir()
    copy.write_text(shipped.read_text())
    assert load_config_dict(copy) == load_config_dict(shipped)
    assert load_train_config(copy).model.d_model == 128
    # A base next to the including file wins over the shipped one of the same name.
    _write(copy.parent / "_base_cpu.yaml", {"model": {"d_model": 32, "n_heads": 4}, "batch_size": 8})
    local = load_train_config(copy)
    assert local.model.d_model == 32 and local.batch_size == 8
    assert local.init_from == Path("artifacts/runs/cpu_lamp_replacement_rgb/model")  # the copy's own line
    assert resolve_base(copy, "_base_cpu.yaml") == copy.parent / "_base_cpu.yaml"
    assert resolve_base(copy, "_base_paper.yaml") == TRAIN_CONFIGS_DIR / "_base_paper.yaml"


def test_init_config_is_self_contained_and_fits_the_task(tmp_path: Path) -> None:
    task = tmp_path / "tasks" / "pick_place.yaml"
    task.parent.mkdir()
    task.write_text(yaml.safe_dump({"name": "pick_place", "memory_slots": 5, "skills": [
        {"name": "pick block", "progress_type": "continuous", "next": "place block"},
        {"name": "place block", "progress_type": "discrete"}]}))
    values = init_config_dict(str(task), tmp_path / "export", tmp_path / "run")
    assert "base" not in values and list(values)[:3] == ["task", "data", "out"]
    assert values["task"] == str(task) and values["data"] == str(tmp_path / "export")
    assert values["model"]["memory_slots"] == 5  # room for the task's K (the CPU default has 3)
    base = load_config_dict(TRAIN_CONFIGS_DIR / "_base_cpu.yaml")
    assert values["lr"] == base["lr"] and values["model"]["d_model"] == base["model"]["d_model"]
    (tmp_path / "moved").mkdir()
    path = _write(tmp_path / "moved" / "pick_place_train.yaml", values)
    config = load_train_config(path)  # no base to find: loads from anywhere
    assert config.load_task().name == "pick_place" and config.model.memory_slots == 5
    assert config.out == tmp_path / "run" and config.queries_per_tick == 3
    # One run for a new task: the RGB encoder trains in the warm-up, then the fusion from cached features.
    assert (config.stage1_epochs, config.encoder_epochs, config.stage2_epochs) == (12, 12, 20)
    assert not config.model.rgb_encoder.freeze and config.model.tactile_encoder.freeze and config.init_from is None
    from_template = init_config_dict("lamp_replacement", "d", "o", template="cpu_lamp_replacement",
                                     overrides={"batch_size": 4})
    assert from_template["task"] == "lamp_replacement" and from_template["queries_per_tick"] == 3
    assert from_template["batch_size"] == 4 and from_template["model"]["memory_slots"] == 3
    with pytest.raises(ConfigError, match="task 'nope' is neither a built-in task"):
        init_config_dict("nope", "d", "o")
    with pytest.raises(ConfigError, match=r"task file .*missing\.yaml does not exist"):
        init_config_dict(str(tmp_path / "missing.yaml"), "d", "o")


def test_selection_thresholds_are_validated_and_change_only_the_selection() -> None:
    from skillformer_core.tasks import builtin_task
    from skillformer_core.training.trainer import selection_task

    base = load_train_config(TRAIN_DIR / "cpu_lamp_replacement.yaml").to_dict()
    config = train_config_from_dict({**base, "selection_thresholds": {"twist bulb": 0.45}})
    assert config.selection_thresholds == {"twist bulb": 0.45}
    assert train_config_from_dict(config.to_dict()) == config
    for bad, match in (({"twist bulb": 0.0}, r"selection_thresholds\['twist bulb'\] must be a number in \(0"),
                       ({"twist bulb": 1.5}, "must be a number in"), ({"twist bulb": "high"}, "must be a number"),
                       ({"": 0.5}, "non-empty string"), ([0.5], "must be a mapping")):
        with pytest.raises(ConfigError, match=match):
            train_config_from_dict({**base, "selection_thresholds": bad})
    lamp = builtin_task("lamp_replacement")
    assert selection_task(lamp, {}) is lamp
    strict = selection_task(lamp, {"twist bulb": 0.45})
    assert strict.thresholds() == lamp.thresholds()[:-1] + (0.45,)
    assert strict.to_dict() | {"skills": None} == lamp.to_dict() | {"skills": None}  # tracker settings kept
    with pytest.raises(ConfigError, match=r"selection_thresholds names skill\(s\) \['twist cap'\]"):
        selection_task(lamp, {"twist cap": 0.45})
