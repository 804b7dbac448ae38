"""Node configs: defaults, validation naming the field, and the shipped ROS params files."""

from __future__ import annotations

from pathlib import Path

import pytest

from skillformer_core.errors import ConfigError
from skillformer_core.live.node_config import InferNodeConfig, SyncNodeConfig, load_ros_params

CONFIG = Path(__file__).resolve().parents[3] / "config" / "nodes"


def test_shipped_params_files_load() -> None:
    sync = load_ros_params(CONFIG / "sync.yaml", "skillformer_sync", SyncNodeConfig)
    assert sync == SyncNodeConfig() and sync.slop_ns == 40_000_000
    infer = load_ros_params(CONFIG / "infer.yaml", "skillformer_infer", InferNodeConfig)
    # The task the checkpoint was trained on, and a checkpoint that ships (issue 15: it pointed at
    # artifacts/checkpoints/, which does not exist).
    assert infer.task == "" and infer.input_mode == "synced"
    checkpoint = CONFIG.parents[1] / infer.checkpoint
    assert infer.checkpoint == "checkpoints/cpu_lamp_replacement" and (checkpoint / "config.json").is_file()
    assert infer.sync_config().rgb_topic == infer.rgb_topic
    assert sync.min_interval_ns == (25_000_000, 10_000_000, 10_000_000)
    assert sync.max_lag_ns == (None, 30_000_000, 30_000_000)  # no camera bound: its lag is the driver's
    assert sync.reliabilities == ("reliable", "best_effort", "best_effort")  # realsense-ros is reliable


def test_in_process_synchronizer_gets_every_sync_setting() -> None:
    infer = InferNodeConfig(slop_ms=30.0, age_penalty=0.5, rgb_min_interval_ms=20.0, tactile_min_interval_ms=0.0,
                            rgb_reliability="best_effort", sync_policy="latest")
    sync = infer.sync_config()
    assert sync.reliabilities == ("best_effort", "best_effort", "best_effort")
    assert (sync.slop_ms, sync.age_penalty, sync.min_interval_ns) == (30.0, 0.5, (20_000_000, 0, 0))
    lagged = InferNodeConfig(rgb_max_lag_ms=50.0, tactile_max_lag_ms=0.0).sync_config().make_synchronizer()
    assert lagged._sync.config.max_lag_ns == (50_000_000, None, None)
    assert sync.make_synchronizer().policy == "latest" and SyncNodeConfig().make_synchronizer().policy == "approximate"


@pytest.mark.parametrize(
    "values, message",
    [
        ({"slop_ms": -1.0}, "slop_ms"),
        ({"rgb_topic": "camera"}, "rgb_topic must be an absolute topic"),
        ({"rgb_transport": "theora"}, "rgb_transport must be one of"),
        ({"queue_size": 0}, "queue_size"),
        ({"tactile_left_topic": "/camera/camera/color/image_raw"}, "three different topics"),
        ({"slop_ms": "40"}, "must be float"),
        ({"colour": 1}, "unknown parameter"),
        ({"tactile_min_interval_ms": -5.0}, "tactile_min_interval_ms must be in"),
        ({"rgb_max_lag_ms": 2000.0}, "rgb_max_lag_ms must be in"),
        ({"rgb_reliability": "sometimes"}, "rgb_reliability must be one of"),
        ({"sync_policy": "exact"}, "sync_policy must be one of"),
        ({"stale_after_s": 0.0}, "stale_after_s must be > 0"),
        ({"diagnostics_period_s": -1.0}, "diagnostics_period_s must be > 0"),
    ],
)
def test_sync_config_errors(values, message) -> None:
    with pytest.raises(ConfigError, match=message):
        SyncNodeConfig.from_mapping(values, source="test")


def test_infer_config_errors_and_coercion() -> None:
    assert InferNodeConfig.from_mapping({"stale_after_s": 1}).stale_after_s == 1.0  # int accepted for float
    with pytest.raises(ConfigError, match="input_mode"):
        InferNodeConfig.from_mapping({"input_mode": "magic"})
    with pytest.raises(ConfigError, match="device"):
        InferNodeConfig.from_mapping({"device": "tpu"})
    with pytest.raises(ConfigError, match="'num_threads' must be int, got True"):
        InferNodeConfig.from_mapping({"num_threads": True})
    # An unquoted `off` in a params file or `-p rate_adaptation:=off` arrives as YAML's boolean False.
    assert InferNodeConfig.from_mapping({"rate_adaptation": False}).rate_adaptation == "off"
    with pytest.raises(ConfigError, match="rate_adaptation must be one of"):
        InferNodeConfig.from_mapping({"rate_adaptation": True})  # "on" is no choice of it
    with pytest.raises(ConfigError, match="'task' must be str, got 5"):
        InferNodeConfig.from_mapping({"task": 5})


def test_in_process_release_timer_period() -> None:
    infer = InferNodeConfig(release_period_ms=5.0)
    assert infer.sync_config().release_period_ms == 5.0
    with pytest.raises(ConfigError, match="release_period_ms"):
        InferNodeConfig(release_period_ms=0.0)


def test_params_file_without_section(tmp_path) -> None:
    path = tmp_path / "p.yaml"
    path.write_text("other_node:\n  ros__parameters: {}\n")
    with pytest.raises(ConfigError, match="no 'skillformer_sync: ros__parameters:'"):
        load_ros_params(path, "skillformer_sync", SyncNodeConfig)


def test_engine_parameters() -> None:
    # Every field survives to_dict -> from_mapping, the engine fields included (set away from their defaults).
    changed = InferNodeConfig(engine="torch", onnx_cache_dir="/var/cache/skillformer", precision="mixed")
    assert InferNodeConfig.from_mapping(changed.to_dict()) == changed
    assert InferNodeConfig().engine == "onnxruntime" and InferNodeConfig().onnx_cache_dir == ""
    with pytest.raises(ConfigError, match="engine must be one of"):
        InferNodeConfig.from_mapping({"engine": "tensorrt"})
    with pytest.raises(ConfigError, match="need engine: torch"):
        InferNodeConfig.from_mapping({"device": "cuda"})  # onnxruntime (the default) runs on the CPU
    with pytest.raises(ConfigError, match="need engine: torch"):
        InferNodeConfig.from_mapping({"precision": "bf16"})
    from skillformer_core.engine import ENGINES
    from skillformer_core.live.node_config import _ENGINES

    assert _ENGINES == ENGINES  # the torch-free copy names the same engines
