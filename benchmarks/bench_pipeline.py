"""End-to-end latency of the live pipeline while a recording plays at 1x: sensor message -> progress.

For each task, a recording (the sample bag in ``bags/`` by default, or ``--bag``) is played by
``skillformer-bag play`` at its original timing through ``skillformer-sync`` and ``skillformer-infer``
(real processes, started by the launcher with the shipped node parameter files and the shipped CPU
checkpoint of the task). This process listens beside them, on the same three sensor topics the
synchronizer subscribes to and on ``/skill_progress``:

- every sensor message's arrival time is recorded under its header stamp;
- a ``SkillProgress`` carries the stamp of the newest observation it used (``header.stamp``), so
  ``arrival(progress) - arrival(sensor message with that stamp)`` is the end-to-end latency from the
  moment the newest sensor message of the tick was available on the wire to the moment its progress
  was. Both arrivals are seen by this one process, on one clock, so the player's own timing error and
  the delivery to the synchronizer cancel out; what is measured is sync waiting + synced-message hop
  + queueing + compute + publish.

Also reported: the inference node's own compute latency per tick (``SkillProgress.latency_ms``),
progress messages received vs. the synchronized sets an offline export of the same recording gives,
and the load average (the machines are shared: compare tasks and runs only within one run).

    .venv/bin/python benchmarks/bench_pipeline.py                      # all three sample bags, 2 loops
    .venv/bin/python benchmarks/bench_pipeline.py --tasks lamp_replacement --loops 5 --out e2e.json
    .venv/bin/python benchmarks/bench_pipeline.py --settings approximate/fp32 latest/bf16   # side by side
    .venv/bin/python benchmarks/bench_pipeline.py --tasks lamp_replacement --driver-form-bag 30 \
        --settings approximate/fp32 approximate@5/fp32 latest/fp32              # issue #16's driver form

``--settings`` compares node settings (skillformer-sync's ``sync_policy``, ``approximate@P`` for
ApproximateTime with age penalty P / skillformer-infer's ``precision`` / the process layout: two
processes, or the synchronizer inside the inference node) in one run, alternating loop by loop so load
changes hit every setting alike. Per setting it also reports the progress rate the listener saw and the
longest gap between two progress messages.

``--driver-form-bag S`` plays, instead of a sample bag, an S-second pattern recording in issue #16's
driver form (camera 640x480 at 30 Hz stamped at capture, raw or with ``--driver-form-jpeg`` JPEG; GelSight
320x240 at 25 Hz stamped at publish time 5-28 ms after capture, 2% lost), written to a temporary folder.

Target (issue #5): end-to-end p99 <= 25 ms at the 25-30 Hz sensor rates.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np
import yaml

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from skillformer_core.bag import BagReader  # noqa: E402
from skillformer_core.tasks import builtin_task_names  # noqa: E402

NS = 1_000_000_000


def sensor_topics(bag: Path) -> dict[str, tuple[str, str]]:
    """topic -> (role, message type) of the three sensor streams of a recording."""
    with BagReader(bag) as reader:
        topics = dict(reader.topics)
    out: dict[str, tuple[str, str]] = {}
    for topic, msgtype in topics.items():
        role = "rgb" if "camera" in topic else "tactile_left" if "left" in topic else \
            "tactile_right" if "right" in topic else None
        if role is not None:
            out[topic] = (role, msgtype)
    if sorted(r for r, _ in out.values()) != ["rgb", "tactile_left", "tactile_right"]:
        raise SystemExit(f"{bag}: cannot find the three sensor topics in {sorted(topics)}")
    return out


LAYOUTS = ("two_process", "in_process")


def launch_document(bag: Path, checkpoint: Path, task: str, topics: dict[str, tuple[str, str]],
                    num_threads: int | None, sync_policy: str = "approximate",
                    precision: str = "fp32", layout: str = "two_process", age_penalty: float = 0.0) -> dict[str, Any]:
    """``layout``: "two_process" (skillformer-sync -> SyncedObservation -> skillformer-infer, the default
    deployment) or "in_process" (skillformer-infer subscribes to the sensors and synchronizes itself)."""
    by_role = {role: (topic, "compressed" if t.endswith("CompressedImage") else "raw")
               for topic, (role, t) in topics.items()}
    sensor_params = {"rgb_topic": by_role["rgb"][0], "rgb_transport": by_role["rgb"][1],
                     "tactile_left_topic": by_role["tactile_left"][0],
                     "tactile_right_topic": by_role["tactile_right"][0],
                     "tactile_transport": by_role["tactile_left"][1], "sync_policy": sync_policy,
                     "age_penalty": age_penalty}
    infer_params: dict[str, Any] = {"checkpoint": str(checkpoint), "task": task, "precision": precision}
    if num_threads is not None:
        infer_params["num_threads"] = num_threads
    processes: list[dict[str, Any]] = []
    if layout == "in_process":
        infer_params.update(sensor_params, input_mode="in_process")
        wait_for_topics: dict[str, int] = {}
    else:
        processes.append({"name": "sync", "module": "skillformer_ros.sync_node",
                          "params_file": str(ROOT / "config/nodes/sync.yaml"), "params": sensor_params,
                          "required": True})
        wait_for_topics = {"/skillformer/synced_observation": 1}
    processes += [
        {"name": "infer", "module": "skillformer_ros.infer_node",
         "params_file": str(ROOT / "config/nodes/infer.yaml"), "params": infer_params, "required": True},
        # Two subscribers per sensor topic: the synchronizer (or the in-process inference node) and this listener.
        {"name": "player", "bag_play": {"bag": str(bag), "rate": 1.0, "wait_for_subscribers": 2,
                                        "wait_for_topics": wait_for_topics,
                                        "wait_timeout_s": 60.0, "delay_s": 3.0},
         "exit_when_done": True},
    ]
    return {"name": f"bench_pipeline_{task}", "env": {"ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"},
            "exit_grace_s": 2.0, "processes": processes}


class Listener:
    """Records arrival times of sensor messages (by stamp) and of progress messages."""

    def __init__(self, topics: dict[str, tuple[str, str]]) -> None:
        import rclpy
        from rclpy.node import Node
        from sensor_msgs.msg import CompressedImage, Image
        from skillformer_msgs.msg import SkillProgress

        from skillformer_ros.qos import progress_qos, sensor_input_qos

        rclpy.init()
        self._rclpy = rclpy
        self.node = Node("bench_pipeline_listener")
        self.sensor_arrival: dict[int, float] = {}
        self.progress: list[tuple[int, float, float]] = []  # (stamp_ns, arrival_s, compute latency ms)
        self._lock = threading.Lock()
        for topic, (_, msgtype) in topics.items():
            cls = CompressedImage if msgtype.endswith("CompressedImage") else Image
            self.node.create_subscription(cls, topic, self._on_sensor, sensor_input_qos("best_effort", 50))
        self.node.create_subscription(SkillProgress, "/skill_progress", self._on_progress, progress_qos())

    @staticmethod
    def _stamp(msg: Any) -> int:
        return int(msg.header.stamp.sec) * NS + int(msg.header.stamp.nanosec)

    def _on_sensor(self, msg: Any) -> None:
        now = time.perf_counter()
        stamp = self._stamp(msg)
        with self._lock:
            self.sensor_arrival.setdefault(stamp, now)

    def _on_progress(self, msg: Any) -> None:
        now = time.perf_counter()
        with self._lock:
            self.progress.append((self._stamp(msg), now, float(msg.latency_ms)))

    def spin_until(self, done: threading.Event) -> None:
        from rclpy.executors import SingleThreadedExecutor

        executor = SingleThreadedExecutor()
        executor.add_node(self.node)
        while not done.is_set():
            executor.spin_once(timeout_sec=0.05)
        executor.remove_node(self.node)

    def close(self) -> None:
        self.node.destroy_node()
        self._rclpy.shutdown()


def _stats(values: list[float]) -> dict[str, float]:
    if not values:
        return {"n": 0}
    a = np.asarray(values, dtype=np.float64)
    return {"n": int(a.size), "p50_ms": round(float(np.percentile(a, 50)), 2),
            "p90_ms": round(float(np.percentile(a, 90)), 2), "p99_ms": round(float(np.percentile(a, 99)), 2),
            "max_ms": round(float(a.max()), 2), "mean_ms": round(float(a.mean()), 2)}


def run_task(task: str, bag: Path, checkpoint: Path, loops: int, num_threads: int | None,
             verbose: bool, sync_policy: str = "approximate", precision: str = "fp32",
             keep_samples: bool = False, layout: str = "two_process", age_penalty: float = 0.0) -> dict[str, Any]:
    topics = sensor_topics(bag)
    e2e: list[float] = []
    compute: list[float] = []
    received = 0
    unmatched = 0
    rates: list[float] = []
    gaps: list[float] = []
    for loop in range(loops):
        listener = Listener(topics)
        done = threading.Event()
        spinner = threading.Thread(target=listener.spin_until, args=(done,), daemon=True)
        spinner.start()
        with tempfile.TemporaryDirectory() as tmp:
            spec = Path(tmp) / "launch.yaml"
            spec.write_text(yaml.safe_dump(launch_document(bag, checkpoint, task, topics, num_threads,
                                                           sync_policy, precision, layout, age_penalty)))
            out = None if verbose else subprocess.DEVNULL
            code = subprocess.run([sys.executable, "-m", "skillformer_ros.launch", str(spec)],
                                  cwd=ROOT, stdout=out, stderr=out).returncode
        time.sleep(0.5)  # the last progress messages in flight
        done.set()
        spinner.join()
        listener.close()
        if code != 0:
            raise SystemExit(f"{task}: the launch session failed with exit code {code} (rerun with --verbose)")
        for stamp, arrival, latency in listener.progress:
            sent = listener.sensor_arrival.get(stamp)
            if sent is None:
                unmatched += 1
                continue
            e2e.append((arrival - sent) * 1e3)
            compute.append(latency)
        received += len(listener.progress)
        arrivals = np.asarray(sorted(a for _, a, _ in listener.progress))
        if arrivals.size > 1:
            rates.append((arrivals.size - 1) / float(arrivals[-1] - arrivals[0]))
            gaps.append(float(np.diff(arrivals).max()) * 1e3)
        print(f"  {task} [{sync_policy}/{precision}/{layout}] loop {loop + 1}/{loops}: {len(listener.progress)} "
              "progress messages", flush=True)
    result = {
        "bag": str(bag.relative_to(ROOT) if bag.is_relative_to(ROOT) else bag),
        "checkpoint": str(checkpoint.relative_to(ROOT) if checkpoint.is_relative_to(ROOT) else checkpoint),
        "loops": loops,
        "progress_messages": received,
        "unmatched_stamps": unmatched,
        "sync_policy": sync_policy,
        "age_penalty": age_penalty,
        "progress_rate_hz": [round(r, 2) for r in rates],
        "max_progress_gap_ms": [round(g, 1) for g in gaps],
        "precision": precision,
        "layout": layout,
        "num_threads": num_threads,
        "end_to_end": _stats(e2e),
        "compute": _stats(compute),
    }
    if keep_samples:
        result["samples"] = {"end_to_end": e2e, "compute": compute}
    return result


def _merge(parts: list[dict[str, Any]]) -> dict[str, Any]:
    """One setting's loops (each a run_task result with samples) as one result."""
    e2e = [x for p in parts for x in p["samples"]["end_to_end"]]
    compute = [x for p in parts for x in p["samples"]["compute"]]
    merged = {k: v for k, v in parts[0].items() if k != "samples"}
    merged.update(loops=len(parts), progress_messages=sum(p["progress_messages"] for p in parts),
                  progress_rate_hz=[r for p in parts for r in p["progress_rate_hz"]],
                  max_progress_gap_ms=[g for p in parts for g in p["max_progress_gap_ms"]],
                  unmatched_stamps=sum(p["unmatched_stamps"] for p in parts),
                  end_to_end=_stats(e2e), compute=_stats(compute))
    return merged


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--tasks", nargs="+", default=builtin_task_names())
    parser.add_argument("--bag", type=Path, default=None, help="recording to play (default: bags/<task>_0000)")
    parser.add_argument("--loops", type=int, default=2, help="times the recording is played per task")
    parser.add_argument("--threads", type=int, default=None, help="inference node torch threads (default: infer.yaml)")
    parser.add_argument("--settings", nargs="+", default=["approximate/fp32"],
                        metavar="POLICY/PRECISION[/LAYOUT[/THREADS]]",
                        help="node settings to compare side by side, each sync_policy/precision[/layout[/threads]] "
                             "(default approximate/fp32; layout two_process (default) or in_process; threads: the "
                             "inference node's torch threads, default --threads), e.g. approximate/fp32 "
                             "latest/bf16 approximate/fp32/in_process latest/fp32/in_process/1")
    parser.add_argument("--driver-form-bag", type=float, default=0.0, metavar="SECONDS",
                        help="play a SECONDS-long pattern recording in issue #16's driver form (written to a "
                             "temporary folder) instead of the sample bags")
    parser.add_argument("--driver-form-jpeg", action="store_true", help="the driver-form camera as JPEG")
    parser.add_argument("--out", type=Path, default=None, help="also write the JSON here")
    parser.add_argument("--verbose", action="store_true", help="show the nodes' output")
    args = parser.parse_args(argv)
    settings = []
    for text in args.settings:
        fields = text.split("/")
        policy, precision = fields[0], fields[1] if len(fields) > 1 else ""
        policy, _, penalty_text = policy.partition("@")
        try:
            age_penalty = float(penalty_text) if penalty_text else 0.0
        except ValueError:
            raise SystemExit(f"--settings {text!r}: the age penalty after '@' must be a number") from None
        layout = fields[2] if len(fields) > 2 else "two_process"
        threads_text = fields[3] if len(fields) > 3 else ""
        if len(fields) > 4 or policy not in ("approximate", "latest") or precision not in ("fp32", "bf16", "mixed") \
                or layout not in LAYOUTS or (threads_text and not (threads_text.isdigit() and int(threads_text) > 0)):
            raise SystemExit(f"--settings {text!r}: expected approximate|latest / fp32|bf16|mixed "
                             f"[/ {'|'.join(LAYOUTS)} [/ threads > 0]]")
        threads = int(threads_text) if threads_text else args.threads
        settings.append((text, policy, precision, layout, threads, age_penalty))
    load_before = os.getloadavg()
    results: dict[str, Any] = {}
    scratch = tempfile.TemporaryDirectory(prefix="bench_pipeline_")
    for task in args.tasks:
        bag = args.bag if args.bag is not None else ROOT / "bags" / f"{task}_0000"
        if args.driver_form_bag:
            from skillformer_core.recordings.pattern_bags import PatternBagSpec, write_pattern_bag

            spec = PatternBagSpec(episode=f"{task}_driver_form", task=task, duration_s=args.driver_form_bag,
                                  tactile_lag_ms=16.5, tactile_jitter_ms=11.5, drop_probability=0.02,
                                  rgb_compressed="jpeg" if args.driver_form_jpeg else None)
            bag = write_pattern_bag(Path(scratch.name) / spec.episode, spec).path
        checkpoint = ROOT / "checkpoints" / f"cpu_{task}"
        # Settings alternate loop by loop, so a change of machine load hits all of them alike.
        runs: dict[str, list[dict[str, Any]]] = {name: [] for name, *_ in settings}
        for _ in range(args.loops):
            for name, policy, precision, layout, threads, age_penalty in settings:
                runs[name].append(run_task(task, bag, checkpoint, 1, threads, args.verbose, policy, precision,
                                           keep_samples=True, layout=layout, age_penalty=age_penalty))
        results[task] = {name: _merge(parts) for name, parts in runs.items()}
    scratch.cleanup()
    doc = {
        "benchmark": "bench_pipeline",
        "machine": {"cpus": os.cpu_count(), "platform": platform.platform(), "python": platform.python_version()},
        "load_before": [round(x, 2) for x in load_before],
        "load_after": [round(x, 2) for x in os.getloadavg()],
        "target": {"end_to_end_p99_ms": 25.0},
        "tasks": results,
    }
    text = json.dumps(doc, indent=2)
    print(text)
    if args.out is not None:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        tmp = args.out.with_suffix(args.out.suffix + ".tmp")
        tmp.write_text(text + "\n")
        tmp.replace(args.out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
