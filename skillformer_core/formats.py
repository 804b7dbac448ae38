"""The header every JSON document of the project starts with: ``{"format": <name>, "version": <int>, ...}``.

Episodes, export indexes, annotations, checkpoints, training state, FAF weights, robustness results and
the tactile corpus all carry one. :func:`check_header` is the one check of it: the document is a JSON
object, names the expected format and a version this code reads; the error names the file and what it
holds instead, in the caller's error type.
"""

from __future__ import annotations

from typing import Any, Collection, Mapping

from .errors import SkillformerError

__all__ = ["check_header"]


def check_header(document: Any, fmt: str | None, versions: int | Collection[int], where: str,
                 error: type[SkillformerError]) -> Mapping[str, Any]:
    """``document`` if it is a JSON object of format ``fmt`` (None: any) at one of ``versions``, else ``error``."""
    if not isinstance(document, Mapping):
        raise error(f"{where}: must hold a JSON object, got {type(document).__name__}")
    if fmt is not None and document.get("format") != fmt:
        raise error(f"{where}: 'format' must be {fmt!r}, got {document.get('format')!r}")
    readable = (versions,) if isinstance(versions, int) else tuple(versions)
    if document.get("version") not in readable:
        reads = " and ".join(str(v) for v in readable)
        raise error(f"{where}: unsupported version {document.get('version')!r} (this code reads {reads})")
    return document
