"""Exported training episodes on disk: the format, its atomic writer, and memory-mapped readers.

Layout (docs/CONTRACTS.md, "Exported episode")::

    <root>/index.json                  {"format": "skillformer.dataset", "version": 1, "task", "split_rule",
                                        "episodes": [{"episode", "split", "num_ticks", "dir", "task"}, ...]}
    <root>/<episode>/episode.json      metadata (task, skills, sizes, annotation, sync statistics)
    <root>/<episode>/rgb.npy           uint8 (T, H, W, 3) RGB
    <root>/<episode>/tactile_left.npy  uint8 (T, h, w, 3) RGB
    <root>/<episode>/tactile_right.npy uint8 (T, h, w, 3) RGB
    <root>/<episode>/stamps_ns.npy     int64 (T, 3) member stamps (rgb, left, right) of each synchronized tick
    <root>/<episode>/tick_stamps_ns.npy int64 (T,) set stamp = newest member
    <root>/<episode>/targets.npy       float32 (T, S) progress targets
    <root>/<episode>/active.npy        int64 (T,) active skill index, -1 none

An episode is written into ``<root>/.<episode>.tmp`` and renamed when complete, so an interrupted export
leaves either a whole episode or none. :meth:`EpisodeData.open` checks every shape, dtype and length
against ``episode.json`` (from the .npy headers, so truncation is caught too; a mismatch is a
:class:`DatasetError` naming the file), reads the small arrays and memory-maps the image arrays on first
access.
"""

from __future__ import annotations

import json
import os
import re
import shutil
from pathlib import Path
from typing import Any, Iterable, Mapping

import numpy as np

from ..fsutil import replace_directory
from ..errors import DatasetError
from ..formats import check_header
from ..streams import STREAMS
from .splits import HOW_TO_SPLIT, SplitRule, load_split_file, split_of, split_rule_of

__all__ = [
    "DATASET_FORMAT",
    "EPISODE_FORMAT",
    "FORMAT_VERSION",
    "INDEX_FILENAME",
    "EPISODE_FILENAME",
    "ARRAY_NAMES",
    "EpisodeData",
    "episode_stream",
    "check_episode_id",
    "split_of",
    "SplitRule",
    "load_split_file",
    "split_rule_of",
    "check_split_nonempty",
    "write_episode",
    "scan_episodes",
    "write_index",
    "read_index",
    "open_dataset",
]

DATASET_FORMAT = "skillformer.dataset"
EPISODE_FORMAT = "skillformer.episode"
FORMAT_VERSION = 1
INDEX_FILENAME = "index.json"
EPISODE_FILENAME = "episode.json"
ARRAY_NAMES = (*STREAMS, "stamps_ns", "tick_stamps_ns", "targets", "active")
SPLITS = ("train", "test")

_EPISODE_ID = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._-]*$")
_REQUIRED_META = ("task", "episode", "source_bag", "skill_names", "num_ticks", "tick_rate_hz", "rgb_size",
                  "tactile_size", "ramp_frames", "annotation", "sync")


def check_episode_id(episode: str, source: str = "") -> str:
    """``episode``, checked: ids name directories (letters, digits, ``.``, ``_``, ``-``; not starting with a
    dot), so any other id raises DatasetError."""
    if not isinstance(episode, str) or not _EPISODE_ID.match(episode) or len(episode) > 200:
        prefix = f"{source}: " if source else ""
        raise DatasetError(
            f"{prefix}episode id {episode!r} is not usable as a directory name "
            "(letters, digits, '.', '_', '-'; must not start with '.')"
        )
    return episode


def check_split_nonempty(root: str | Path, split: str, what: str = "") -> int:
    """Number of ``split`` episodes in the export ``root``; DatasetError saying which split is empty, how
    the export was split, and how to choose held-out episodes when there are none."""
    if split not in SPLITS:
        raise DatasetError(f"split must be one of {SPLITS}, got {split!r}")
    root = Path(root)
    index = read_index(root)
    entries = [e for e in index["episodes"] if isinstance(e, dict)]
    count = sum(1 for e in entries if e.get("split") == split)
    if count:
        return count
    rule = split_rule_of(index, str(root / INDEX_FILENAME))
    prefix = f"{what}: " if what else ""
    if not entries:
        raise DatasetError(f"{prefix}{root} holds no episodes (export recordings into it first)")
    other = "train" if split == "test" else "test"
    ids = ", ".join(str(e.get("episode")) for e in entries[:6]) + (" ..." if len(entries) > 6 else "")
    raise DatasetError(f"{prefix}the {split!r} split of {root} is empty: all {len(entries)} episode(s) ({ids}) are "
                       f"in {other!r} under {rule.describe()}; {HOW_TO_SPLIT}")


def _expected_arrays(meta: Mapping[str, Any]) -> dict[str, tuple[tuple[int, ...], np.dtype]]:
    t = int(meta["num_ticks"])
    rgb_w, rgb_h = meta["rgb_size"]
    tac_w, tac_h = meta["tactile_size"]
    s = len(meta["skill_names"])
    return {
        "rgb": ((t, rgb_h, rgb_w, 3), np.dtype(np.uint8)),
        "tactile_left": ((t, tac_h, tac_w, 3), np.dtype(np.uint8)),
        "tactile_right": ((t, tac_h, tac_w, 3), np.dtype(np.uint8)),
        "stamps_ns": ((t, 3), np.dtype(np.int64)),
        "tick_stamps_ns": ((t,), np.dtype(np.int64)),
        "targets": ((t, s), np.dtype(np.float32)),
        "active": ((t,), np.dtype(np.int64)),
    }


def _check_meta(meta: Any, path: Path) -> dict[str, Any]:
    check_header(meta, EPISODE_FORMAT, FORMAT_VERSION, str(path), DatasetError)
    missing = [k for k in _REQUIRED_META if k not in meta]
    if missing:
        raise DatasetError(f"{path}: missing fields {missing}")
    t = meta["num_ticks"]
    if isinstance(t, bool) or not isinstance(t, int) or t < 1:
        raise DatasetError(f"{path}: num_ticks must be a positive integer, got {t!r}")
    for key in ("rgb_size", "tactile_size"):
        size = meta[key]
        if (not isinstance(size, list) or len(size) != 2
                or not all(isinstance(v, int) and not isinstance(v, bool) and v > 0 for v in size)):
            raise DatasetError(f"{path}: {key} must be [W, H] with positive integers, got {size!r}")
    names = meta["skill_names"]
    if not isinstance(names, list) or not names or not all(isinstance(n, str) for n in names):
        raise DatasetError(f"{path}: skill_names must be a non-empty list of strings")
    return meta


def _validate_arrays(arrays: Mapping[str, Any], meta: Mapping[str, Any], where: Path) -> None:
    """Check shapes and dtypes (of arrays or .npy headers), then the contents of the small arrays."""
    for name, (shape, dtype) in _expected_arrays(meta).items():
        if name not in arrays:
            raise DatasetError(f"{where / (name + '.npy')}: missing array")
        arr = arrays[name]
        if arr.dtype != dtype:
            raise DatasetError(f"{where / (name + '.npy')}: dtype {arr.dtype}, expected {dtype}")
        if arr.shape != shape:
            if arr.ndim == len(shape) and arr.shape[1:] == shape[1:]:
                raise DatasetError(
                    f"{where / (name + '.npy')}: T mismatch: {arr.shape[0]} rows, episode.json num_ticks "
                    f"is {shape[0]}"
                )
            raise DatasetError(f"{where / (name + '.npy')}: shape {arr.shape}, expected {shape}")
    stamps, ticks = arrays["stamps_ns"], arrays["tick_stamps_ns"]
    if not np.array_equal(np.max(stamps, axis=1), ticks):
        raise DatasetError(f"{where / 'tick_stamps_ns.npy'}: tick stamps are not the newest member stamps")
    if ticks.shape[0] > 1 and not np.all(np.diff(ticks) > 0):
        raise DatasetError(f"{where / 'tick_stamps_ns.npy'}: tick stamps are not strictly increasing")
    active = arrays["active"]
    num_skills = len(meta["skill_names"])
    if active.size and (active.min() < -1 or active.max() >= num_skills):
        raise DatasetError(f"{where / 'active.npy'}: skill indices outside [-1, {num_skills})")


_IMAGE_ARRAYS = STREAMS


def _npy_header(file: Path) -> tuple[tuple[int, ...], np.dtype]:
    """(shape, dtype) from a .npy header; DatasetError if unreadable, Fortran-ordered or truncated."""
    try:
        with open(file, "rb") as fh:
            version = np.lib.format.read_magic(fh)
            if version == (1, 0):
                shape, fortran, dtype = np.lib.format.read_array_header_1_0(fh)
            else:
                shape, fortran, dtype = np.lib.format.read_array_header_2_0(fh)
            offset = fh.tell()
    except FileNotFoundError:
        raise DatasetError(f"{file}: missing array") from None
    except (OSError, ValueError) as exc:
        raise DatasetError(f"{file}: could not load: {exc}") from exc
    if fortran:
        raise DatasetError(f"{file}: Fortran-ordered array (expected C order)")
    expected = offset + int(np.prod(shape, dtype=np.int64)) * dtype.itemsize
    size = file.stat().st_size
    if size != expected:
        raise DatasetError(f"{file}: {size} bytes on disk, the header promises {expected} (truncated?)")
    return tuple(shape), dtype


class _Header:
    """Shape and dtype of a not yet mapped array, for validation."""

    def __init__(self, shape: tuple[int, ...], dtype: np.dtype) -> None:
        self.shape, self.dtype, self.ndim = shape, dtype, len(shape)


class EpisodeData:
    """One exported episode.

    The three image arrays are memory-mapped read-only on first access (each mapping holds a file
    descriptor, so a dataset of thousands of episodes only pays for the ones it touches); the small
    arrays (stamps, targets, active) are read into memory at :meth:`open`. Every array's shape, dtype
    and length is checked against ``episode.json`` at open, from the .npy headers.
    """

    path: Path
    meta: dict[str, Any]
    stamps_ns: np.ndarray       # (T, 3) int64: member stamps rgb, left, right
    tick_stamps_ns: np.ndarray  # (T,) int64: newest member
    targets: np.ndarray         # (T, S) float32
    active: np.ndarray          # (T,) int64, -1 none

    def __init__(self, path: Path, meta: dict[str, Any], small: Mapping[str, np.ndarray]) -> None:
        self.path = path
        self.meta = meta
        self.stamps_ns = small["stamps_ns"]
        self.tick_stamps_ns = small["tick_stamps_ns"]
        self.targets = small["targets"]
        self.active = small["active"]
        self._mapped: dict[str, np.ndarray] = {}

    @classmethod
    def open(cls, path: str | Path) -> "EpisodeData":
        """Open an episode directory, checking it against its ``episode.json``; DatasetError naming the file
        that is missing, unreadable or inconsistent."""
        path = Path(path)
        meta_path = path / EPISODE_FILENAME
        if not path.is_dir():
            raise DatasetError(f"{path}: episode directory does not exist")
        try:
            meta = json.loads(meta_path.read_text())
        except FileNotFoundError:
            raise DatasetError(f"{meta_path}: missing (incomplete or not an episode directory)") from None
        except (OSError, json.JSONDecodeError) as exc:
            raise DatasetError(f"{meta_path}: could not read: {exc}") from exc
        meta = _check_meta(meta, meta_path)
        arrays: dict[str, Any] = {}
        for name in ARRAY_NAMES:
            file = path / f"{name}.npy"
            if not file.is_file():
                raise DatasetError(f"{file}: missing array")
            shape, dtype = _npy_header(file)
            if name in _IMAGE_ARRAYS:
                arrays[name] = _Header(shape, dtype)
            else:
                try:
                    arrays[name] = np.load(file, allow_pickle=False)
                except (OSError, ValueError) as exc:
                    raise DatasetError(f"{file}: could not load: {exc}") from exc
        _validate_arrays(arrays, meta, path)
        return cls(path, meta, {k: v for k, v in arrays.items() if k not in _IMAGE_ARRAYS})

    def _image(self, name: str) -> np.ndarray:
        array = self._mapped.get(name)
        if array is None:
            file = self.path / f"{name}.npy"
            try:
                array = np.load(file, mmap_mode="r", allow_pickle=False)
            except (OSError, ValueError) as exc:
                raise DatasetError(f"{file}: could not map: {exc}") from exc
            self._mapped[name] = array
        return array

    @property
    def rgb(self) -> np.ndarray:
        """(T, H, W, 3) uint8 RGB, memory-mapped."""
        return self._image("rgb")

    @property
    def tactile_left(self) -> np.ndarray:
        """(T, h, w, 3) uint8 RGB, memory-mapped."""
        return self._image("tactile_left")

    @property
    def tactile_right(self) -> np.ndarray:
        """(T, h, w, 3) uint8 RGB, memory-mapped."""
        return self._image("tactile_right")

    def close(self) -> None:
        """Drop the memory maps (and their file descriptors); they are re-created on next access."""
        self._mapped.clear()

    @property
    def episode(self) -> str:
        return str(self.meta["episode"])

    @property
    def task(self) -> str:
        return str(self.meta["task"])

    @property
    def skill_names(self) -> tuple[str, ...]:
        return tuple(self.meta["skill_names"])

    @property
    def num_ticks(self) -> int:
        return int(self.meta["num_ticks"])

    def __len__(self) -> int:
        return self.num_ticks

    def __repr__(self) -> str:
        return f"EpisodeData({str(self.path)!r}, task={self.task!r}, num_ticks={self.num_ticks})"


def write_episode(root: str | Path, meta: Mapping[str, Any], arrays: Mapping[str, np.ndarray],
                  overwrite: bool = False) -> Path:
    """Write one episode atomically as ``<root>/<meta['episode']>``; returns its directory.

    Arrays are validated against ``meta`` first (DatasetError, as for an existing episode without
    ``overwrite``). Everything goes to ``<root>/.<episode>.tmp`` (a stale
    one from a killed run is removed), ``episode.json`` last, then one rename publishes the directory.
    On any failure, including KeyboardInterrupt, the temporary directory is removed.
    """
    root = Path(root)
    episode = check_episode_id(str(meta.get("episode")), "episode.json")
    full_meta = {"format": EPISODE_FORMAT, "version": FORMAT_VERSION, **meta}
    final = root / episode
    _check_meta(full_meta, final / EPISODE_FILENAME)
    _validate_arrays(arrays, full_meta, final)
    if final.exists() and not overwrite:
        raise DatasetError(f"{final}: episode exists already")
    root.mkdir(parents=True, exist_ok=True)
    tmp = root / f".{episode}.tmp"
    if tmp.exists():
        shutil.rmtree(tmp)
    try:
        tmp.mkdir()
        for name in ARRAY_NAMES:
            np.save(tmp / f"{name}.npy", np.ascontiguousarray(arrays[name]), allow_pickle=False)
        (tmp / EPISODE_FILENAME).write_text(json.dumps(full_meta, indent=1))
        replace_directory(tmp, final)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return final


def scan_episodes(root: str | Path) -> list[dict[str, Any]]:
    """``episode.json`` contents of every complete episode directly under ``root`` (sorted by id);
    DatasetError for an ``episode.json`` that is unreadable, invalid or names another directory."""
    root = Path(root)
    found = []
    if not root.is_dir():
        return found
    for child in sorted(root.iterdir()):
        if child.name.startswith(".") or not child.is_dir():
            continue
        meta_path = child / EPISODE_FILENAME
        if not meta_path.is_file():
            continue
        try:
            meta = json.loads(meta_path.read_text())
        except (OSError, json.JSONDecodeError) as exc:
            raise DatasetError(f"{meta_path}: could not read: {exc}") from exc
        meta = _check_meta(meta, meta_path)
        if meta["episode"] != child.name:
            raise DatasetError(f"{meta_path}: episode {meta['episode']!r} does not match its directory name")
        found.append(meta)
    return found


def write_index(root: str | Path, episodes: Iterable[Mapping[str, Any]], test_fraction: float = 0.1,
                rule: SplitRule | None = None) -> Path:
    """(Re)write ``<root>/index.json`` atomically for the given episode metadata.

    ``rule`` chooses the split (default: the hash split at ``test_fraction``) and is recorded as
    ``split_rule``; :meth:`SplitRule.check_matches` is the caller's check for names matching nothing."""
    root = Path(root)
    rule = rule if rule is not None else SplitRule(test_fraction)
    episodes = sorted(episodes, key=lambda m: m["episode"])
    entries = []
    tasks = set()
    for meta in episodes:
        tasks.add(meta["task"])
        entries.append({
            "episode": meta["episode"],
            "split": rule.split_of(meta["episode"]),
            "num_ticks": int(meta["num_ticks"]),
            "dir": meta["episode"],
            "task": meta["task"],
        })
    index = {
        "format": DATASET_FORMAT,
        "version": FORMAT_VERSION,
        # One task per export root is the normal case; a mixed root records null here and the task per entry.
        "task": tasks.pop() if len(tasks) == 1 else None,
        "test_fraction": rule.test_fraction,
        "split_rule": rule.to_dict(),
        "episodes": entries,
    }
    path = root / INDEX_FILENAME
    tmp = root / f".{INDEX_FILENAME}.tmp"
    try:
        tmp.write_text(json.dumps(index, indent=1))
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return path


def read_index(root: str | Path) -> dict[str, Any]:
    """The ``<root>/index.json`` document, its header checked; DatasetError if it is missing or invalid."""
    path = Path(root) / INDEX_FILENAME
    try:
        index = json.loads(path.read_text())
    except FileNotFoundError:
        raise DatasetError(f"{path}: missing (not an export root, or the export did not finish)") from None
    except (OSError, json.JSONDecodeError) as exc:
        raise DatasetError(f"{path}: could not read: {exc}") from exc
    check_header(index, DATASET_FORMAT, FORMAT_VERSION, str(path), DatasetError)
    if not isinstance(index.get("episodes"), list):
        raise DatasetError(f"{path}: 'episodes' must be a list")
    return index


def open_dataset(root: str | Path, split: str | None = None) -> list[EpisodeData]:
    """Open the episodes listed in ``<root>/index.json`` (optionally only one split), in index order;
    DatasetError for an unknown split, an invalid index or an episode that does not match its entry."""
    if split is not None and split not in SPLITS:
        raise DatasetError(f"split must be one of {SPLITS} or None, got {split!r}")
    root = Path(root)
    index = read_index(root)
    episodes = []
    for i, entry in enumerate(index["episodes"]):
        if not isinstance(entry, dict) or not {"episode", "split", "num_ticks", "dir"} <= set(entry):
            raise DatasetError(f"{root / INDEX_FILENAME}: episodes[{i}] misses episode/split/num_ticks/dir")
        if split is not None and entry["split"] != split:
            continue
        data = EpisodeData.open(root / entry["dir"])
        if data.num_ticks != entry["num_ticks"] or data.episode != entry["episode"]:
            raise DatasetError(
                f"{root / INDEX_FILENAME}: episodes[{i}] says {entry['episode']!r} with {entry['num_ticks']} ticks, "
                f"{data.path} holds {data.episode!r} with {data.num_ticks}"
            )
        episodes.append(data)
    return episodes


def episode_stream(episode: Any, stream: str) -> np.ndarray:
    """The ``(T, H, W, 3)`` uint8 array of ``stream`` of an episode; DatasetError if it is absent or of
    another shape or dtype."""
    try:
        array = getattr(episode, stream)
    except AttributeError:
        raise DatasetError(f"episode {getattr(episode, 'episode', '?')!r} has no {stream!r} array") from None
    if array.ndim != 4 or array.shape[-1] != 3 or array.dtype != np.uint8:
        raise DatasetError(
            f"episode {getattr(episode, 'episode', '?')!r}: {stream} must be uint8 (T, H, W, 3), "
            f"got {array.dtype} {array.shape}"
        )
    return array
