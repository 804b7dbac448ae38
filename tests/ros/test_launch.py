"""skillformer-launch: command lines, supervision, signal forwarding, clean shutdown, exit status."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import pytest
import yaml

from skillformer_core.errors import ConfigError
from skillformer_core.live.launch_spec import BagPlaySpec, LaunchSpec, ProcessSpec, launch_spec_from_dict
from skillformer_core.recordings.playback import PlaybackOptions
from skillformer_ros.launch import Launcher, check_launch_paths, process_argv, process_env, ros_param_value

REPO = Path(__file__).resolve().parents[2]
PY = sys.executable

# One small program, several behaviours; every line is flushed so the launcher can prefix it live.
CHILD = r'''
import os, signal, sys, time
name, mode = sys.argv[1], sys.argv[2]
def say(text): print(f"{name} {text}", flush=True)
if mode == "serve":
    stop = []
    signal.signal(signal.SIGINT, lambda *_: stop.append(1))
    say(f"ready var={os.environ.get('LAUNCH_TEST_VAR')} local={os.environ.get('LOCAL_VAR')}")
    while not stop:
        time.sleep(0.01)
    say(f"got SIGINT x{len(stop)}")
    time.sleep(0.05)
    say(f"signals={len(stop)}")
elif mode == "stubborn":
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    say("ready")
    while True:
        time.sleep(0.05)
elif mode == "fail":
    time.sleep(0.3)
    say("failing")
    sys.exit(3)
elif mode == "finish":
    time.sleep(0.3)
    say("done")
elif mode == "blip":
    say("blip")
'''


@pytest.fixture()
def child(tmp_path: Path) -> Path:
    path = tmp_path / "child.py"
    path.write_text(CHILD)
    return path


def _proc(name: str, child: Path, mode: str, **extra: Any) -> dict[str, Any]:
    return {"name": name, "command": PY, "args": [str(child), name, mode], **extra}


def _write(tmp_path: Path, processes: list[dict[str, Any]], **top: Any) -> Path:
    doc = {"name": "test", "env": {"LAUNCH_TEST_VAR": "from-launch"}, "sigint_timeout_s": 3.0,
           "sigterm_timeout_s": 3.0, "processes": processes, **top}
    path = tmp_path / "launch.yaml"
    path.write_text(yaml.safe_dump(doc))
    return path


def _launch(path: Path, *extra: str, timeout_s: float = 20.0) -> subprocess.CompletedProcess[str]:
    return subprocess.run([PY, "-m", "skillformer_ros.launch", str(path), *extra], capture_output=True, text=True,
                          timeout=timeout_s)


# -- command lines ----------------------------------------------------------------------------------


def test_ros_param_values_parse_back_as_their_type() -> None:
    assert ros_param_value(True) == "true"
    assert ros_param_value(40) == "40" and ros_param_value(0.5) == "0.5"
    assert ros_param_value("1") == "'1'"  # stays a string for rcl's YAML parsing
    assert ros_param_value("it's") == "'it''s'"
    assert ros_param_value([1, 2]) == "[1, 2]" and ros_param_value(["a", "b"]) == "['a', 'b']"


def test_process_argv() -> None:
    console = ProcessSpec(name="planner", command="skillformer-planner-example", args=("--json",),
                          params_file="config/nodes/sync.yaml", params={"slop_ms": 40, "name": "x"},
                          remap={"/skill_progress": "/p"})
    argv = process_argv(console, python="/venv/bin/python")
    assert argv[:2] == ["/venv/bin/python", "-c"]
    assert "from skillformer_ros.planner_example import main" in argv[2] and "sys.exit(main())" in argv[2]
    assert argv[3:] == ["--json", "--ros-args", "--params-file", "config/nodes/sync.yaml", "-p", "slop_ms:=40",
                        "-p", "name:='x'", "-r", "/skill_progress:=/p"]
    module = ProcessSpec(name="m", module="skillformer_ros.planner_example")
    assert process_argv(module, python="py") == ["py", "-m", "skillformer_ros.planner_example"]
    play = ProcessSpec(name="p", bag_play=BagPlaySpec("bags/b", PlaybackOptions(rate=2.0, loop=True,
                                                                                remap={"/a": "/b"})))
    assert process_argv(play, python="py") == ["py", "-m", "skillformer_ros.bag_cli", "play", "bags/b", "--rate", "2.0",
                                               "--loop", "--remap", "/a:=/b"]
    assert process_argv(ProcessSpec(name="e", command=PY), python="py") == [PY]
    with pytest.raises(ConfigError, match="process 'x': command 'no-such-tool-here' is neither"):
        process_argv(ProcessSpec(name="x", command="no-such-tool-here"))
    with pytest.raises(ConfigError, match="process 'x': module skillformer_ros.nope is not importable"):
        process_argv(ProcessSpec(name="x", module="skillformer_ros.nope"))


def test_play_args_round_trip_through_the_play_parser() -> None:
    import argparse

    from skillformer_ros.cli import play_cmd

    options = PlaybackOptions(rate=0.5, loop=True, start_offset_s=1.5, topics=("/a", "/b"),
                              remap={"/a": "/x", "/b": "/y"}, qos_reliability="best_effort", qos_depth=3,
                              clock_hz=40.0, delay_s=0.2, wait_for_subscribers=2, wait_timeout_s=4.0,
                              wait_for_topics={"/skillformer/synced_observation": 1, "/other": 3},
                              flush_timeout_s=0.5,
                              loop_gap_s=0.1)
    parser = argparse.ArgumentParser()
    play_cmd.add_parser(parser.add_subparsers())
    args = parser.parse_args(["play", "bag", *play_cmd.play_args(options)])
    assert play_cmd.options_from_args(args) == options
    assert play_cmd.play_args(PlaybackOptions()) == []


def test_env_layers() -> None:
    spec = LaunchSpec("t", (ProcessSpec(name="a", command=PY, env={"B": "proc"}),), env={"A": "launch", "B": "launch"})
    env = process_env(spec, spec.processes[0], base={"A": "base", "PATH": "/bin"})
    assert env["A"] == "launch" and env["B"] == "proc" and env["PATH"] == "/bin"
    assert env["PYTHONUNBUFFERED"] == "1"


def test_missing_paths_fail_before_anything_starts(tmp_path: Path) -> None:
    spec = launch_spec_from_dict({"name": "t", "processes": [
        {"name": "p", "bag_play": {"bag": "nope/bag"}},
    ]}, "t.yaml")
    with pytest.raises(ConfigError, match=r"t.yaml: process 'p': bag_play.bag nope/bag does not exist"):
        check_launch_paths(spec, tmp_path)
    with pytest.raises(ConfigError, match="params_file missing.yaml does not exist"):
        Launcher(LaunchSpec("t", (ProcessSpec(name="a", command=PY, params_file="missing.yaml"),)), cwd=tmp_path)


def test_invalid_file_exits_2(tmp_path: Path) -> None:
    path = tmp_path / "bad.yaml"
    path.write_text("name: t\nprocesses: [{name: a, comand: x}]\n")
    result = _launch(path)
    assert result.returncode == 2
    assert "unknown key 'comand'" in result.stderr and str(path) in result.stderr


# -- supervision ------------------------------------------------------------------------------------


def test_duration_stops_everything_cleanly_with_prefixed_output(tmp_path: Path, child: Path) -> None:
    path = _write(tmp_path, [_proc("a", child, "serve", env={"LOCAL_VAR": "only-a"}), _proc("b", child, "serve")])
    result = _launch(path, "--duration", "1.5")
    out = result.stdout
    assert result.returncode == 0, out + result.stderr
    assert "[a] a ready var=from-launch local=only-a" in out
    assert "[b] b ready var=from-launch local=None" in out
    assert "[launch] shutting down: duration of 1.5 s elapsed" in out
    for name in ("a", "b"):
        assert f"[{name}] {name} got SIGINT x1" in out
        assert f"[launch] summary: {name}: exited with code 0, stopped by the shutdown" in out


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM])
def test_signal_is_forwarded_once_to_every_child(tmp_path: Path, child: Path, signum: int) -> None:
    path = _write(tmp_path, [_proc("a", child, "serve"), _proc("b", child, "serve")])
    proc = subprocess.Popen([PY, "-m", "skillformer_ros.launch", str(path)], stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True)
    assert proc.stdout is not None
    lines: list[str] = []
    deadline = time.monotonic() + 15
    while sum("ready" in line for line in lines) < 2 and time.monotonic() < deadline:
        lines.append(proc.stdout.readline())
    proc.send_signal(signum)
    rest, _ = proc.communicate(timeout=15)
    out = "".join(lines) + rest
    assert proc.returncode == 128 + signum, out
    assert f"[launch] shutting down: received {signal.Signals(signum).name}" in out
    # Either signal starts the same shutdown (children get SIGINT first). Children live in their own
    # process groups: they get the launcher's one SIGINT, never a second copy from the terminal.
    assert "[a] a signals=1" in out and "[b] b signals=1" in out


def test_stubborn_process_is_escalated_to_sigterm(tmp_path: Path, child: Path) -> None:
    path = _write(tmp_path, [_proc("stub", child, "stubborn"), _proc("a", child, "serve")], sigint_timeout_s=0.5)
    t0 = time.monotonic()
    result = _launch(path, "--duration", "1")
    out = result.stdout
    assert result.returncode == 0, out
    assert "[launch] sending SIGTERM to stub" in out
    assert "[launch] summary: stub: killed by SIGTERM, had to be killed" in out
    assert "[launch] summary: a: exited with code 0, stopped by the shutdown" in out
    assert time.monotonic() - t0 < 10


def test_required_process_failure_fails_the_launch(tmp_path: Path, child: Path) -> None:
    path = _write(tmp_path, [_proc("bad", child, "fail", required=True), _proc("a", child, "serve")])
    result = _launch(path)
    out = result.stdout
    assert result.returncode == 1, out
    assert "[bad] bad failing" in out
    assert "[launch] shutting down: required process bad exited with code 3" in out
    assert "[a] a got SIGINT x1" in out
    assert "[launch] FAILED: bad exited with code 3" in out


def test_exit_when_done_ends_the_session_after_the_grace_period(tmp_path: Path, child: Path) -> None:
    path = _write(tmp_path, [_proc("job", child, "finish", exit_when_done=True), _proc("a", child, "serve")],
                  exit_grace_s=0.2)
    result = _launch(path)
    out = result.stdout
    assert result.returncode == 0, out
    assert out.index("[job] job done") < out.index("[launch] shutting down: an exit_when_done process finished")
    assert "[a] a got SIGINT x1" in out


def test_respawn_restarts_until_shutdown(tmp_path: Path, child: Path) -> None:
    path = _write(tmp_path, [_proc("blip", child, "blip", respawn=True, respawn_delay_s=0.2),
                             _proc("a", child, "serve")])
    result = _launch(path, "--duration", "2")
    out = result.stdout
    assert result.returncode == 0, out
    starts = out.count("[launch] started blip [pid")
    assert out.count("[blip] blip blip") >= 3, out  # the last start may be stopped before it prints
    assert f"started {starts} times" in out


def test_set_override_reaches_the_process(tmp_path: Path, child: Path) -> None:
    path = _write(tmp_path, [_proc("a", child, "serve", env={"LOCAL_VAR": "${who}"})], arguments={"who": "default"})
    result = _launch(path, "--duration", "1", "--set", "who=overridden")
    assert "[a] a ready var=from-launch local=overridden" in result.stdout, result.stdout


# -- end to end: a launch file that plays a bag to the planner example ------------------------------


@pytest.mark.ros
def test_launch_plays_a_bag_to_the_planner_example(tmp_path: Path) -> None:
    pytest.importorskip("rclpy")
    from rclpy.serialization import serialize_message

    from skillformer_core.bag import BagWriter
    from skillformer_msgs.msg import SkillProgress

    bag = tmp_path / "progress_bag"
    with BagWriter(bag) as writer:
        writer.register_msg_dir(REPO / "msg_schemas" / "msg", "skillformer_msgs")
        for i in range(6):
            msg = SkillProgress(task="lamp_replacement", tick=i, skill_names=["reach bulb", "grasp bulb"],
                                progress=[i / 5, 0.0], active_skill="reach bulb", active_skill_index=0)
            msg.header.stamp.sec = 100 + i
            writer.write_raw("/recorded/progress", "skillformer_msgs/msg/SkillProgress", serialize_message(msg),
                             1_000_000_000 * (100 + i) // 10)
    path = _write(tmp_path, [
        {"name": "planner", "module": "skillformer_ros.planner_example",
         "args": ["--json", "--count", "6", "--timeout", "20", "--progress-topic", "/planner/progress"],
         "required": True},
        {"name": "player", "bag_play": {"bag": str(bag), "rate": 2.0, "wait_for_subscribers": 1,
                                        "remap": {"/recorded/progress": "/planner/progress"}}},
    ])
    result = _launch(path, timeout_s=40)
    out = result.stdout
    assert result.returncode == 0, out
    records = [json.loads(line.split("] ", 1)[1]) for line in out.splitlines() if line.startswith("[planner] {")]
    assert [r["tick"] for r in records] == list(range(6))
    assert records[5]["progress"] == pytest.approx([1.0, 0.0])
    assert "[launch] shutting down: required process planner exited with code 0" in out


def test_driver_presets_follow_the_params_file_and_are_checked_before_start(tmp_path: Path) -> None:
    root = Path(__file__).resolve().parents[2]
    from skillformer_core.live.launch_spec import load_launch_spec

    spec = load_launch_spec(root / "config/launch/robot.yaml",
                            ["drivers=[config/drivers/realsense_ros.yaml, config/drivers/gsrobotics.yaml]"])
    sync = next(p for p in spec.processes if p.name == "sync")
    assert sync.drivers == ("config/drivers/realsense_ros.yaml", "config/drivers/gsrobotics.yaml")
    argv = process_argv(sync)
    ros = argv[argv.index("--ros-args") + 1:]
    assert ros == ["--params-file", "config/nodes/sync.yaml", "--params-file", "config/drivers/realsense_ros.yaml",
                   "--params-file", "config/drivers/gsrobotics.yaml"]
    check_launch_paths(spec, root)  # the shipped presets are valid
    bad = tmp_path / "bad.yaml"
    bad.write_text("/**:\n  ros__parameters:\n    tactile_left_topic: /gsmini_rawimg_0\n    checkpoint: x\n")
    spec = launch_spec_from_dict({"name": "t", "processes": [
        {"name": "sync", "command": "skillformer-sync", "drivers": str(bad)}]}, "t.yaml")
    with pytest.raises(ConfigError, match=r"a driver preset sets only sensor inputs; not \['checkpoint'\]"):
        check_launch_paths(spec, tmp_path)


def test_a_dds_profile_named_in_env_must_exist_and_the_shipped_launch_files_name_theirs(tmp_path: Path) -> None:
    root = Path(__file__).resolve().parents[2]
    from skillformer_core.live.launch_spec import load_launch_spec

    for name in ("robot.yaml", "record_synced.yaml"):
        spec = load_launch_spec(root / "config/launch" / name)
        assert spec.env["FASTRTPS_DEFAULT_PROFILES_FILE"] == "config/dds/fastdds_large_frames.xml"
        check_launch_paths(spec, root)
    spec = load_launch_spec(root / "config/launch/robot.yaml", ["env.FASTRTPS_DEFAULT_PROFILES_FILE=nope.xml"])
    with pytest.raises(ConfigError, match=r"env: FASTRTPS_DEFAULT_PROFILES_FILE nope.xml does not exist"):
        check_launch_paths(spec, root)
    spec = launch_spec_from_dict({"name": "t", "processes": [
        {"name": "p", "command": PY, "env": {"CYCLONEDDS_URI": "file://missing/cyclone.xml"}}]}, "t.yaml")
    with pytest.raises(ConfigError, match=r"process 'p': env: CYCLONEDDS_URI file://missing/cyclone.xml does not"):
        check_launch_paths(spec, tmp_path)
    inline = launch_spec_from_dict({"name": "t", "processes": [
        {"name": "p", "command": PY, "env": {"CYCLONEDDS_URI": "<CycloneDDS><Domain/></CycloneDDS>"}}]}, "t.yaml")
    check_launch_paths(inline, tmp_path)  # inline XML is the middleware's to read


def test_the_large_frame_profile_is_valid_fast_dds_xml() -> None:
    import xml.etree.ElementTree as ET

    root = Path(__file__).resolve().parents[2]
    ns = {"f": "http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles"}
    doc = ET.parse(root / "config/dds/fastdds_large_frames.xml").getroot()
    shm = [t for t in doc.iterfind("f:transport_descriptors/f:transport_descriptor", ns) if t.findtext("f:type", None, ns) == "SHM"]
    assert len(shm) == 1
    # A D455 640x480 rgb8 frame and a synchronized set (that frame and two 320x240 GelSight frames) fit, several times.
    assert int(shm[0].findtext("f:segment_size", None, ns)) >= 4 * (640 * 480 * 3 + 2 * 320 * 240 * 3)
    participant = doc.find("f:participant", ns)
    assert participant.get("is_default_profile") == "true"
    used = [e.text for e in participant.iterfind("f:rtps/f:userTransports/f:transport_id", ns)]
    assert shm[0].findtext("f:transport_id", None, ns) in used and len(used) == 2  # and UDPv4 for other hosts
    assert participant.findtext("f:rtps/f:useBuiltinTransports", None, ns) == "false"
