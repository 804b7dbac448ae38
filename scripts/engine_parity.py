"""Both inference engines on the shipped checkpoints and the sample recordings: largest progress difference
and whether the events are the same, per checkpoint and episode (one JSON document on stdout).

    .venv/bin/python scripts/engine_parity.py                       # every checkpoints/cpu_* model
    .venv/bin/python scripts/engine_parity.py --checkpoints checkpoints/cpu_lamp_replacement --episodes 3

Each checkpoint runs on its task's sample bag (``bags/<task>_0000``, exported at the model's input size)
and on the first ``--episodes`` episodes of ``data/export_test/<task>`` where that export exists, tick by
tick through :class:`~skillformer_core.estimator.online.OnlineEstimator` with the torch engine and with the
onnxruntime engine (graphs in a temporary cache, so nothing is written next to the checkpoints).
Events are the same when every field but the triggering progress is equal and that progress agrees to
1e-4, as the tests demand (``tests/core/engine/test_onnxruntime_engine.py``).
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from skillformer_core.recordings.dataset import EpisodeData, open_dataset  # noqa: E402
from skillformer_core.engine.onnxruntime_engine import OnnxRuntimeEngine  # noqa: E402
from skillformer_core.recordings.export import ExportConfig, export_bag  # noqa: E402
from skillformer_core.model import load_checkpoint  # noqa: E402
from skillformer_core.estimator.online import EpisodeRun, OnlineEstimator, run_episode  # noqa: E402
from skillformer_core.live.runtime import task_for  # noqa: E402


def _same_events(a: EpisodeRun, b: EpisodeRun, atol: float = 1e-4) -> bool:
    def fields(run: EpisodeRun) -> list[dict[str, Any]]:
        return [{k: v for k, v in e.to_dict().items() if k != "progress"} for e in run.events]

    return fields(a) == fields(b) and all(abs(x.progress - y.progress) <= atol for x, y in zip(a.events, b.events))


def _episodes(task: str, sizes: tuple[tuple[int, int], tuple[int, int]], count: int, out: Path) -> list[Any]:
    episodes: list[Any] = []
    bag = ROOT / "bags" / f"{task}_0000"
    if bag.is_dir():
        config = ExportConfig(rgb_size=sizes[0], tactile_size=sizes[1])
        episodes.append(("bags/" + bag.name, EpisodeData.open(export_bag(bag, out / "_".join(map(str, sizes[0])),
                                                                        config=config, overwrite=True))))
    export = ROOT / "data" / "export_test" / task
    if (export / "index.json").is_file():
        episodes += [(f"data/export_test/{task}/{e.episode}", e) for e in open_dataset(export)[:count]]
    return episodes


def check(path: Path, count: int, work: Path, threads: int) -> dict[str, Any]:
    loaded = load_checkpoint(path)
    task = task_for(loaded)
    embeddings = loaded.embeddings_for(task)
    config = loaded.model.config
    engine = OnnxRuntimeEngine.for_checkpoint(path, loaded.model, work / "onnx", num_threads=threads)
    torch_run = OnlineEstimator(loaded.model, task, embeddings)
    onnx_run = OnlineEstimator(loaded.model, task, embeddings, engine=engine)
    sizes = (tuple(config.rgb_encoder.image_size), tuple(config.tactile_encoder.image_size))
    rows = []
    for name, episode in _episodes(task.name, sizes, count, work / "export"):
        a, b = run_episode(torch_run, episode), run_episode(onnx_run, episode)
        rows.append({"episode": name, "ticks": a.num_ticks, "max_abs_diff": float(np.abs(a.progress - b.progress).max()),
                     "events": len(a.events), "same_events": _same_events(a, b)})
    return {"task": task.name, "encoders": [config.rgb_encoder.kind, config.tactile_encoder.kind if
                                            config.use_tactile else None],
            "fusion": config.fusion, "episodes": rows,
            "max_abs_diff": max((r["max_abs_diff"] for r in rows), default=None),
            "ticks": sum(r["ticks"] for r in rows), "all_events_same": all(r["same_events"] for r in rows)}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--checkpoints", nargs="+", type=Path,
                        default=sorted((ROOT / "checkpoints").glob("cpu_*")), metavar="DIR")
    parser.add_argument("--episodes", type=int, default=2, help="episodes of data/export_test/<task> per checkpoint")
    parser.add_argument("--threads", type=int, default=1)
    args = parser.parse_args(argv)
    torch.set_num_threads(args.threads)
    started = time.perf_counter()
    document: dict[str, Any] = {"checkpoints": {}}
    with tempfile.TemporaryDirectory(prefix="engine-parity-") as tmp:
        for path in args.checkpoints:
            document["checkpoints"][path.name] = check(path, args.episodes, Path(tmp), args.threads)
            print(f"{path.name}: {document['checkpoints'][path.name]['max_abs_diff']:.2e}", file=sys.stderr)
    results = document["checkpoints"].values()
    document["max_abs_diff"] = max(r["max_abs_diff"] for r in results if r["max_abs_diff"] is not None)
    document["ticks"] = sum(r["ticks"] for r in results)
    document["all_events_same"] = all(r["all_events_same"] for r in results)
    document["events"] = sum(row["events"] for r in results for row in r["episodes"])
    document["seconds"] = time.perf_counter() - started
    print(json.dumps(document, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
