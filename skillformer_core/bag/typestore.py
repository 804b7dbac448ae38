"""The rosbags type store (ROS 2 Jazzy) with the project's own message definitions registered."""

from __future__ import annotations

from pathlib import Path
from typing import Any, Mapping

from ..errors import BagError

__all__ = ["project_msg_dir", "load_msg_definitions", "make_typestore"]


def project_msg_dir() -> Path:
    """``msg_schemas/msg`` of this repository (the skillformer_msgs definitions)."""
    return Path(__file__).resolve().parents[2] / "msg_schemas" / "msg"


def load_msg_definitions(msg_dir: str | Path, package: str) -> dict[str, str]:
    """``{"<package>/msg/<Name>": text}`` for every ``<Name>.msg`` in ``msg_dir``."""
    msg_dir = Path(msg_dir)
    files = sorted(msg_dir.glob("*.msg"))
    if not files:
        raise BagError(f"No .msg files in {msg_dir}")
    return {f"{package}/msg/{f.stem}": f.read_text() for f in files}


def make_typestore(definitions: Mapping[str, str] | None = None) -> Any:
    """A ROS 2 Jazzy rosbags typestore, plus ``definitions`` ({msgtype: .msg text}) registered."""
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    store = get_typestore(Stores.ROS2_JAZZY)
    if definitions:
        types: dict[str, Any] = {}
        for msgtype, text in definitions.items():
            try:
                types.update(get_types_from_msg(text, msgtype))
            except Exception as exc:  # rosbags raises its own parser errors
                raise BagError(f"Could not parse message definition {msgtype}: {exc}") from exc
        try:
            store.register(types)
        except Exception as exc:
            raise BagError(f"Could not register message types {sorted(types)}: {exc}") from exc
        for msgtype in definitions:
            # Registration accepts unresolved field types; generating the definition resolves them all,
            # so a typo fails here, naming the message, rather than at the first write.
            try:
                store.generate_msgdef(msgtype, ros_version=2)
                store.hash_rihs01(msgtype)
            except Exception as exc:
                raise BagError(f"Message definition {msgtype} is incomplete: {exc}") from exc
    return store
