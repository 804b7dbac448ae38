"""``make demo``: the main job on the embedded default, end to end.

1. Finds the shipped sample recordings under ``bags/`` (synthetic UMI-Tac episodes, one per task;
   regenerated if missing) and the shipped checkpoints under ``checkpoints/``.
2. Plays one recording through the real nodes in separate processes, exactly as on the robot:
   ``skillformer-bag play`` -> ``skillformer-sync`` -> ``skillformer-infer`` -> the example planner,
   all started and stopped by ``skillformer-launch``. The planner prints the progress it receives
   and every skill event.
3. Evaluates every shipped checkpoint on the sample recordings with ``skillformer-bag eval`` (causal,
   online-style) into ``artifacts/demo/eval/<task>/``.
4. Writes the project report from what this checkout has (``make report``: the demo evaluation, the
   training cost of the shipped checkpoints, and results / robustness / benchmarks where they have been
   run) to ``artifacts/report/report.md`` and ``report.html``.

Usage: ``python -m skillformer_ros.demo [--task lamp_replacement] [--rate 1.0] [--skip-nodes]``
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from pathlib import Path
from typing import Sequence

from skillformer_core.bag import BagReader, find_bags
from skillformer_core.errors import SkillformerError
from skillformer_core.live.launch_spec import launch_spec_from_dict
from skillformer_core.tasks import builtin_task_names
from skillformer_core.streams import STREAMS

__all__ = ["main", "demo_launch_spec"]

ROOT = Path(__file__).resolve().parents[1]
BAGS = ROOT / "bags"
CHECKPOINTS = ROOT / "checkpoints"
OUT = ROOT / "artifacts" / "demo"


def _sensor_topics(bag: Path) -> dict[str, tuple[str, str]]:
    """role -> (topic, transport) read from the recording itself (raw Image or CompressedImage)."""
    with BagReader(bag) as reader:
        topics = dict(reader.topics)
    roles: dict[str, tuple[str, str]] = {}
    for topic, msgtype in topics.items():
        transport = "compressed" if msgtype.endswith("CompressedImage") else "raw"
        if "camera" in topic:
            roles["rgb"] = (topic, transport)
        elif "left" in topic:
            roles["tactile_left"] = (topic, transport)
        elif "right" in topic:
            roles["tactile_right"] = (topic, transport)
    missing = set(STREAMS) - set(roles)
    if missing:
        raise SkillformerError(f"{bag}: no topic for {sorted(missing)}; topics: {sorted(topics)}")
    return roles


#: What the player waits for before the first message: the inference node subscribed to the
#: synchronizer's output, and the planner to the progress (model loading takes seconds on a loaded machine).
READY_TOPICS = {"/skillformer/synced_observation": 1, "/skill_progress": 1}


def demo_launch_spec(bag: Path, checkpoint: Path, task: str, summary: Path, rate: float = 1.0):
    """The demo session: player -> sync -> infer -> planner, as a validated launch spec."""
    roles = _sensor_topics(bag)
    sync_params = {
        "rgb_topic": roles["rgb"][0], "rgb_transport": roles["rgb"][1],
        "tactile_left_topic": roles["tactile_left"][0], "tactile_right_topic": roles["tactile_right"][0],
        "tactile_transport": roles["tactile_left"][1],
    }
    doc = {
        "name": f"demo_{task}",
        "env": {"ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"},
        "exit_grace_s": 2.0,
        "processes": [
            {"name": "sync", "module": "skillformer_ros.sync_node",
             "params_file": str(ROOT / "config/nodes/sync.yaml"), "params": sync_params, "required": True},
            {"name": "infer", "module": "skillformer_ros.infer_node",
             "params_file": str(ROOT / "config/nodes/infer.yaml"),
             "params": {"checkpoint": str(checkpoint), "task": task}, "required": True},
            {"name": "planner", "module": "skillformer_ros.planner_example",
             "args": ["--every", "25", "--summary", str(summary)]},
            # Start once the synchronizer listens to the sensors, the inference node to the synchronizer
            # and the planner to the progress (model loading can take seconds on a loaded machine), plus
            # 3 s: a subscription visible in the graph is not yet matched by every publisher.
            {"name": "player", "bag_play": {"bag": str(bag), "rate": rate, "wait_for_subscribers": 1,
                                            "wait_for_topics": dict(READY_TOPICS),
                                            "wait_timeout_s": 60.0, "delay_s": 3.0},
             "exit_when_done": True},
        ],
    }
    return launch_spec_from_dict(doc, source="skillformer_ros.demo")


def _ensure_bags() -> list[Path]:
    bags = find_bags([BAGS]) if BAGS.is_dir() else []
    if not bags:
        from . import bag_cli

        print("demo: no sample recordings in bags/; generating them (make bags)", flush=True)
        bag_cli.main(["synth", "--task", "all", "--episodes", "1", "--seed", "7", "--out", str(BAGS), "--sample"])
        bags = find_bags([BAGS])
    return sorted(bags)


def _checkpoint(task: str) -> Path:
    path = CHECKPOINTS / f"cpu_{task}"
    if not (path / "config.json").is_file():
        raise SkillformerError(f"no shipped checkpoint at {path}; run `make checkpoints` to train it")
    return path


def run_nodes(task: str, bags: list[Path], rate: float) -> dict:
    from .launch import Launcher

    bag = next((b for b in bags if b.name.startswith(task)), None)
    if bag is None:
        raise SkillformerError(f"no sample recording for {task} in {BAGS}")
    OUT.mkdir(parents=True, exist_ok=True)
    summary_path = OUT / f"planner_{task}.json"
    summary_path.unlink(missing_ok=True)
    spec = demo_launch_spec(bag, _checkpoint(task), task, summary_path, rate)
    print(f"\n=== {task}: playing {bag.name} through skillformer-sync -> skillformer-infer -> planner ===",
          flush=True)
    code = Launcher(spec).run()
    if code != 0:
        raise SkillformerError(f"the demo session for {task} failed (exit {code}); see the output above")
    if not summary_path.is_file():
        raise SkillformerError(f"the planner wrote no summary ({summary_path})")
    summary = json.loads(summary_path.read_text())
    print(f"planner received {summary['progress_messages']} progress messages for {len(summary['skills'])} "
          f"skills and {summary['event_messages']} events: "
          + ", ".join(f"{e['skill']} ({e['outcome']})" for e in summary["events"]), flush=True)
    if summary["progress_messages"] == 0:
        raise SkillformerError("the planner received no progress")
    return summary


def run_eval(bags: list[Path]) -> Path:
    """Evaluate each task's shipped checkpoint on its sample recording; return the evaluation folder."""
    from . import bag_cli

    for task in builtin_task_names():
        task_bags = [b for b in bags if b.name.startswith(task)]
        if not task_bags:
            continue
        out = OUT / "eval" / task
        # One sample recording per task ships in bags/; eval exports it at the model's input size.
        code = bag_cli.main(["eval", "--checkpoint", str(_checkpoint(task)), "--data", str(task_bags[0]),
                             "--out", str(out), "--plots", "1", "--quiet", "--label", f"SkillFormer ({task})"])
        if code != 0:
            raise SkillformerError(f"evaluation of {task} failed (exit {code})")
    return OUT / "eval"


def write_report(eval_dir: Path, out: Path | None = None, root: Path = ROOT) -> dict[str, Path]:
    """The project report (``make report``) from what the checkout at ``root`` has, with this demo's
    evaluation as its demo section; written to ``out`` (default ``<root>/artifacts/report``)."""
    from .report import default_inputs, write_project_report

    inputs = dataclasses.replace(default_inputs(root), demo=eval_dir)
    return write_project_report(out or root / "artifacts" / "report", inputs)


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="skillformer-demo", description=__doc__.splitlines()[0])
    parser.add_argument("--task", default="lamp_replacement", choices=builtin_task_names(),
                        help="the task whose sample recording is played through the nodes")
    parser.add_argument("--rate", type=float, default=1.0, help="playback rate factor")
    parser.add_argument("--skip-nodes", action="store_true", help="only run the evaluation")
    args = parser.parse_args(argv)
    try:
        bags = _ensure_bags()
        if not args.skip_nodes:
            run_nodes(args.task, bags, args.rate)
        eval_dir = run_eval(bags)
        written = write_report(eval_dir)
    except SkillformerError as exc:
        print(f"demo: error: {exc}", file=sys.stderr)
        return 2
    for task_dir in sorted(p for p in eval_dir.iterdir() if (p / "report.md").is_file()):
        print(f"\n## {task_dir.name}\n\n{(task_dir / 'report.md').read_text()}", end="")
    print(f"\ndemo: evaluations in {eval_dir.relative_to(ROOT)}/; report written to "
          f"{written['markdown'].relative_to(ROOT)} and {written['html'].relative_to(ROOT)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
