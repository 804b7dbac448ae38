"""Which exported episodes are held out: the hash split, split rules and split files.

The default split is a hash of the episode id (:func:`split_of`), stable across machines and runs; a
:class:`SplitRule` names held-out episodes or patterns instead (``skillformer-bag export --test-episodes``
or ``--split-file``) and is recorded in the export's ``index.json`` as ``split_rule``.
"""

from __future__ import annotations

import fnmatch
import hashlib
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping, Sequence

from ..errors import DatasetError

__all__ = ["HOW_TO_SPLIT", "split_of", "SplitRule", "load_split_file", "split_rule_of"]

#: What to tell a user whose split came out empty.
HOW_TO_SPLIT = ("name the held-out episodes when exporting (skillformer-bag export ... --test-episodes NAME_OR_PATTERN "
                "..., or --split-file FILE; re-running the export with it only rewrites index.json)")


def split_of(episode: str, test_fraction: float = 0.1) -> str:
    """Deterministic train/test assignment from the episode id alone (stable across machines and runs).

    The first 8 bytes of SHA-256(episode) as a fraction of 2**64 are compared with ``test_fraction``, so
    about that fraction of episodes is "test", and adding episodes never moves existing ones. DatasetError
    unless ``test_fraction`` is in [0, 1].
    """
    if not 0.0 <= test_fraction <= 1.0:
        raise DatasetError(f"test_fraction must be in [0, 1], got {test_fraction!r}")
    digest = hashlib.sha256(episode.encode("utf-8")).digest()
    return "test" if int.from_bytes(digest[:8], "big") / 2.0**64 < test_fraction else "train"


@dataclass(frozen=True)
class SplitRule:
    """Which episodes of an export are held out (the "test" split).

    By default a hash of the episode id (:func:`split_of`, about ``test_fraction`` of the episodes).
    With ``test_episodes`` exactly the episodes whose id equals one of them or matches it as a
    shell-style pattern (``day3_*``, ``ep_00[0-4]``) are "test" and every other one is "train", so a lab
    can hold out whole objects, days or operators. ``source`` names the split file the names came from.
    """

    test_fraction: float = 0.1
    test_episodes: tuple[str, ...] = ()
    source: str | None = None

    def __post_init__(self) -> None:
        fraction = self.test_fraction
        if isinstance(fraction, bool) or not isinstance(fraction, (int, float)) or not 0.0 <= fraction <= 1.0:
            raise DatasetError(f"test_fraction must be in [0, 1], got {fraction!r}")
        names = tuple(self.test_episodes)
        for name in names:
            if not isinstance(name, str) or not name.strip():
                raise DatasetError(f"test episode names must be non-empty strings, got {name!r}"
                                   + (f" (in {self.source})" if self.source else ""))
        object.__setattr__(self, "test_episodes", tuple(n.strip() for n in names))

    @property
    def kind(self) -> str:
        """"names" (held-out episodes named) or "hash" (from the episode id)."""
        return "names" if self.test_episodes else "hash"

    def split_of(self, episode: str) -> str:
        if self.test_episodes:
            return "test" if any(fnmatch.fnmatchcase(episode, p) for p in self.test_episodes) else "train"
        return split_of(episode, self.test_fraction)

    def check_matches(self, episodes: Sequence[str]) -> None:
        """DatasetError naming every test name / pattern that matches none of ``episodes`` (a typo)."""
        unmatched = [p for p in self.test_episodes if not any(fnmatch.fnmatchcase(e, p) for e in episodes)]
        if unmatched:
            shown = ", ".join(sorted(episodes)[:8]) + (" ..." if len(episodes) > 8 else "")
            where = f" (from {self.source})" if self.source else ""
            raise DatasetError(f"test episode name(s) {unmatched}{where} match no episode; the episodes are: "
                               f"{shown or 'none'}")

    def describe(self) -> str:
        if self.test_episodes:
            where = f" from {self.source}" if self.source else ""
            return f"the test episodes named{where}: {', '.join(self.test_episodes)}"
        return f"the hash split of the episode ids (test_fraction {self.test_fraction:g})"

    def to_dict(self) -> dict[str, Any]:
        # Every field, always (``kind`` is derived, for readers of index.json).
        return {"kind": self.kind, "test_fraction": self.test_fraction,
                "test_episodes": list(self.test_episodes), "source": self.source}

    @classmethod
    def from_dict(cls, data: Mapping[str, Any], where: str = "split_rule") -> "SplitRule":
        if not isinstance(data, Mapping):
            raise DatasetError(f"{where}: must be a mapping, got {type(data).__name__}")
        names = data.get("test_episodes", [])
        if not isinstance(names, list):
            raise DatasetError(f"{where}: test_episodes must be a list of names, got {names!r}")
        return cls(_fraction(data.get("test_fraction", 0.1)), tuple(names), data.get("source"))


def load_split_file(path: str | Path) -> SplitRule:
    """Held-out episodes from a split file: YAML / JSON ``{test: [names or patterns]}`` or plain text with
    one name or pattern per line (blank lines and ``#`` comments ignored). DatasetError if the file cannot
    be read or parsed, or names no episode."""
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as exc:
        raise DatasetError(f"Could not read split file {path}: {exc}") from exc
    if path.suffix in (".yaml", ".yml", ".json"):
        import yaml

        try:
            data = yaml.safe_load(text)
        except yaml.YAMLError as exc:
            raise DatasetError(f"Could not parse split file {path}: {exc}") from exc
        if not isinstance(data, Mapping) or set(data) != {"test"} or not isinstance(data["test"], list):
            raise DatasetError(f"{path}: a split file holds one key, test: [episode names or patterns], "
                               f"got {data!r}")
        names = [str(n) for n in data["test"]]
    else:
        names = [line.split("#", 1)[0].strip() for line in text.splitlines()]
        names = [n for n in names if n]
    if not names:
        raise DatasetError(f"{path}: the split file names no test episode")
    return SplitRule(test_episodes=tuple(names), source=str(path))


def split_rule_of(index: Mapping[str, Any], where: str = "index.json") -> SplitRule:
    """The rule an ``index.json`` was split by (indexes written before rules were recorded: the hash)."""
    if "split_rule" in index:
        return SplitRule.from_dict(index["split_rule"], f"{where}: split_rule")
    return SplitRule(_fraction(index.get("test_fraction", 0.1)))


def _fraction(value: Any) -> Any:
    """A stored test fraction as a float; anything else is left for :class:`SplitRule` to refuse."""
    return float(value) if isinstance(value, (int, float)) and not isinstance(value, bool) else value
