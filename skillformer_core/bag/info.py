"""Finding bags on disk and summarising one: topics, counts, rates, stamp quality, annotation."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Iterable

from ..errors import BagError
from .cdr import NS_PER_S

__all__ = ["is_bag_dir", "bag_duration_s", "find_bags"]


def is_bag_dir(path: str | Path) -> bool:
    """True for a rosbag2 directory (one holding ``metadata.yaml``)."""
    return (Path(path) / "metadata.yaml").is_file()


def bag_duration_s(path: str | Path) -> float:
    """Recorded duration from ``metadata.yaml`` alone (no storage file is opened)."""
    import yaml

    meta_path = Path(path) / "metadata.yaml"
    try:
        meta = yaml.safe_load(meta_path.read_text())
        return int(meta["rosbag2_bagfile_information"]["duration"]["nanoseconds"]) / NS_PER_S
    except (OSError, yaml.YAMLError, KeyError, TypeError, ValueError) as exc:
        raise BagError(f"Could not read the duration from {meta_path}: {exc}") from exc


def find_bags(paths: Iterable[str | Path]) -> list[Path]:
    """Bag directories among ``paths``: each path is a bag, or a folder searched recursively for bags.

    Hidden directories (``.name``, e.g. a writer's temporary directory) are skipped; symbolic links to
    bags or to folders of bags are followed (a folder of links is a common way to pick recordings), each
    real directory once, so a link cycle ends; the result is sorted within each given folder and free of
    duplicates (the same bag reached twice is listed once).
    """
    found: list[Path] = []
    seen: set[Path] = set()
    for raw in paths:
        path = Path(raw)
        if not path.exists():
            raise BagError(f"{path} does not exist" + (" (a broken symbolic link)" if path.is_symlink() else ""))
        if is_bag_dir(path):
            candidates = [path]
        elif path.is_dir():
            candidates = []
            visited: set[str] = set()
            for root, dirs, _files in os.walk(path, followlinks=True):
                real = os.path.realpath(root)
                if real in visited:  # a link back up the tree, or two links to one folder
                    dirs[:] = []
                    continue
                visited.add(real)
                dirs[:] = sorted(d for d in dirs if not d.startswith("."))
                here = Path(root)
                if here != path and is_bag_dir(here):
                    candidates.append(here)
                    dirs[:] = []  # a bag does not contain bags
            if not candidates:
                raise BagError(f"{path} is neither a rosbag2 directory nor contains one")
        else:
            raise BagError(f"{path} is not a rosbag2 directory (no metadata.yaml)")
        for bag in sorted(candidates):
            key = bag.resolve()
            if key not in seen:
                seen.add(key)
                found.append(bag)
    return found
