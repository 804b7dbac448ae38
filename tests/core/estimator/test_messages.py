"""skillformer_core.estimator.messages: the SkillProgress / SkillEvent fields, as the .msg files define them."""

from __future__ import annotations

from pathlib import Path

from skillformer_core.estimator.messages import (
    ACTIVE_FROM_PLANNER,
    ACTIVE_FROM_TRACKER,
    PROGRESS_CODES,
    event_fields,
    progress_fields,
)
from skillformer_core.estimator.online import EventRecord
from skillformer_core.tasks import builtin_task

MSG_DIR = Path(__file__).resolve().parents[3] / "msg_schemas" / "msg"


def _fields_and_constants(name: str) -> tuple[set[str], dict[str, int]]:
    fields, constants = set(), {}
    for line in (MSG_DIR / f"{name}.msg").read_text().splitlines():
        line = line.split("#", 1)[0].strip()
        if not line:
            continue
        _type, rest = line.split(None, 1)
        if "=" in rest:
            key, value = rest.split("=", 1)
            constants[key.strip()] = value.strip().strip("\"")
        else:
            fields.add(rest.strip())
    return fields, constants


def _as_message_fields(mapping: dict) -> set[str]:
    names = {n[:-3] if n.endswith("_ns") and not n.startswith("header_") else n for n in mapping}
    return (names - {"header_stamp_ns", "header_frame_id"}) | {"header"}


def test_progress_fields_are_the_messages_fields_with_its_codes() -> None:
    task = builtin_task("blind_cube_search")
    fields, constants = _fields_and_constants("SkillProgress")
    assert tuple(int(constants[f"PROGRESS_{t.name}"]) for t in PROGRESS_CODES) == (
        tuple(PROGRESS_CODES[t] for t in PROGRESS_CODES))
    assert (int(constants["ACTIVE_FROM_TRACKER"]), int(constants["ACTIVE_FROM_PLANNER"])) == (ACTIVE_FROM_TRACKER, ACTIVE_FROM_PLANNER)
    progress = [0.1 * i for i in range(task.num_skills)]
    values = progress_fields(task, 7, 1_500_000_000, progress, 2, "planner", 1, 3, 4.5, 12.0, frame_id="cam")
    assert _as_message_fields(values) == fields
    assert values["active_skill"] == task.skill_names[2] and values["active_source"] == ACTIVE_FROM_PLANNER
    assert values["progress_types"][task.index("inspect box 1")] == int(constants["PROGRESS_CONDITIONAL"])
    assert values["header_stamp_ns"] == 1_500_000_000 and values["header_frame_id"] == "cam"
    none = progress_fields(task, 0, 0, progress, -1, "tracker", 0, 3, 0.0, 0.0)
    assert none["active_skill"] == "" and none["active_source"] == ACTIVE_FROM_TRACKER


def test_event_fields_are_the_messages_fields() -> None:
    task = builtin_task("lamp_replacement")
    fields, _ = _fields_and_constants("SkillEvent")
    event = EventRecord(skill="reach bulb", skill_index=0, outcome=1, progress=0.96, threshold=0.95, tick=40,
                        stamp_ns=2_000, source="tracker", next_skill="grasp bulb", retained_tick=40,
                        window_start_ns=1_000, window_end_ns=2_000, memory_slot=0, memory_size=1)
    values = event_fields(task, event)
    assert _as_message_fields(values) == fields
    assert values["header_stamp_ns"] == 2_000 and values["window_start_ns"] == 1_000 and values["trigger"] == "threshold"
