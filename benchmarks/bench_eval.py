"""Offline evaluation speed: seconds of recording evaluated per second of wall time ("x real time").

Runs :func:`skillformer_core.evaluation.run.evaluate` -- the tick-by-tick online estimator, every skill
queried on every tick, as ``skillformer-bag eval``, ``make results`` and the robustness suite run it -- on
the first episodes of an export root with each inference engine, the engines interleaved episode by
episode in one process so both see the same machine load, and prints one JSON object::

    .venv/bin/python benchmarks/bench_eval.py --checkpoint checkpoints/cpu_lamp_replacement \
        --data data/export_test/lamp_replacement --episodes 2 --threads 1

``x_realtime`` is recording seconds (tick stamps' span) / wall seconds of the evaluation; ``ms_per_tick``
its wall time per tick. The ONNX graphs are exported (or found in the cache) before timing. Both engines'
overall MSE is printed too: they must agree to float rounding.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402
import torch  # noqa: E402

from skillformer_core.engine import ENGINES, make_engine  # noqa: E402
from skillformer_core.estimator.online import AHEAD_TICKS  # noqa: E402
from skillformer_core.evaluation.run import evaluate  # noqa: E402
from skillformer_core.model.resolve import resolve_model  # noqa: E402
from skillformer_core.recordings.dataset import open_dataset  # noqa: E402


def _seconds(episode: Any) -> float:
    stamps = np.asarray(episode.tick_stamps_ns, dtype=np.int64)
    if stamps.size < 2:
        return 0.0
    # the span plus one tick period: T ticks cover T periods of recording
    return float(stamps[-1] - stamps[0]) / 1e9 * stamps.size / (stamps.size - 1)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--checkpoint", type=Path, action="append", required=True,
                        help="checkpoint directory (repeat for several)")
    parser.add_argument("--data", type=Path, action="append", required=True,
                        help="export root of each --checkpoint's task (one, or one per checkpoint)")
    parser.add_argument("--split", default="test")
    parser.add_argument("--episodes", type=int, default=2, help="first N episodes of the split (default 2)")
    parser.add_argument("--engines", nargs="+", choices=ENGINES, default=list(ENGINES))
    parser.add_argument("--modes", nargs="+", choices=("oracle", "tracker"), default=["tracker"],
                        help="active sources to evaluate (default tracker)")
    parser.add_argument("--threads", type=int, default=1, help="torch intra-op threads (default 1)")
    parser.add_argument("--ahead-ticks", type=int, nargs="+", default=[AHEAD_TICKS], metavar="N",
                        help="frames of N coming ticks encoded in one call (run_episode's ahead_ticks; "
                             f"default {AHEAD_TICKS}; 1 = tick by tick); several are interleaved")
    parser.add_argument("--out", type=Path, default=None, help="also write the JSON here")
    args = parser.parse_args(argv)
    if len(args.data) not in (1, len(args.checkpoint)):
        parser.error(f"give --data once or once per --checkpoint ({len(args.checkpoint)})")
    torch.set_num_threads(args.threads)
    result: dict[str, Any] = {"cpus": os.cpu_count(), "threads": args.threads, "load_average": os.getloadavg(),
                              "models": {}}
    for i, checkpoint in enumerate(args.checkpoint):
        data = args.data[i if len(args.data) > 1 else 0]
        episodes = open_dataset(data, split=args.split)[: args.episodes]
        if not episodes:
            parser.error(f"{data}: no {args.split} episodes")
        resolved = resolve_model(checkpoint)
        for engine in args.engines:  # export / load the graphs before anything is timed
            make_engine(engine, resolved.model, checkpoint)
        def key(engine: str, mode: str, ahead: int) -> str:
            return f"{engine}/{mode}" + ("" if len(args.ahead_ticks) == 1 else f"/ahead{ahead}")

        timing: dict[str, dict[str, float]] = {key(e, m, a): {"wall_s": 0.0, "sq_err": 0.0, "n": 0}
                                               for e in args.engines for m in args.modes for a in args.ahead_ticks}
        for episode in episodes:  # engines interleaved per episode: the same load for each
            for mode in args.modes:
                for engine, ahead in [(e, a) for e in args.engines for a in args.ahead_ticks]:
                    started = time.perf_counter()
                    report = evaluate(resolved, [episode], active_source=mode, engine=engine, ahead_ticks=ahead)
                    cell = timing[key(engine, mode, ahead)]
                    cell["wall_s"] += time.perf_counter() - started
                    run = report.episodes[0]
                    cell["sq_err"] += float(np.sum((run.run.progress - run.targets) ** 2))
                    cell["n"] += int(run.targets.size)
        ticks = sum(int(e.num_ticks) for e in episodes)
        seconds = sum(_seconds(e) for e in episodes)
        result["models"][str(checkpoint)] = {
            "episodes": len(episodes), "ticks": ticks, "recording_s": round(seconds, 2),
            "skills": int(np.asarray(episodes[0].targets).shape[1]),
            **{key: {"wall_s": round(c["wall_s"], 2), "ms_per_tick": round(c["wall_s"] / ticks * 1e3, 3),
                     "x_realtime": round(seconds / c["wall_s"], 2), "mse": c["sq_err"] / c["n"]}
               for key, c in timing.items()},
        }
    text = json.dumps(result, indent=1)
    print(text)
    if args.out is not None:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(text + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
