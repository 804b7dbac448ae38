"""``colcon build`` of skillformer_msgs and skillformer_ros in a workspace, as a lab with a ROS install does.

The workspace's ``src/`` links to ``msg_schemas/`` (skillformer_msgs, ament_cmake) and to the repository
(skillformer_ros, ament_python). The ROS prefix is this venv (the PyPI Jazzy wheels), made known the way
``source /opt/ros/jazzy/setup.bash`` does: AMENT_PREFIX_PATH and CMAKE_PREFIX_PATH. After ``source
install/setup.sh`` the interfaces and the tools come from the workspace, and the installed
``skillformer-bag`` runs.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

pytestmark = [pytest.mark.ros, pytest.mark.slow]

ROOT = Path(__file__).resolve().parents[2]


def test_colcon_builds_both_packages_in_a_workspace(tmp_path: Path) -> None:
    venv = Path(sys.prefix)
    colcon = venv / "bin" / "colcon"
    assert colcon.exists(), "colcon is installed by requirements-build.txt (make setup)"
    (tmp_path / "src").mkdir()
    (tmp_path / "src" / "skillformer_msgs").symlink_to(ROOT / "msg_schemas")
    (tmp_path / "src" / "skillformer_ros").symlink_to(ROOT)
    env = {**os.environ, "PATH": f"{venv / 'bin'}:{os.environ['PATH']}", "AMENT_PREFIX_PATH": str(venv),
           "CMAKE_PREFIX_PATH": str(venv)}
    build = subprocess.run(
        [str(colcon), "build", "--cmake-args", f"-DPython3_EXECUTABLE={sys.executable}", "-DBUILD_TESTING=OFF"],
        cwd=tmp_path, env=env, capture_output=True, text=True, timeout=900)
    assert build.returncode == 0, build.stdout[-3000:] + build.stderr[-3000:]
    assert "Finished <<< skillformer_msgs" in build.stdout and "Finished <<< skillformer_ros" in build.stdout
    check = ("import skillformer_msgs, skillformer_ros; from skillformer_msgs.msg import SkillProgress, "
             "SyncedObservation; print(skillformer_msgs.__file__); print(skillformer_ros.__file__)")
    script = f". install/setup.sh && {shlex_quote(sys.executable)} -c {shlex_quote(check)} && " \
             "install/skillformer_ros/bin/skillformer-bag info --help"
    run = subprocess.run(["bash", "-c", script], cwd=tmp_path, env=env, capture_output=True, text=True, timeout=300)
    assert run.returncode == 0, run.stdout + run.stderr
    msgs_file, ros_file = run.stdout.splitlines()[:2]
    assert msgs_file.startswith(str(tmp_path / "install" / "skillformer_msgs"))
    assert ros_file.startswith(str(tmp_path / "install" / "skillformer_ros"))
    assert "summarise a recording" in run.stdout or "skillformer-bag info" in run.stdout
    shutil.rmtree(tmp_path / "build", ignore_errors=True)


def shlex_quote(text: str) -> str:
    import shlex

    return shlex.quote(text)
