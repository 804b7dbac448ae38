"""skillformer_core must stay free of ROS: importing every module leaves no rclpy / *_msgs in sys.modules."""

from __future__ import annotations

import json
import pkgutil
import subprocess
import sys

import skillformer_core

ROS_PREFIXES = ("rclpy", "rosidl", "rmw", "builtin_interfaces", "std_msgs", "sensor_msgs",
                "diagnostic_msgs", "skillformer_msgs")


def _all_core_modules() -> list[str]:
    return sorted(m.name for m in pkgutil.walk_packages(skillformer_core.__path__, "skillformer_core."))


def test_core_modules_are_discovered() -> None:
    modules = _all_core_modules()
    assert "skillformer_core.tasks" in modules and "skillformer_core.recordings.annotations" in modules


def test_importing_all_of_core_loads_no_ros_module() -> None:
    # A fresh interpreter: this test process may already have rclpy loaded by other tests.
    code = (
        "import importlib, json, sys\n"
        f"mods = {_all_core_modules()!r}\n"
        "for m in mods: importlib.import_module(m)\n"
        "print(json.dumps(sorted(sys.modules)))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    loaded = json.loads(out.strip().splitlines()[-1])
    offending = [m for m in loaded if m.split(".")[0] in ROS_PREFIXES or m.split(".")[0].endswith("_msgs")]
    assert offending == [], f"skillformer_core pulled in ROS modules: {offending[:10]}"
