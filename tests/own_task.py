"""A lab's own task, as README "Training on your own recordings" has a user write it: a two-skill task
YAML that is no built-in task, and small annotated recordings of it on the driver topics.

The recordings are learnable on purpose (as the training tests' exports): the camera's red level is
the active skill's progress and its green level names the skill; the GelSight frames brighten while
the ball is squeezed. ``bad_frames`` puts refused frames (a YUV 4:2:2 image, which the nodes and export
refuse) at given indices of the left GelSight stream, as a flaky driver or a damaged recording would.
"""

from __future__ import annotations

from pathlib import Path
from typing import Sequence

import numpy as np
import yaml

from skillformer_core.recordings.annotations import EpisodeAnnotation, SkillInstance
from skillformer_core.bag import IMAGE_TYPE, BagWriter
from skillformer_core.bag.cdr import COMPRESSED_IMAGE_TYPE, encode_compressed_cdr
from skillformer_core.streams import DEFAULT_RGB_TOPIC, DEFAULT_TACTILE_LEFT_TOPIC, DEFAULT_TACTILE_RIGHT_TOPIC
from skillformer_core.tasks import TaskSpec, task_from_dict

T0_NS = 1_700_000_000_000_000_000
PERIOD_NS = 40_000_000  # 25 Hz, every stream
FRAME = (32, 24)  # (W, H) recorded; exported smaller

TASK = {
    "name": "grasp_squeeze",
    "description": "grasp the foam ball and squeeze it",
    "memory_slots": 1,
    "start": "grasp ball",
    "skills": [
        {"name": "grasp ball", "progress_type": "continuous", "next": "squeeze ball"},
        {"name": "squeeze ball", "progress_type": "discrete"},
    ],
}


def write_task(path: Path) -> TaskSpec:
    """The task YAML a user writes (like config/tasks/*.yaml)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("# A lab's own task: grasp a foam ball, then squeeze it (tactile).\n"
                    + yaml.safe_dump(TASK, sort_keys=False))
    return task_from_dict(TASK, str(path))


def write_recording(path: Path, episode: str, ticks: int = 50, grasp_share: float = 0.6,
                    bad_frames: Sequence[int] = (), seed: int = 0,
                    corrupt_jpeg: Sequence[int] | None = None) -> EpisodeAnnotation:
    """A recording of ``ticks`` frames per stream with its annotations.json; returns the annotation.

    ``bad_frames``: ticks whose left GelSight frame is refused on arrival (yuv422). ``corrupt_jpeg``: the
    camera is written as JPEG, and these ticks' payloads do not decode (their whole set is dropped)."""
    task = task_from_dict(TASK)
    rng = np.random.default_rng(seed)
    w, h = FRAME
    split = int(ticks * grasp_share)
    stamps = T0_NS + np.arange(ticks, dtype=np.int64) * PERIOD_NS
    grasp = SkillInstance("grasp ball", task.skill("grasp ball").progress_type, int(stamps[0]), int(stamps[split - 1]))
    squeeze = SkillInstance("squeeze ball", task.skill("squeeze ball").progress_type, int(stamps[split]),
                            int(stamps[-1]))
    annotation = EpisodeAnnotation(task.name, episode, (grasp, squeeze))
    with BagWriter(path) as bag:
        for topic in (DEFAULT_RGB_TOPIC, DEFAULT_TACTILE_LEFT_TOPIC, DEFAULT_TACTILE_RIGHT_TOPIC):
            bag.add_image_topic(topic, compressed=topic == DEFAULT_RGB_TOPIC and corrupt_jpeg is not None)
        for k in range(ticks):
            squeezing = k >= split
            progress = (k - split) / max(ticks - split - 1, 1) if squeezing else k / max(split - 1, 1)
            noise = rng.integers(0, 10, size=(h, w, 3))
            rgb = np.zeros((h, w, 3), dtype=np.int64)
            rgb[..., 0] = int(progress * 200)
            rgb[..., 1] = 60 if squeezing else 20
            rgb[: h // 2, :, 2] = 90
            rgb = np.clip(rgb + noise, 0, 255).astype(np.uint8)
            contact = 150 * progress if squeezing else 0.0
            tactile = np.clip(70 + noise * 2 + contact, 0, 255).astype(np.uint8)
            capture = int(stamps[k])
            if corrupt_jpeg is None:
                bag.write_image(DEFAULT_RGB_TOPIC, capture, rgb, "rgb8", log_time_ns=capture + 2_000_000)
            elif k in corrupt_jpeg:
                cdr = encode_compressed_cdr(capture, "", "rgb8; jpeg compressed bgr8", b"\xff\xd8\xff\xe0 not a jpeg")
                bag.write_raw(DEFAULT_RGB_TOPIC, COMPRESSED_IMAGE_TYPE, cdr, capture + 2_000_000)
            else:
                bag.write_compressed(DEFAULT_RGB_TOPIC, capture, rgb, "jpeg", log_time_ns=capture + 2_000_000)
            if k in bad_frames:
                _write_refused(bag, DEFAULT_TACTILE_LEFT_TOPIC, capture + 5_000_000, w, h)
            else:
                bag.write_image(DEFAULT_TACTILE_LEFT_TOPIC, capture + 5_000_000, tactile, "bgr8",
                                log_time_ns=capture + 7_000_000)
            bag.write_image(DEFAULT_TACTILE_RIGHT_TOPIC, capture + 6_000_000, tactile, "bgr8",
                            log_time_ns=capture + 8_000_000)
        bag.add_json("annotations.json", annotation.to_dict())
    return annotation


def _write_refused(bag: BagWriter, topic: str, stamp_ns: int, width: int, height: int) -> None:
    """A ``yuv422`` image: valid CDR with a consistent size, refused by every decoder of the project."""
    store = bag.typestore
    sec, nanosec = divmod(stamp_ns, 1_000_000_000)
    header = store.types["std_msgs/msg/Header"](stamp=store.types["builtin_interfaces/msg/Time"](sec=sec, nanosec=nanosec),
                                                frame_id="")
    msg = store.types[IMAGE_TYPE](header=header, height=height, width=width, encoding="yuv422", is_bigendian=0,
                                  step=width * 2, data=np.zeros(width * 2 * height, dtype=np.uint8))
    bag.write_raw(topic, IMAGE_TYPE, msg, stamp_ns + 2_000_000)
