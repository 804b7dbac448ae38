"""Launch files: validation errors name file and key; arguments, substitution and --set overrides."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest
import yaml

from skillformer_core.errors import ConfigError
from skillformer_core.live.launch_spec import (
    BagPlaySpec,
    ProcessSpec,
    apply_overrides,
    launch_spec_from_dict,
    load_launch_spec,
    substitute_arguments,
)
from skillformer_core.recordings.playback import PlaybackOptions

REPO = Path(__file__).resolve().parents[3]


def _doc(**extra: Any) -> dict[str, Any]:
    doc: dict[str, Any] = {
        "name": "demo",
        "arguments": {"bag": "bags/x", "rate": 1.0},
        "env": {"ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST", "ROS_DOMAIN_ID": 7},
        "processes": [
            {"name": "sync", "command": "skillformer-sync", "params_file": "config/nodes/sync.yaml",
             "params": {"slop_ms": 40, "rgb_topic": "/cam", "flags": [1, 2]}, "remap": {"/a": "/b"},
             "required": True},
            {"name": "player", "bag_play": {"bag": "${bag}", "rate": "${rate}", "loop": False,
                                            "remap": {"/cam": "/my/cam"}}, "exit_when_done": True},
        ],
    }
    doc.update(extra)
    return doc


def test_valid_document(tmp_path: Path) -> None:
    path = tmp_path / "demo.yaml"
    path.write_text(yaml.safe_dump(_doc()))
    spec = load_launch_spec(path)
    assert spec.name == "demo" and spec.source == str(path)
    assert spec.env == {"ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST", "ROS_DOMAIN_ID": "7"}
    sync = spec.process("sync")
    assert sync.kind == "command" and sync.required and not sync.respawn
    assert sync.params == {"slop_ms": 40, "rgb_topic": "/cam", "flags": [1, 2]}
    player = spec.process("player")
    assert player.kind == "bag_play" and player.exit_when_done
    assert player.bag_play == BagPlaySpec("bags/x", PlaybackOptions(rate=1.0, remap={"/cam": "/my/cam"}))
    assert (spec.sigint_timeout_s, spec.sigterm_timeout_s, spec.exit_grace_s) == (5.0, 5.0, 2.0)
    with pytest.raises(ConfigError, match="no process 'nope'"):
        spec.process("nope")


def test_shipped_example_is_valid() -> None:
    for path in sorted((REPO / "config" / "launch").glob("*.yaml")):
        spec = load_launch_spec(path)
        assert spec.processes, path


@pytest.mark.parametrize(
    ("mutate", "message"),
    [
        (lambda d: d.update(nmae="x"), r"demo.yaml: unknown key 'nmae'"),
        (lambda d: d["processes"][0].update(requierd=True), r"processes\[0\] \(sync\): unknown key 'requierd'"),
        (lambda d: d["processes"][1]["bag_play"].update(rat=2),
         r"processes\[1\] \(player\): bag_play: unknown key 'rat'"),
        (lambda d: d["processes"][1]["bag_play"].update(rate=-1), r"\(player\): bag_play: rate must be > 0"),
        (lambda d: d["processes"][1]["bag_play"].pop("bag"), r"bag_play needs a 'bag'"),
        (lambda d: d["processes"][0].update(module="skillformer_ros.sync_node"), r"exactly one of command, module"),
        (lambda d: d["processes"][0].pop("command"), r"exactly one of command, module, bag_play \(got none\)"),
        (lambda d: d["processes"][0].update(command="skillformer-sync --x"), r"command must be one executable"),
        (lambda d: d["processes"][0].update(required="yes"), r"'sync': required must be true or false"),
        (lambda d: d["processes"][0].update(respawn=True), r"respawn cannot be combined with required"),
        (lambda d: d["processes"][0].update(respawn_delay_s=-1), r"respawn_delay_s must be >= 0"),
        (lambda d: d["processes"][0]["params"].update({"bad name": 1}), r"'bad name' is not a valid ROS parameter"),
        (lambda d: d["processes"][0]["params"].update(nested={"a": 1}), r"params.nested must be a scalar"),
        (lambda d: d["processes"][0]["params"].update(mixed=[1, "a"]), r"params.mixed must be a scalar or a list"),
        (lambda d: d["processes"][0]["params"].update(empty=[]), r"params.empty is an empty list"),
        (lambda d: d["processes"][0].update(remap={"/a": "/b c"}), r"remap target must be a name"),
        (lambda d: d["processes"][0].update(args="--x"), r"args must be a list"),
        (lambda d: d["processes"][1].update(params={"a": 1}), r"bag_play process takes no params"),
        (lambda d: d["processes"][1].update(name="sync"), r"process name 'sync' is used twice"),
        (lambda d: d["processes"][1].update(name="my.player"), r"process name must match"),
        (lambda d: d.update(processes=[]), r"processes must be a non-empty list"),
        (lambda d: d.pop("name"), r"missing key 'name'"),
        (lambda d: d.update(env={"X": True}), r"env.X must be a string or a number"),
        (lambda d: d.update(sigint_timeout_s=0), r"sigint_timeout_s must be > 0"),
        (lambda d: d.update(exit_grace_s="1"), r"exit_grace_s must be a number"),
        (lambda d: d["processes"][1]["bag_play"].update(bag="${bgx}"), r"unknown argument \$\{bgx\}"),
        (lambda d: d.update(arguments={"a b": 1}), r"'a b' is not a valid argument name"),
    ],
)
def test_validation_errors_name_file_and_key(tmp_path: Path, mutate: Any, message: str) -> None:
    doc = _doc()
    mutate(doc)
    path = tmp_path / "demo.yaml"
    path.write_text(yaml.safe_dump(doc, allow_unicode=True))
    with pytest.raises(ConfigError, match=message) as info:
        load_launch_spec(path)
    assert str(path) in str(info.value)


def test_file_errors(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="Could not read launch file"):
        load_launch_spec(tmp_path / "missing.yaml")
    (tmp_path / "bad.yaml").write_text("name: [unclosed\n")
    with pytest.raises(ConfigError, match="not valid YAML"):
        load_launch_spec(tmp_path / "bad.yaml")
    (tmp_path / "list.yaml").write_text("- a\n- b\n")
    with pytest.raises(ConfigError, match="mapping at the top level"):
        load_launch_spec(tmp_path / "list.yaml")


def test_substitution_keeps_types_of_whole_references() -> None:
    args = {"bag": "bags/a", "rate": 2.5, "loop": True}
    value = {"x": "${rate}", "y": "${bag}/sub", "z": ["${loop}", "loop=${loop}"], "n": 3}
    assert substitute_arguments(value, args, "f") == {"x": 2.5, "y": "bags/a/sub", "z": [True, "loop=true"], "n": 3}
    with pytest.raises(ConfigError, match=r"f.y: unknown argument \$\{nope\}"):
        substitute_arguments({"y": "${nope}"}, args, "f")


def test_overrides_arguments_top_level_and_process_paths() -> None:
    spec = launch_spec_from_dict(
        _doc(),
        "demo.yaml",
        overrides=["bag=bags/other", "rate=2", "exit_grace_s=0.5", "sync.params.slop_ms=30",
                   "player.bag_play.loop=true", "env.ROS_DOMAIN_ID=9", "sync.respawn_delay_s=3"],
    )
    player = spec.process("player")
    assert player.bag_play is not None
    assert player.bag_play.bag == "bags/other"
    assert player.bag_play.options.rate == 2.0 and player.bag_play.options.loop is True
    assert spec.process("sync").params["slop_ms"] == 30
    assert spec.process("sync").respawn_delay_s == 3
    assert spec.exit_grace_s == 0.5 and spec.env["ROS_DOMAIN_ID"] == "9"
    assert spec.arguments["bag"] == "bags/other"


def test_override_creates_missing_mappings_and_does_not_mutate_input() -> None:
    doc = _doc()
    doc["processes"][0].pop("params")
    out = apply_overrides(doc, ["sync.params.slop_ms=25"], "f")
    assert out["processes"][0]["params"] == {"slop_ms": 25}
    assert "params" not in doc["processes"][0]


@pytest.mark.parametrize(
    ("override", "message"),
    [
        ("nope=1", r"'nope' is not a declared argument"),
        ("noequals", r"expects name=value"),
        ("ghost.params.x=1", r"'ghost' is neither a process"),
        ("sync.parms.x=1", r"unknown process key 'parms'"),
        ("sync..x=1", r"empty component"),
        ("sync.command.x=1", r"'command' is not a mapping"),
        ("rate=[unclosed", r"not valid YAML"),
    ],
)
def test_bad_overrides(override: str, message: str) -> None:
    with pytest.raises(ConfigError, match=message):
        launch_spec_from_dict(_doc(), "demo.yaml", overrides=[override])


def test_process_spec_direct_construction() -> None:
    proc = ProcessSpec(name="x", module="skillformer_ros.planner_example", args=("--json",))
    assert proc.kind == "module" and proc.args == ("--json",)
    with pytest.raises(ConfigError, match="module must be a dotted Python module name"):
        ProcessSpec(name="x", module="not a module")
