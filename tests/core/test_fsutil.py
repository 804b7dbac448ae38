"""Atomic writes and directory swaps (skillformer_core/fsutil.py)."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from skillformer_core.fsutil import atomic_write_text, replace_directory


def _tree(root: Path) -> dict[str, str]:
    return {str(p.relative_to(root)): p.read_text() for p in sorted(root.rglob("*")) if p.is_file()}


def test_replace_directory_swaps_whole_trees_and_leaves_no_litter(tmp_path: Path) -> None:
    final = tmp_path / "model"
    for version in ("one", "two"):
        staged = tmp_path / f".model.tmp-{version}"
        (staged / "sub").mkdir(parents=True)
        atomic_write_text(staged / "config.json", version)
        atomic_write_text(staged / "sub" / "weights", version * 3)
        assert replace_directory(staged, final) == final
        assert _tree(final) == {"config.json": version, "sub/weights": version * 3}
    assert sorted(p.name for p in tmp_path.iterdir()) == ["model"]  # staged and old copies are gone
    assert oct(os.stat(final / "config.json").st_mode & 0o777) == "0o644"


def test_a_failed_swap_puts_the_old_directory_back(tmp_path: Path, monkeypatch) -> None:
    final, staged = tmp_path / "run", tmp_path / ".run.tmp"
    final.mkdir()
    atomic_write_text(final / "state", "old")
    staged.mkdir()
    atomic_write_text(staged / "state", "new")
    real = os.replace
    calls = []

    def flaky(src, dst):
        calls.append((Path(src).name, Path(dst).name))
        if len(calls) == 2:  # the old one is aside; the new one fails to move in
            raise OSError("disk gone")
        return real(src, dst)

    monkeypatch.setattr(os, "replace", flaky)
    with pytest.raises(OSError, match="disk gone"):
        replace_directory(staged, final)
    assert _tree(final) == {"state": "old"} and _tree(staged) == {"state": "new"}
