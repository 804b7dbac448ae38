"""Launch files as validated data: which processes a session runs and how they end (no ROS).

``skillformer-launch`` (:mod:`skillformer_ros.launch`) starts, supervises and stops the processes
described here; ``ros2 launch`` does not exist on this platform. A launch file is YAML::

    name: demo
    arguments:                      # launch arguments with defaults; `--set bag=...` overrides them
      bag: bags/lamp_replacement_0000
      rate: 1.0
    env: {ROS_AUTOMATIC_DISCOVERY_RANGE: LOCALHOST}   # for every process
    sigint_timeout_s: 5.0           # shutdown: SIGINT, wait this long, SIGTERM, wait, SIGKILL
    sigterm_timeout_s: 5.0
    exit_grace_s: 2.0               # after an exit_when_done process ends, before the shutdown begins
    processes:
      - name: sync
        command: skillformer-sync   # a console script (run with this interpreter), or an executable
        params_file: config/nodes/sync.yaml   # -> --ros-args --params-file config/nodes/sync.yaml
        drivers: [config/drivers/realsense_ros.yaml, config/drivers/gsrobotics.yaml]   # driver presets:
                                              # more --params-file after params_file (a string or a list)
        params: {slop_ms: 40}                 # -> -p slop_ms:=40
        remap: {/camera/camera/color/image_raw: /my/cam}   # -> -r /camera/...:=/my/cam
        required: true              # its exit ends the session (non-zero exit code -> launch fails)
      - name: infer
        module: skillformer_ros.infer_node    # python -m skillformer_ros.infer_node
        args: [--some-flag]
        respawn: true               # restarted respawn_delay_s after it exits
      - name: player
        bag_play: {bag: "${bag}", rate: "${rate}", loop: false}   # skillformer-bag play; any play option
        exit_when_done: true        # the session ends exit_grace_s after the playback finished

``${name}`` in a string is replaced by the launch argument ``name``; a string that is exactly
``${name}`` takes the argument's value with its type (``rate: "${rate}"`` stays a float). Unknown keys,
unknown arguments and wrong types are :class:`ConfigError` naming the file and the key.

``--set`` overrides (``name=value``, the value parsed as YAML) address a launch argument (``bag=...``),
a top-level field (``exit_grace_s=1``), or a key path under a process or a top-level mapping
(``sync.params.slop_ms=30``, ``player.bag_play.rate=2``, ``env.ROS_DOMAIN_ID=7``).
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any, Iterable, Mapping, Union

import yaml

from ..errors import ConfigError
from ..recordings.playback import PlaybackOptions

__all__ = [
    "Scalar",
    "BagPlaySpec",
    "ProcessSpec",
    "LaunchSpec",
    "load_launch_spec",
    "launch_spec_from_dict",
    "apply_overrides",
    "substitute_arguments",
]

Scalar = Union[str, int, float, bool]

_PROCESS_NAME_RE = re.compile(r"^[A-Za-z][A-Za-z0-9_-]*$")
_MODULE_RE = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*(\.[A-Za-z_][A-Za-z0-9_]*)*$")
_PARAM_NAME_RE = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*(\.[A-Za-z_][A-Za-z0-9_]*)*$")
_ARG_NAME_RE = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*$")
_ENV_NAME_RE = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*$")
_SUBST_RE = re.compile(r"\$\{([^}]*)\}")

_TOP_KEYS = ("name", "arguments", "env", "sigint_timeout_s", "sigterm_timeout_s", "exit_grace_s", "processes")
_TOP_SCALARS = ("name", "sigint_timeout_s", "sigterm_timeout_s", "exit_grace_s")
_PROCESS_KEYS = ("name", "command", "module", "bag_play", "args", "params_file", "drivers", "params", "remap", "env",
                 "required", "respawn", "respawn_delay_s", "exit_when_done")
_PLAYBACK_KEYS = tuple(f.name for f in fields(PlaybackOptions))
_BAG_PLAY_KEYS = ("bag",) + _PLAYBACK_KEYS


def _is_scalar(value: Any) -> bool:
    return isinstance(value, (str, int, float, bool)) and not (isinstance(value, float) and not math.isfinite(value))


def _check_keys(where: str, mapping: Mapping[str, Any], known: Iterable[str]) -> None:
    known = tuple(known)
    for key in mapping:
        if key not in known:
            raise ConfigError(f"{where}: unknown key {key!r} (known: {', '.join(known)})")


def _mapping(where: str, key: str, value: Any) -> dict[str, Any]:
    if value is None:
        return {}
    if not isinstance(value, Mapping) or not all(isinstance(k, str) for k in value):
        raise ConfigError(f"{where}: {key} must be a mapping with string keys, got {value!r}")
    return dict(value)


def _bool(where: str, key: str, value: Any) -> bool:
    if not isinstance(value, bool):
        raise ConfigError(f"{where}: {key} must be true or false, got {value!r}")
    return value


def _seconds(where: str, key: str, value: Any, positive: bool) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ConfigError(f"{where}: {key} must be a number of seconds, got {value!r}")
    if value < 0 or (positive and value == 0):
        raise ConfigError(f"{where}: {key} must be {'> 0' if positive else '>= 0'}, got {value!r}")
    return float(value)


def _string(where: str, key: str, value: Any) -> str:
    if not isinstance(value, str) or not value.strip():
        raise ConfigError(f"{where}: {key} must be a non-empty string, got {value!r}")
    return value


def _env(where: str, value: Any) -> dict[str, str]:
    env: dict[str, str] = {}
    for name, val in _mapping(where, "env", value).items():
        if not _ENV_NAME_RE.match(name):
            raise ConfigError(f"{where}: env: {name!r} is not a valid environment variable name")
        if isinstance(val, bool) or not _is_scalar(val):
            # true/false has no single spelling in the environment: make the file say which one.
            raise ConfigError(f"{where}: env.{name} must be a string or a number (quote it), got {val!r}")
        env[name] = str(val)
    return env


def _drivers(where: str, value: Any) -> tuple[str, ...]:
    """``drivers:`` as a tuple of preset paths: one path, a list of them, or nothing ("" / null / [])."""
    if value is None or value == "":
        return ()
    items = value if isinstance(value, list) else [value]
    if not all(isinstance(v, str) for v in items):
        raise ConfigError(f"{where}: drivers must be a driver preset path or a list of them, got {value!r}")
    return tuple(v for v in items if v)


@dataclass(frozen=True)
class BagPlaySpec:
    """A ``skillformer-bag play`` process: the bag and the playback options."""

    bag: str
    options: PlaybackOptions = field(default_factory=PlaybackOptions)

    @classmethod
    def from_mapping(cls, where: str, value: Any) -> "BagPlaySpec":
        raw = _mapping(where, "bag_play", value)
        _check_keys(f"{where}: bag_play", raw, _BAG_PLAY_KEYS)
        if "bag" not in raw:
            raise ConfigError(f"{where}: bag_play needs a 'bag' (the rosbag2 directory to play)")
        bag = _string(f"{where}: bag_play", "bag", raw.pop("bag"))
        try:
            options = PlaybackOptions(**raw)
        except ConfigError as exc:
            raise ConfigError(f"{where}: bag_play: {exc}") from None
        except TypeError as exc:  # e.g. remap given as a number
            raise ConfigError(f"{where}: bag_play: {exc}") from None
        return cls(bag, options)


@dataclass(frozen=True)
class ProcessSpec:
    """One supervised process. Exactly one of ``command``, ``module``, ``bag_play`` says what it runs."""

    name: str
    command: str | None = None
    module: str | None = None
    bag_play: BagPlaySpec | None = None
    #: extra command-line arguments (before any --ros-args)
    args: tuple[str, ...] = ()
    #: ROS 2 parameters file, passed as ``--ros-args --params-file``
    params_file: str | None = None
    #: driver presets (config/drivers/*.yaml: topics, encodings, QoS, stamp sources), each passed as one more
    #: ``--params-file`` after ``params_file``, so they override that file's sensor inputs
    drivers: tuple[str, ...] = ()
    #: ROS parameters, passed as ``-p name:=value``
    params: dict[str, Any] = field(default_factory=dict)
    #: topic remappings, passed as ``-r from:=to``
    remap: dict[str, str] = field(default_factory=dict)
    #: environment of this process on top of the launch file's ``env``
    env: dict[str, str] = field(default_factory=dict)
    #: when it exits the whole session shuts down; a non-zero exit code makes the launch fail
    required: bool = False
    #: restart it ``respawn_delay_s`` after it exits (until the session shuts down)
    respawn: bool = False
    respawn_delay_s: float = 1.0
    #: the session ends ``exit_grace_s`` after this process exited (e.g. the bag player finished)
    exit_when_done: bool = False

    def __post_init__(self) -> None:
        where = f"process {self.name!r}"
        if not isinstance(self.name, str) or not _PROCESS_NAME_RE.match(self.name):
            raise ConfigError(f"process name must match {_PROCESS_NAME_RE.pattern} (letters, digits, _ and -), "
                              f"got {self.name!r}")
        kinds = [k for k in ("command", "module", "bag_play") if getattr(self, k) is not None]
        if len(kinds) != 1:
            raise ConfigError(f"{where}: give exactly one of command, module, bag_play (got {kinds or 'none'})")
        if self.command is not None and (not isinstance(self.command, str) or not self.command
                                         or any(c.isspace() for c in self.command)):
            raise ConfigError(f"{where}: command must be one executable name or path without spaces "
                              f"(put its arguments in args), got {self.command!r}")
        if self.module is not None and (not isinstance(self.module, str) or not _MODULE_RE.match(self.module)):
            raise ConfigError(f"{where}: module must be a dotted Python module name, got {self.module!r}")
        if self.bag_play is not None:
            extras = [k for k in ("params_file", "drivers", "params", "remap") if getattr(self, k)]
            if extras:
                raise ConfigError(f"{where}: a bag_play process takes no {', '.join(extras)} "
                                  "(topic remapping is bag_play.remap)")
        if not all(isinstance(a, str) for a in self.args):
            raise ConfigError(f"{where}: args must be strings, got {list(self.args)!r}")
        if self.params_file is not None:
            _string(where, "params_file", self.params_file)
        if not all(isinstance(d, str) and d for d in self.drivers):
            raise ConfigError(f"{where}: drivers must be driver preset paths, got {list(self.drivers)!r}")
        for name, value in self.params.items():
            if not _PARAM_NAME_RE.match(name):
                raise ConfigError(f"{where}: params: {name!r} is not a valid ROS parameter name")
            items = value if isinstance(value, list) else [value]
            if isinstance(value, list) and not value:
                raise ConfigError(f"{where}: params.{name} is an empty list, which has no ROS parameter type")
            if not all(_is_scalar(v) for v in items) or len({type(v) for v in items}) > 1:
                raise ConfigError(f"{where}: params.{name} must be a scalar or a list of scalars of one type, "
                                  f"got {value!r}")
        for source, target in self.remap.items():
            for what, name in (("source", source), ("target", target)):
                if not isinstance(name, str) or not name or ":=" in name or any(c.isspace() for c in name):
                    raise ConfigError(f"{where}: remap {what} must be a name without spaces or ':=', got {name!r}")
        for flag in ("required", "respawn", "exit_when_done"):
            _bool(where, flag, getattr(self, flag))
        _seconds(where, "respawn_delay_s", self.respawn_delay_s, positive=False)
        if self.respawn and (self.required or self.exit_when_done):
            raise ConfigError(f"{where}: respawn cannot be combined with required or exit_when_done "
                              "(its exit would both restart it and end the session)")

    @property
    def kind(self) -> str:
        """"command", "module" or "bag_play"."""
        return "command" if self.command is not None else "module" if self.module is not None else "bag_play"

    @classmethod
    def from_mapping(cls, where: str, raw: Any) -> "ProcessSpec":
        if not isinstance(raw, Mapping):
            raise ConfigError(f"{where}: a process must be a mapping, got {raw!r}")
        if "name" not in raw:
            raise ConfigError(f"{where}: a process needs a name")
        name = raw["name"]
        base, where = where, f"{where} ({name})"
        _check_keys(where, raw, _PROCESS_KEYS)
        args = raw.get("args") or []
        if not isinstance(args, list) or not all(_is_scalar(a) and not isinstance(a, bool) for a in args):
            raise ConfigError(f"{where}: args must be a list of strings or numbers, got {args!r}")
        kwargs: dict[str, Any] = {
            "name": name,
            "command": raw.get("command"),
            "module": raw.get("module"),
            "bag_play": BagPlaySpec.from_mapping(where, raw["bag_play"]) if raw.get("bag_play") is not None else None,
            "args": tuple(str(a) for a in args),
            "params_file": raw.get("params_file"),
            "drivers": _drivers(where, raw.get("drivers")),
            "params": _mapping(where, "params", raw.get("params")),
            "remap": _mapping(where, "remap", raw.get("remap")),
            "env": _env(where, raw.get("env")),
            "required": raw.get("required", False),
            "respawn": raw.get("respawn", False),
            "respawn_delay_s": raw.get("respawn_delay_s", 1.0),
            "exit_when_done": raw.get("exit_when_done", False),
        }
        try:
            return cls(**kwargs)
        except ConfigError as exc:
            raise ConfigError(f"{base}: {exc}") from None


@dataclass(frozen=True)
class LaunchSpec:
    """A whole launch file after argument substitution and overrides."""

    name: str
    processes: tuple[ProcessSpec, ...]
    env: dict[str, str] = field(default_factory=dict)
    arguments: dict[str, Any] = field(default_factory=dict)
    sigint_timeout_s: float = 5.0
    sigterm_timeout_s: float = 5.0
    exit_grace_s: float = 2.0
    #: the file it came from (for messages)
    source: str = "<launch spec>"

    def __post_init__(self) -> None:
        _string(self.source, "name", self.name)
        if not self.processes:
            raise ConfigError(f"{self.source}: processes must list at least one process")
        seen: set[str] = set()
        for proc in self.processes:
            if proc.name in seen:
                raise ConfigError(f"{self.source}: process name {proc.name!r} is used twice")
            seen.add(proc.name)
        _seconds(self.source, "sigint_timeout_s", self.sigint_timeout_s, positive=True)
        _seconds(self.source, "sigterm_timeout_s", self.sigterm_timeout_s, positive=True)
        _seconds(self.source, "exit_grace_s", self.exit_grace_s, positive=False)

    def process(self, name: str) -> ProcessSpec:
        """The process called ``name``; ConfigError listing the processes if there is none."""
        for proc in self.processes:
            if proc.name == name:
                return proc
        raise ConfigError(f"{self.source}: no process {name!r} (processes: {[p.name for p in self.processes]})")


# ---------------------------------------------------------------------------------------------------
# Overrides and substitution (on the raw YAML document, before validation)
# ---------------------------------------------------------------------------------------------------


def _parse_override(source: str, text: str) -> tuple[list[str], Any]:
    key, sep, value_text = text.partition("=")
    if not sep or not key:
        raise ConfigError(f"{source}: --set expects name=value, got {text!r}")
    path = key.split(".")
    if any(not part for part in path):
        raise ConfigError(f"{source}: --set {text!r}: empty component in {key!r}")
    if value_text == "":
        return path, ""
    try:
        value = yaml.safe_load(value_text)
    except yaml.YAMLError as exc:
        raise ConfigError(f"{source}: --set {text!r}: value is not valid YAML: {exc}") from None
    return path, value


def apply_overrides(doc: dict[str, Any], overrides: Iterable[str], source: str) -> dict[str, Any]:
    """``doc`` (a raw launch document) with ``--set`` overrides applied; ``doc`` itself is not changed."""
    import copy

    doc = copy.deepcopy(doc)
    for text in overrides:
        path, value = _parse_override(source, text)
        arguments = doc.get("arguments")
        processes = doc.get("processes") if isinstance(doc.get("processes"), list) else []
        by_name = {p.get("name"): p for p in processes if isinstance(p, dict)}
        if len(path) == 1:
            (key,) = path
            if isinstance(arguments, dict) and key in arguments:
                arguments[key] = value
            elif key in _TOP_SCALARS:
                doc[key] = value
            else:
                declared = sorted(arguments) if isinstance(arguments, dict) else []
                raise ConfigError(f"{source}: --set {text!r}: {key!r} is not a declared argument "
                                  f"(arguments: {declared}) nor one of {list(_TOP_SCALARS)}")
            continue
        head, *rest = path
        if head in by_name:
            target: Any = by_name[head]
            known = _PROCESS_KEYS
        elif head in ("env", "arguments"):
            target = doc.setdefault(head, {})
            known = None
        else:
            raise ConfigError(f"{source}: --set {text!r}: {head!r} is neither a process "
                              f"({sorted(n for n in by_name if isinstance(n, str))}) nor env / arguments")
        if known is not None and rest[0] not in known:
            raise ConfigError(f"{source}: --set {text!r}: unknown process key {rest[0]!r} (known: {', '.join(known)})")
        for part in rest[:-1]:
            if target.get(part) is None:
                target[part] = {}
            target = target[part]
            if not isinstance(target, dict):
                raise ConfigError(f"{source}: --set {text!r}: {part!r} is not a mapping")
        target[rest[-1]] = value
    return doc


def substitute_arguments(value: Any, arguments: Mapping[str, Any], where: str) -> Any:
    """``value`` with every ``${name}`` in its strings replaced by ``arguments[name]`` (recursively)."""
    if isinstance(value, str):
        names = _SUBST_RE.findall(value)
        for name in names:
            if name not in arguments:
                raise ConfigError(f"{where}: unknown argument ${{{name}}} (arguments: {sorted(arguments)})")
        whole = _SUBST_RE.fullmatch(value)
        if whole is not None:
            return arguments[whole.group(1)]  # keeps the argument's type
        return _SUBST_RE.sub(lambda m: _format_argument(arguments[m.group(1)]), value)
    if isinstance(value, list):
        return [substitute_arguments(v, arguments, f"{where}[{i}]") for i, v in enumerate(value)]
    if isinstance(value, dict):
        return {k: substitute_arguments(v, arguments, f"{where}.{k}") for k, v in value.items()}
    return value


def _format_argument(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    return str(value)


def launch_spec_from_dict(doc: Any, source: str = "<launch spec>", overrides: Iterable[str] = ()) -> LaunchSpec:
    """Validate a parsed launch document (after applying ``overrides``)."""
    if not isinstance(doc, Mapping):
        raise ConfigError(f"{source}: a launch file must be a mapping at the top level, got {type(doc).__name__}")
    _check_keys(source, doc, _TOP_KEYS)
    doc = apply_overrides(dict(doc), overrides, source)
    arguments = _mapping(source, "arguments", doc.get("arguments"))
    for name, value in arguments.items():
        if not _ARG_NAME_RE.match(name):
            raise ConfigError(f"{source}: arguments: {name!r} is not a valid argument name")
        if not _is_scalar(value) and not (isinstance(value, list) and all(_is_scalar(v) for v in value)):
            raise ConfigError(f"{source}: arguments.{name} must be a scalar or a list of scalars, got {value!r}")
    body = {k: v for k, v in doc.items() if k != "arguments"}
    body = substitute_arguments(body, arguments, source)
    if "name" not in body:
        raise ConfigError(f"{source}: missing key 'name'")
    processes = body.get("processes")
    if not isinstance(processes, list) or not processes:
        raise ConfigError(f"{source}: processes must be a non-empty list, got {processes!r}")
    procs = tuple(ProcessSpec.from_mapping(f"{source}: processes[{i}]", p) for i, p in enumerate(processes))
    return LaunchSpec(
        name=body["name"],
        processes=procs,
        env=_env(source, body.get("env")),
        arguments=arguments,
        sigint_timeout_s=body.get("sigint_timeout_s", 5.0),
        sigterm_timeout_s=body.get("sigterm_timeout_s", 5.0),
        exit_grace_s=body.get("exit_grace_s", 2.0),
        source=source,
    )


def load_launch_spec(path: str | Path, overrides: Iterable[str] = ()) -> LaunchSpec:
    """Read and validate a launch YAML file; ConfigError if it cannot be read, parsed or validated."""
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as exc:
        raise ConfigError(f"Could not read launch file {path}: {exc}") from None
    try:
        doc = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise ConfigError(f"{path}: not valid YAML: {exc}") from None
    return launch_spec_from_dict(doc, str(path), overrides)
