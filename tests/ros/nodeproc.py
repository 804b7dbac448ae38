"""Run a node of this package as a real separate process for a test, and always stop it."""

from __future__ import annotations

import contextlib
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any, Iterator


def _param_args(params: dict[str, Any]) -> list[str]:
    args: list[str] = []
    for key, value in params.items():
        if isinstance(value, bool):
            value = "true" if value else "false"
        args += ["-p", f"{key}:={value}"]
    return args


@contextlib.contextmanager
def node_process(module: str, log_path: Path, params: dict[str, Any] | None = None,
                 params_file: Path | None = None, args: tuple[str, ...] = (),
                 params_files: tuple[Path, ...] = ()) -> Iterator[subprocess.Popen]:
    """``python -m module [args] --ros-args ...``; output to ``log_path``; SIGINT then kill at exit."""
    cmd = [sys.executable, "-m", module, *args, "--ros-args"]
    for path in ((params_file,) if params_file is not None else ()) + tuple(params_files):
        cmd += ["--params-file", str(path)]
    cmd += _param_args(params or {})
    log = open(log_path, "w")
    proc = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT)
    try:
        yield proc
    finally:
        if proc.poll() is None:
            proc.send_signal(signal.SIGINT)
            try:
                proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
        log.close()


def wait_for(predicate, timeout_s: float, spin=None, interval_s: float = 0.02) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if spin is not None:
            spin()
        else:
            time.sleep(interval_s)
        if predicate():
            return True
    return predicate()
