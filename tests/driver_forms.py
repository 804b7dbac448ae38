"""Recordings in exactly the form real drivers publish, for the offline and live driver tests.

* GelSight's own ROS 2 example (gelsightinc/gsrobotics ``examples/ros/showimages_ros2.py``): one
  ``sensor_msgs/Image`` per sensor on ``/gsmini_rawimg_<i>``, encoding ``passthrough`` holding the BGR
  frame, header never stamped (0, frame_id ''), both sensors published from one 20 Hz timer callback.
* realsense-ros: ``/camera/camera/color/image_raw``, rgb8, capture-stamped, at a WxHxFPS profile (15 Hz here).

Log (receipt) times are the publish times plus a small transport delay, as ``skillformer-bag record``
writes them. Frames are :func:`~skillformer_core.recordings.pattern_bags.pattern_frame` crops, so exported frames
can be checked pixel by pixel.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from skillformer_core.recordings.annotations import EpisodeAnnotation, SkillInstance
from skillformer_core.bag import BagWriter
from skillformer_core.recordings.pattern_bags import pattern_frame
from skillformer_core.tasks import builtin_task

RGB_TOPIC = "/camera/camera/color/image_raw"
GS_TOPICS = ("/gsmini_rawimg_0", "/gsmini_rawimg_1")
T0_NS = 1_700_000_000_000_000_000


@dataclass
class DriverBag:
    path: Path
    #: per stream (rgb, left, right): (frame index, header stamp, log time) as written
    frames: tuple[list[tuple[int, int, int]], ...]


def write_driver_bag(path: Path, episode: str = "ep_gs", duration_s: float = 3.0, rgb_hz: float = 15.0,
                     tactile_hz: float = 20.0, rgb_size: tuple[int, int] = (96, 72),
                     tactile_size: tuple[int, int] = (80, 60), task: str = "lamp_replacement") -> DriverBag:
    """A realsense-ros camera and two gsrobotics-example GelSight streams, with annotations.json."""
    events = []  # (log_ns, stream, index, header_stamp)
    rgb_period = round(1e9 / rgb_hz)
    for k in range(int(duration_s * rgb_hz)):
        capture = T0_NS + k * rgb_period
        events.append((capture + 4_000_000, 0, k, capture))
    tac_period = round(1e9 / tactile_hz)
    for k in range(int(duration_s * tactile_hz)):
        published = T0_NS + 7_000_000 + k * tac_period  # one timer callback publishes both sensors
        events.append((published + 2_000_000, 1, k, 0))
        events.append((published + 2_400_000, 2, k, 0))
    events.sort()
    frames: tuple[list, list, list] = ([], [], [])
    spec = builtin_task(task)
    end_ns = max(e[0] for e in events)
    span = (end_ns - T0_NS) // spec.num_skills
    skills = tuple(SkillInstance(name, spec.skill(name).progress_type, T0_NS + i * span, T0_NS + (i + 1) * span - 1, 1)
                   for i, name in enumerate(spec.skill_names))
    annotation = EpisodeAnnotation(task=spec.name, episode=episode, skills=skills)
    with BagWriter(path) as bag:
        bag.add_image_topic(RGB_TOPIC)
        for topic in GS_TOPICS:
            bag.add_image_topic(topic)
        for log_ns, stream, index, stamp in events:
            if stream == 0:
                bag.write_image(RGB_TOPIC, stamp, pattern_frame(0, index, rgb_size), "rgb8",
                                frame_id="camera_color_optical_frame", log_time_ns=log_ns)
            else:
                bag.write_image(GS_TOPICS[stream - 1], stamp, pattern_frame(stream, index, tactile_size),
                                "passthrough", frame_id="", log_time_ns=log_ns, passthrough="bgr8")
            frames[stream].append((index, stamp, log_ns))
        bag.add_json("annotations.json", annotation.to_dict())
    return DriverBag(path, frames)


#: The driver form of issue #16: camera 30 Hz stamped at capture; GelSight 25 Hz stamped at publish time,
#: 5-28 ms after capture (lag 16.5 +- 11.5 ms), 2% of tactile frames dropped.
ISSUE16_FORM = dict(rgb_hz=30.0, tactile_hz=25.0, tactile_lag_ms=16.5, tactile_jitter_ms=11.5, drop_probability=0.02)


def driver_form_arrivals(seed: int, duration_s: float = 20.0, camera_latency_ms: tuple[float, float] = (3.0, 12.0),
                         tactile_latency_ms: tuple[float, float] = (0.5, 2.0),
                         tactile_phases_ms: tuple[float, float] | None = None) -> list[tuple[int, int, int]]:
    """``(arrival_ns, stream, stamp_ns)`` in arrival order for :data:`ISSUE16_FORM` (no pixels).

    The stamps are :func:`~skillformer_core.recordings.pattern_bags.pattern_timing`'s. A camera frame arrives
    ``camera_latency_ms`` (uniform) after its capture stamp and a GelSight frame ``tactile_latency_ms``
    after its publish stamp, each stream in order. ``tactile_phases_ms`` fixes where in the 40 ms period
    the left and right sensors capture (default: random per seed, as two free-running sensors are).
    """
    from skillformer_core.recordings.pattern_bags import PatternBagSpec, pattern_timing, receive_order

    spec = PatternBagSpec(episode=f"form_{seed}", duration_s=duration_s, seed=seed, **ISSUE16_FORM)  # type: ignore[arg-type]
    timing = pattern_timing(spec)
    if tactile_phases_ms is not None:
        period_ns = round(1e9 / spec.tactile_hz)
        first = {s: min(stamp - index * period_ns for _, st, index, stamp in timing if st == s) for s in (1, 2)}
        timing = [(log, s, k, t if s == 0 else t - first[s] + spec.start_ns + round(tactile_phases_ms[s - 1] * 1e6))
                  for log, s, k, t in timing]
    return receive_order(timing, (camera_latency_ms, tactile_latency_ms, tactile_latency_ms), seed=1000 + seed)
