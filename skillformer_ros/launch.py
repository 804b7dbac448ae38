"""``skillformer-launch LAUNCH.yaml``: start, supervise and stop the processes of a session.

This platform has no ``ros2 launch``; this is the small part of it the project needs. The launch file
is validated data (:mod:`skillformer_core.live.launch_spec`); this module turns each process into a
command line, runs it, and supervises the set:

* Python entry points run with *this* interpreter (``python -c`` calling the console script's
  function, ``python -m`` for ``module:``), so a launch works without the venv on ``PATH``.
* Each child's stdout and stderr are merged and printed line by line as ``[name] line``.
* Children run in their own process groups, so a Ctrl-C in the terminal reaches only the launcher,
  which forwards exactly one SIGINT to every child (a second Ctrl-C escalates at once).
* Shutdown is SIGINT, then SIGTERM after ``sigint_timeout_s``, then SIGKILL after ``sigterm_timeout_s``.
* A ``required`` process ending ends the session; one that failed makes the launch exit 1. An
  ``exit_when_done`` process ending ends it after ``exit_grace_s``; ``respawn`` processes are restarted.

Exit status: 0 when the session ended normally (every required / exit_when_done process exited 0,
or ``--duration`` elapsed), 1 when one of them failed, 128 + signal when it was interrupted, 2 for
an invalid launch file.

::

    skillformer-launch config/launch/example.yaml --set bag=bags/lamp_replacement_0000 --duration 30
"""

from __future__ import annotations

import argparse
import importlib.metadata
import importlib.util
import os
import shlex
import shutil
import signal
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any, Sequence

from skillformer_core.errors import ConfigError, SkillformerError
from skillformer_core.live.launch_spec import LaunchSpec, ProcessSpec, load_launch_spec
from skillformer_core.live.node_config import load_driver_preset

from .cli.play_cmd import play_args
from .cli.stop_signals import stop_on_signals

__all__ = ["ros_param_value", "process_argv", "process_env", "check_launch_paths", "Launcher", "main"]

_POLL_S = 0.05
_KILL_WAIT_S = 5.0


def _yaml_scalar(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (int, float)):
        return repr(value)
    # Quoted, so that rcl's YAML parsing keeps "1", "true" or "" a string.
    return "'" + str(value).replace("'", "''") + "'"


def ros_param_value(value: Any) -> str:
    """``value`` as the right-hand side of ``-p name:=value`` (rcl parses it as YAML)."""
    if isinstance(value, list):
        return "[" + ", ".join(_yaml_scalar(v) for v in value) + "]"
    return _yaml_scalar(value)


def _entry_point(name: str) -> importlib.metadata.EntryPoint | None:
    matches = list(importlib.metadata.entry_points(group="console_scripts", name=name))
    return matches[0] if matches else None


def process_argv(proc: ProcessSpec, python: str = sys.executable) -> list[str]:
    """The command line of ``proc``; ConfigError when its command or module cannot be found."""
    where = f"process {proc.name!r}"
    if proc.bag_play is not None:
        argv = [python, "-m", "skillformer_ros.bag_cli", "play", proc.bag_play.bag, *play_args(proc.bag_play.options)]
    elif proc.module is not None:
        try:
            found = importlib.util.find_spec(proc.module)
        except (ImportError, ValueError):
            found = None
        if found is None:
            raise ConfigError(f"{where}: module {proc.module} is not importable with {python}")
        argv = [python, "-m", proc.module]
    else:
        assert proc.command is not None
        entry = _entry_point(proc.command) if "/" not in proc.command else None
        if entry is not None:
            # Run the console script's function with this interpreter (its generated wrapper would
            # use whatever python its shebang names, and needs the venv's bin/ on PATH).
            head = entry.attr.split(".")[0]
            code = (f"import sys; sys.argv[0] = {proc.command!r}; from {entry.module} import {head}; "
                    f"sys.exit({entry.attr}())")
            argv = [python, "-c", code]
        else:
            path = proc.command if "/" in proc.command else shutil.which(proc.command)
            if path is None or not os.access(path, os.X_OK) or os.path.isdir(path):
                raise ConfigError(f"{where}: command {proc.command!r} is neither a console script of an installed "
                                  "package nor an executable on PATH")
            argv = [path]
    argv += list(proc.args)
    ros_args: list[str] = []
    if proc.params_file is not None:
        ros_args += ["--params-file", proc.params_file]
    for preset in proc.drivers:
        ros_args += ["--params-file", preset]  # after the node's file: the preset's sensor inputs win
    for name, value in proc.params.items():
        ros_args += ["-p", f"{name}:={ros_param_value(value)}"]
    for source, target in proc.remap.items():
        ros_args += ["-r", f"{source}:={target}"]
    if ros_args:
        argv += ["--ros-args", *ros_args]
    return argv


def process_env(spec: LaunchSpec, proc: ProcessSpec, base: dict[str, str] | None = None) -> dict[str, str]:
    """Environment of ``proc``: ``base`` (this process's), the launch file's ``env``, the process's ``env``."""
    env = dict(os.environ if base is None else base)
    # Live, line-by-line output through the pipe: Python and rcutils would otherwise block-buffer it.
    env.setdefault("PYTHONUNBUFFERED", "1")
    env.setdefault("RCUTILS_LOGGING_BUFFERED_STREAM", "0")
    env.update(spec.env)
    env.update(proc.env)
    return env


#: Environment variables that name a DDS profile file: Fast DDS 2.x (Jazzy's rmw_fastrtps_cpp) and 3.x, and
#: Cyclone DDS (a ``file://`` URI or inline XML, checked only when it is a ``file://`` URI).
DDS_PROFILE_VARIABLES = ("FASTRTPS_DEFAULT_PROFILES_FILE", "FASTDDS_DEFAULT_PROFILES_FILE", "CYCLONEDDS_URI")


def check_launch_paths(spec: LaunchSpec, cwd: str | Path | None = None) -> None:
    """ConfigError unless every params_file, bag, driver preset and DDS profile file named in an ``env``
    exists (relative paths are taken from ``cwd``) and every preset is valid, before anything starts.

    A DDS profile that is not there would otherwise be skipped by the middleware with a log line, and the
    session would run on its default transports (camera frames over UDP fragments) without saying so."""
    root = Path.cwd() if cwd is None else Path(cwd)
    for where, env in (("env", spec.env), *((f"process {p.name!r}: env", p.env) for p in spec.processes)):
        for name in DDS_PROFILE_VARIABLES:
            value = env.get(name, "")
            path = value[len("file://"):] if value.startswith("file://") else value
            if name == "CYCLONEDDS_URI" and not value.startswith("file://"):
                continue
            if path and not (root / path).is_file():
                raise ConfigError(f"{spec.source}: {where}: {name} {value} does not exist "
                                  f"(relative paths are taken from {root})")
    for proc in spec.processes:
        for what, value in (("params_file", proc.params_file), ("bag_play.bag", proc.bag_play and proc.bag_play.bag),
                            *(("drivers", d) for d in proc.drivers)):
            if value and not (root / value).exists():
                raise ConfigError(f"{spec.source}: process {proc.name!r}: {what} {value} does not exist "
                                  f"(relative paths are taken from {root})")
        for preset in proc.drivers:
            try:
                load_driver_preset(root / preset)  # a typo in a preset fails the launch before anything starts
            except ConfigError as exc:
                raise ConfigError(f"{spec.source}: process {proc.name!r}: {exc}") from None


@dataclass
class _Child:
    spec: ProcessSpec
    argv: list[str]
    env: dict[str, str]
    popen: subprocess.Popen[bytes] | None = None
    starts: int = 0
    exit_code: int | None = None
    respawn_at: float | None = None
    #: how it ended: "exited", "stopped" (by the shutdown) or "killed"
    outcome: str = ""
    readers: list[threading.Thread] = field(default_factory=list)

    @property
    def running(self) -> bool:
        return self.popen is not None and self.exit_code is None


class Launcher:
    """Run a :class:`LaunchSpec` to completion; :meth:`run` returns the exit status."""

    def __init__(self, spec: LaunchSpec, *, python: str = sys.executable, duration_s: float | None = None,
                 out: IO[str] | None = None, cwd: str | Path | None = None) -> None:
        if duration_s is not None and not duration_s > 0:
            raise ConfigError(f"duration must be > 0 seconds, got {duration_s!r}")
        self.spec = spec
        self.duration_s = duration_s
        self._out = out if out is not None else sys.stdout
        self._cwd = None if cwd is None else str(cwd)
        check_launch_paths(spec, cwd)
        # Resolve every command line first: a typo fails the launch before any process started.
        self._children = [_Child(p, process_argv(p, python), process_env(spec, p)) for p in spec.processes]
        self._write_lock = threading.Lock()
        self._signals: list[int] = []
        self._failures: list[str] = []
        self._shutdown_reason: str | None = None
        self._done_deadline: float | None = None

    # -- output -------------------------------------------------------------------------------------
    def _print(self, name: str, text: str) -> None:
        with self._write_lock:
            self._out.write(f"[{name}] {text}\n")
            self._out.flush()

    def _pump(self, name: str, stream: IO[bytes]) -> None:
        for raw in iter(stream.readline, b""):
            self._print(name, raw.decode("utf-8", errors="replace").rstrip("\r\n"))
        stream.close()

    def commands(self) -> list[tuple[str, list[str]]]:
        """(name, argv) of every process, as they would be started."""
        return [(c.spec.name, list(c.argv)) for c in self._children]

    # -- process control ----------------------------------------------------------------------------
    def _start(self, child: _Child) -> None:
        child.exit_code, child.respawn_at, child.outcome = None, None, ""
        try:
            child.popen = subprocess.Popen(
                child.argv, env=child.env, cwd=self._cwd, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                stderr=subprocess.STDOUT, process_group=0,
            )
        except OSError as exc:
            child.popen, child.exit_code, child.outcome = None, 127, "exited"
            self._print("launch", f"could not start {child.spec.name}: {exc}")
            self._on_exit(child, time.monotonic())
            return
        child.starts += 1
        assert child.popen.stdout is not None
        reader = threading.Thread(target=self._pump, args=(child.spec.name, child.popen.stdout),
                                  name=f"launch-output-{child.spec.name}", daemon=True)
        reader.start()
        child.readers.append(reader)
        again = f" (start {child.starts})" if child.starts > 1 else ""
        self._print("launch", f"started {child.spec.name} [pid {child.popen.pid}]{again}: {shlex.join(child.argv)}")

    def _signal(self, child: _Child, signum: int) -> None:
        if child.running:
            assert child.popen is not None
            try:
                os.killpg(child.popen.pid, signum)  # the whole group: a child's own children stop too
            except ProcessLookupError:
                pass

    def _poll(self, child: _Child) -> bool:
        """Record the exit of a running child; True when it has just exited."""
        if not child.running:
            return False
        assert child.popen is not None
        code = child.popen.poll()
        if code is None:
            return False
        child.exit_code = code
        return True

    @staticmethod
    def _describe(code: int) -> str:
        if code < 0:
            try:
                return f"killed by {signal.Signals(-code).name}"
            except ValueError:
                return f"killed by signal {-code}"
        return f"exited with code {code}"

    def _begin_shutdown(self, reason: str) -> None:
        if self._shutdown_reason is None:
            self._shutdown_reason = reason

    def _on_exit(self, child: _Child, now: float) -> None:
        proc, code = child.spec, child.exit_code
        assert code is not None
        child.outcome = "exited"
        self._print("launch", f"{proc.name} {self._describe(code)}")
        if proc.required or proc.exit_when_done:
            if code != 0:
                self._failures.append(f"{proc.name} {self._describe(code)}")
            if proc.required:
                self._begin_shutdown(f"required process {proc.name} {self._describe(code)}")
            else:
                deadline = now + self.spec.exit_grace_s
                self._done_deadline = deadline if self._done_deadline is None else min(self._done_deadline, deadline)
        elif proc.respawn:
            child.respawn_at = now + proc.respawn_delay_s
            self._print("launch", f"restarting {proc.name} in {proc.respawn_delay_s:g} s")

    def _on_signal(self, signum: int) -> None:
        self._signals.append(signum)

    def run(self) -> int:
        """Start everything, supervise until the session ends, shut down; the exit status."""
        t0 = time.monotonic()
        with stop_on_signals(self._on_signal):
            for child in self._children:
                if self._signals or self._shutdown_reason:
                    break
                self._start(child)
            while self._shutdown_reason is None:
                now = time.monotonic()
                for child in self._children:
                    if self._poll(child):
                        self._on_exit(child, now)
                    elif child.respawn_at is not None and now >= child.respawn_at:
                        self._start(child)
                if self._signals:
                    self._begin_shutdown(f"received {signal.Signals(self._signals[0]).name}")
                elif self.duration_s is not None and now - t0 >= self.duration_s:
                    self._begin_shutdown(f"duration of {self.duration_s:g} s elapsed")
                elif self._done_deadline is not None and now >= self._done_deadline:
                    self._begin_shutdown("an exit_when_done process finished")
                elif not any(c.running or c.respawn_at is not None for c in self._children):
                    self._begin_shutdown("every process exited")
                else:
                    time.sleep(_POLL_S)
            self._print("launch", f"shutting down: {self._shutdown_reason}")
            self._shutdown()
        for child in self._children:
            for reader in child.readers:
                reader.join(timeout=2.0)  # a detached grandchild may hold the pipe open: do not hang
        self._print_summary()
        if self._failures:
            return 1
        if self._signals:
            return 128 + self._signals[0]
        return 0

    def _shutdown(self) -> None:
        stages = ((signal.SIGINT, self.spec.sigint_timeout_s), (signal.SIGTERM, self.spec.sigterm_timeout_s),
                  (signal.SIGKILL, _KILL_WAIT_S))
        for signum, timeout_s in stages:
            alive = [c for c in self._children if c.running]
            if not alive:
                return
            if signum != signal.SIGINT:
                self._print("launch", f"sending {signum.name} to {', '.join(c.spec.name for c in alive)}")
            for child in alive:
                self._signal(child, signum)
            deadline = time.monotonic() + timeout_s
            signals_before = len(self._signals)
            # Another Ctrl-C while waiting skips to the next, harsher stage.
            while time.monotonic() < deadline and len(self._signals) == signals_before:
                pending = False
                for child in alive:
                    if self._poll(child):
                        child.outcome = "stopped" if signum == signal.SIGINT else "killed"
                    pending = pending or child.running
                if not pending:
                    break
                time.sleep(_POLL_S)

    def _print_summary(self) -> None:
        for child in self._children:
            if child.starts == 0 and child.exit_code is None:
                state = "not started"
            elif child.exit_code is None:
                state = "still running (could not be stopped)"
            else:
                how = {"stopped": "stopped by the shutdown", "killed": "had to be killed"}.get(child.outcome, "")
                state = f"{self._describe(child.exit_code)}" + (f", {how}" if how else "")
            restarts = f", started {child.starts} times" if child.starts > 1 else ""
            self._print("launch", f"summary: {child.spec.name}: {state}{restarts}")
        if self._failures:
            self._print("launch", f"FAILED: {'; '.join(self._failures)}")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="skillformer-launch", description=__doc__.splitlines()[0].replace("``", ""))
    parser.add_argument("launch_file", type=Path, help="launch YAML (see skillformer_core/live/launch_spec.py)")
    parser.add_argument("--set", nargs="+", action="extend", default=[], metavar="NAME=VALUE",
                        help="override a launch argument (bag=...) or a key (sync.params.slop_ms=30)")
    parser.add_argument("--duration", type=float, default=None, metavar="S", help="stop everything after S seconds")
    parser.add_argument("--dry-run", action="store_true", help="print the command lines and exit")
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        spec = load_launch_spec(args.launch_file, args.set)
        launcher = Launcher(spec, duration_s=args.duration)
    except SkillformerError as exc:
        print(f"skillformer-launch: error: {exc}", file=sys.stderr)
        return 2
    if args.dry_run:
        for name, command in launcher.commands():
            print(f"{name}: {shlex.join(command)}")
        return 0
    return launcher.run()


if __name__ == "__main__":
    sys.exit(main())
