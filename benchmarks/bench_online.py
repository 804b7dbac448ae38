"""Per-tick latency of the online estimator: both inference engines, token cache vs. re-encoding (naive).

Two kinds of run, each with its variants side by side on the same frames, interleaved tick by tick so
machine noise hits them alike (all skills of the task queried, its event-memory K):

``--checkpoints DIR ...`` (the shipped models, their own task; frames at the encoder size):

- ``torch`` / ``onnxruntime``: :meth:`OnlineEstimator.step` with that engine (``skillformer_core.engine``);
- ``onnxruntime_ahead``: the in-process node's tick with ``encode_ahead``: the camera and left GelSight
  frames encoded as they arrived (untimed), what is left once the right one completes the set;
- ``naive_torch`` / ``naive_onnxruntime``: every tick re-encodes all ``H_rgb + 2 H_tac`` frames of the
  current window with that engine, then the same batched fusion (what the token cache avoids);

``--sizes`` (random models: the CPU default ``ModelConfig()``, d=128 with conv encoders at 64x48, and
the paper-size fusion d=512, 4 layers, 8 heads with the same encoders; CLIP/FAF weights are not on this
machine):

- ``cache``: the torch engine with frames at the encoder size; ``cache_onnxruntime``: the same with the
  onnxruntime engine;
- ``cache_raw``: ``cache`` with camera-size frames (640x480 RGB, 320x240 tactile): includes the resize;
- ``naive``: re-encoding the whole window each tick (torch);
- ``cache_bf16`` / ``cache_mixed``: bfloat16 model / bf16 fusion with fp32 encoders (torch);
- ``cache_whole_sequence``: ``cache`` with ``state_token_inference = False`` (every token through every
  layer instead of only what the state token's output needs);
- ``cache_skill_independent`` / ``cache_onnxruntime_skill_independent`` / ``cache_mixed_skill_independent``:
  the same weights with ``ModelConfig.context_attention = "skill_independent"`` (the observation tokens'
  layers once per tick for all skills) on the torch engine, onnxruntime, and bf16 fusion.

plus each engine's calls of a cached tick timed alone (``encode_rgb`` of 1 frame, ``encode_tactile``
of 2, one ``fuse`` of all S skills with K memory slots). Prints one JSON document: p50 / p99 / mean ms
per variant, the ratios (torch / onnxruntime, naive / cache per engine), and the load average before
and after (the machines are shared: compare variants within one run, never across runs).

    .venv/bin/python benchmarks/bench_online.py --checkpoints checkpoints/cpu_lamp_replacement \\
        checkpoints/cpu_bottle_capping checkpoints/cpu_blind_cube_search --sizes --ticks 300
    .venv/bin/python benchmarks/bench_online.py --ticks 120 --warmup 10
    .venv/bin/python benchmarks/bench_online.py --sizes cpu_default --out artifacts/benchmarks/bench_online.json

``--sizes`` with no names skips the random models; ``--variants`` times only some of their variants
(``cache`` always), e.g. the paper-size fusion with both engines and bf16:

    .venv/bin/python benchmarks/bench_online.py --sizes paper_fusion --variants cache_onnxruntime cache_mixed

The onnxruntime engine's graphs are exported on first use (cached next to each checkpoint; for the
random models in a temporary directory) before timing starts. ``--out`` also writes the document to a file (atomically), where ``make report`` reads it.
"""

from __future__ import annotations

import argparse
import copy
import dataclasses
import json
import os
import platform
import sys
import tempfile
import time
from pathlib import Path
from typing import Any, Callable

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from skillformer_core.engine import TickEngine, TorchEngine  # noqa: E402
from skillformer_core.engine.onnxruntime_engine import OnnxRuntimeEngine  # noqa: E402
from skillformer_core.estimator.memory import EventMemory  # noqa: E402
from skillformer_core.model import ModelConfig, WindowTokens, build_model, load_checkpoint  # noqa: E402
from skillformer_core.estimator.online import OnlineEstimator  # noqa: E402
from skillformer_core.live.runtime import task_for  # noqa: E402
from skillformer_core.tasks import builtin_task, builtin_task_names  # noqa: E402
from skillformer_core.estimator.windows import window_indices  # noqa: E402


class NaiveWindowEstimator:
    """Re-encodes the whole current window each tick with ``engine`` (what the token cache avoids), then
    the same batched fusion. Backgrounds (encoders that subtract one) are the first tick's frames."""

    def __init__(self, engine: TickEngine, model: torch.nn.Module, skill_embeddings: torch.Tensor,
                 capacity: int) -> None:
        self.engine = engine
        self.config = model.config
        self.needs_background = bool(model.tactile_needs_background)
        self.embeddings = skill_embeddings
        self.capacity = capacity
        self.rgb: list[np.ndarray] = []
        self.left: list[np.ndarray] = []
        self.right: list[np.ndarray] = []

    def step(self, rgb: np.ndarray, left: np.ndarray, right: np.ndarray) -> float:
        started = time.perf_counter()
        self.rgb.append(rgb)
        self.left.append(left)
        self.right.append(right)
        t = len(self.rgb) - 1
        c = self.config
        rgb_idx = window_indices(t, c.rgb_horizon, c.rgb_stride)
        tac_idx = window_indices(t, c.tactile_horizon, c.tactile_stride)
        with torch.inference_mode():
            rgb_tokens = self.engine.encode_rgb(np.stack([self.rgb[i] for i in rgb_idx]))  # (H_rgb, d)
            if not c.use_tactile:
                current = WindowTokens(rgb_tokens[None])
                memory = EventMemory(self.capacity).tokens(like=current) if self.capacity else None
                self.engine.fuse(current, memory, self.embeddings)
                return (time.perf_counter() - started) * 1e3
            tactile = np.stack([self.left[i] for i in tac_idx] + [self.right[i] for i in tac_idx])  # (2 H_tac, h, w, 3)
            background = None
            if self.needs_background:
                h = c.tactile_horizon
                background = np.concatenate([np.repeat(self.left[0][None], h, 0), np.repeat(self.right[0][None], h, 0)])
            tac_tokens = self.engine.encode_tactile(tactile, background)  # (2 H_tac, d)
            h = c.tactile_horizon
            current = WindowTokens(rgb_tokens[None], tac_tokens[None, :h], tac_tokens[None, h:])
            memory = EventMemory(self.capacity).tokens(like=current) if self.capacity else None
            self.engine.fuse(current, memory, self.embeddings)
        return (time.perf_counter() - started) * 1e3


def _stats(values: list[float]) -> dict[str, float]:
    a = np.asarray(values)
    return {"p50_ms": float(np.percentile(a, 50)), "p99_ms": float(np.percentile(a, 99)),
            "mean_ms": float(a.mean()), "ticks": int(a.size)}


def _frames(config: ModelConfig, rng: np.random.Generator, count: int = 8) -> list[np.ndarray]:
    (w, h), (tw, th) = config.rgb_encoder.image_size, config.tactile_encoder.image_size
    return [rng.integers(0, 256, (count, h, w, 3), dtype=np.uint8),
            rng.integers(0, 256, (count, th, tw, 3), dtype=np.uint8),
            rng.integers(0, 256, (count, th, tw, 3), dtype=np.uint8)]


def components(engines: dict[str, TickEngine], model: torch.nn.Module, embeddings: torch.Tensor, capacity: int,
               reps: int) -> dict[str, Any]:
    """Each engine's three calls of a cached tick, timed alone (interleaved across engines)."""
    c = model.config
    rng = np.random.default_rng(1)
    rgb, left, right = (f[:1] for f in _frames(c, rng, 1))
    pair = np.concatenate([left, right])  # (2, h, w, 3)
    background = pair.copy() if model.tactile_needs_background else None
    d = c.d_model
    current = WindowTokens(torch.randn(1, c.rgb_horizon, d), torch.randn(1, c.tactile_horizon, d),
                           torch.randn(1, c.tactile_horizon, d)) if c.use_tactile else WindowTokens(
                               torch.randn(1, c.rgb_horizon, d))
    memory = EventMemory(capacity).tokens(like=current) if capacity else None
    calls: dict[str, Callable[[], Any]] = {}
    for name, engine in engines.items():
        calls[f"{name}/encode_rgb_1"] = lambda e=engine: e.encode_rgb(rgb)
        if c.use_tactile:
            calls[f"{name}/encode_tactile_2"] = lambda e=engine: e.encode_tactile(pair, background)
        calls[f"{name}/fuse_all_skills"] = lambda e=engine: e.fuse(current, memory, embeddings)
    times: dict[str, list[float]] = {name: [] for name in calls}
    with torch.inference_mode():
        for rep in range(reps + 3):
            for name, call in calls.items():
                started = time.perf_counter()
                call()
                if rep >= 3:
                    times[name].append((time.perf_counter() - started) * 1e3)
    return {name: _stats(v) for name, v in times.items()}


def _interleave(steppers: dict[str, Callable[[int], float]], ticks: int, warmup: int) -> dict[str, list[float]]:
    times: dict[str, list[float]] = {name: [] for name in steppers}
    for t in range(warmup + ticks):
        for name, step in steppers.items():
            ms = step(t)
            if t >= warmup:
                times[name].append(ms)
    return times


def _cached(estimator: OnlineEstimator, frames: list[np.ndarray]) -> Callable[[int], float]:
    def step(t: int) -> float:
        k = t % frames[0].shape[0]
        return estimator.step(frames[0][k], frames[1][k], frames[2][k], (t * 40_000_000,) * 3).latency_ms
    return step


def _ahead(estimator: OnlineEstimator, frames: list[np.ndarray]) -> Callable[[int], float]:
    """The in-process node's tick with ``encode_ahead``: the camera frame and the left GelSight frame
    were encoded as they arrived (untimed); timed is what is left once the right one completes the set."""
    def step(t: int) -> float:
        k = t % frames[0].shape[0]
        members = (frames[0][k].copy(), frames[1][k].copy(), frames[2][k])  # each tick's own arrays
        estimator.encode_ahead("rgb", members[0])
        estimator.encode_ahead("tactile_left", members[1])
        return estimator.step(*members, (t * 40_000_000,) * 3).latency_ms
    return step


def _naive(estimator: NaiveWindowEstimator, frames: list[np.ndarray]) -> Callable[[int], float]:
    def step(t: int) -> float:
        k = t % frames[0].shape[0]
        return estimator.step(frames[0][k], frames[1][k], frames[2][k])
    return step


def bench_checkpoint(path: Path, ticks: int, warmup: int, seed: int, threads: int) -> dict[str, Any]:
    """Both engines, cached and naive, on a shipped checkpoint with its own task."""
    loaded = load_checkpoint(path)
    model = loaded.model.eval()
    task = task_for(loaded)
    embeddings = loaded.embeddings_for(task).float()
    started = time.perf_counter()
    ort_engine = OnnxRuntimeEngine.for_checkpoint(path, model, num_threads=threads)
    torch_cached = OnlineEstimator(model, task, embeddings)
    ort_cached = OnlineEstimator(model, task, embeddings, engine=ort_engine)
    ort_ahead = OnlineEstimator(model, task, embeddings, engine=ort_engine)
    load_s = time.perf_counter() - started
    torch_engine = TorchEngine(model, torch.device("cpu"), torch.float32)
    capacity = torch_cached.memory.capacity
    frames = _frames(model.config, np.random.default_rng(seed))
    steppers = {
        "torch": _cached(torch_cached, frames),
        "onnxruntime": _cached(ort_cached, frames),
        "onnxruntime_ahead": _ahead(ort_ahead, frames),
        "naive_torch": _naive(NaiveWindowEstimator(torch_engine, model, embeddings, capacity), frames),
        "naive_onnxruntime": _naive(NaiveWindowEstimator(ort_engine, model, embeddings, capacity), frames),
    }
    out: dict[str, Any] = {name: _stats(v) for name, v in _interleave(steppers, ticks, warmup).items()}
    for stat in ("p50", "p99", "mean"):
        out[f"torch_over_onnxruntime_{stat}"] = out["torch"][f"{stat}_ms"] / out["onnxruntime"][f"{stat}_ms"]
        out[f"onnxruntime_over_onnxruntime_ahead_{stat}"] = (out["onnxruntime"][f"{stat}_ms"]
                                                             / out["onnxruntime_ahead"][f"{stat}_ms"])
    for engine in ("torch", "onnxruntime"):
        out[f"naive_over_cache_{engine}_p50"] = out[f"naive_{engine}"]["p50_ms"] / out[engine]["p50_ms"]
        out[f"naive_over_cache_{engine}_mean"] = out[f"naive_{engine}"]["mean_ms"] / out[engine]["mean_ms"]
    out["components"] = components({"torch": torch_engine, "onnxruntime": ort_engine}, model, embeddings,
                                   capacity, reps=max(10, ticks // 2))
    out["task"] = task.name
    out["skills"] = task.num_skills
    out["memory_slots"] = capacity
    out["onnx_graphs"] = [{"graph": r.name, "exported": r.exported, "reason": r.reason} for r in ort_engine.records]
    out["engine_load_s"] = load_s
    c = model.config
    out["frames_encoded_per_tick"] = {"cache": 3 if c.use_tactile else 1,
                                      "naive": c.rgb_horizon + (2 * c.tactile_horizon if c.use_tactile else 0)}
    return out


#: The variants of a ``--sizes`` run (``--variants`` picks some; ``cache`` always runs: the others' ratios
#: are to it).
SIZE_VARIANTS = ("cache", "cache_onnxruntime", "cache_raw", "naive", "cache_bf16", "cache_mixed",
                 "cache_whole_sequence", "cache_skill_independent", "cache_onnxruntime_skill_independent",
                 "cache_mixed_skill_independent")


def bench(config: ModelConfig, task_name: str, ticks: int, warmup: int, seed: int, threads: int,
          onnx_dir: Path, variants: tuple[str, ...] = SIZE_VARIANTS) -> dict[str, Any]:
    torch.manual_seed(seed)
    task = builtin_task(task_name)
    model = build_model(config).eval()
    embeddings = torch.randn(task.num_skills, config.text_dim)
    ort_model = copy.deepcopy(model)
    ort_engine = OnnxRuntimeEngine.for_model(ort_model, onnx_dir, num_threads=threads)  # also timed alone below
    torch_engine = TorchEngine(model, torch.device("cpu"), torch.float32)
    cache = OnlineEstimator(model, task, embeddings)
    rng = np.random.default_rng(seed)
    small = _frames(config, rng)
    raw = [rng.integers(0, 256, (8, 480, 640, 3), dtype=np.uint8),
           rng.integers(0, 256, (8, 240, 320, 3), dtype=np.uint8),
           rng.integers(0, 256, (8, 240, 320, 3), dtype=np.uint8)]

    def raw_step() -> Callable[[int], float]:
        cache_raw = OnlineEstimator(model, task, embeddings)

        def step(t: int) -> float:  # wall time: includes the resize from camera size
            k = t % 8
            started = time.perf_counter()
            cache_raw.step(raw[0][k], raw[1][k], raw[2][k], (t * 40_000_000,) * 3)
            return (time.perf_counter() - started) * 1e3
        return step

    def whole_sequence() -> OnlineEstimator:
        whole_model = copy.deepcopy(model)
        whole_model.state_token_inference = False
        return OnlineEstimator(whole_model, task, embeddings)

    def independent() -> torch.nn.Module:
        """The same weights with ModelConfig.context_attention = "skill_independent" (it adds no parameter)."""
        other = build_model(dataclasses.replace(config, context_attention="skill_independent")).eval()
        other.load_state_dict(model.state_dict())
        return other

    def on_onnxruntime(of: torch.nn.Module) -> OnlineEstimator:
        return OnlineEstimator(of, task, embeddings, engine=OnnxRuntimeEngine.for_model(of, onnx_dir,
                                                                                         num_threads=threads))

    def mixed(of: torch.nn.Module) -> OnlineEstimator:
        return OnlineEstimator(of, task, embeddings, dtype=torch.bfloat16, encoder_dtype=torch.float32)

    # Each variant is built only when it is timed (paper-size copies and their ONNX exports are not free).
    makers: dict[str, Callable[[], Callable[[int], float]]] = {
        "cache": lambda: _cached(cache, small),
        "cache_onnxruntime": lambda: _cached(OnlineEstimator(ort_model, task, embeddings, engine=ort_engine), small),
        "cache_raw": raw_step,
        "naive": lambda: _naive(NaiveWindowEstimator(torch_engine, model, embeddings, cache.memory.capacity), small),
        "cache_bf16": lambda: _cached(OnlineEstimator(copy.deepcopy(model), task, embeddings, dtype=torch.bfloat16),
                                      small),
        "cache_mixed": lambda: _cached(mixed(copy.deepcopy(model)), small),
        "cache_whole_sequence": lambda: _cached(whole_sequence(), small),
        "cache_skill_independent": lambda: _cached(OnlineEstimator(independent(), task, embeddings), small),
        "cache_onnxruntime_skill_independent": lambda: _cached(on_onnxruntime(independent()), small),
        "cache_mixed_skill_independent": lambda: _cached(mixed(independent()), small),
    }
    chosen = {"cache", *variants}
    steppers = {name: make() for name, make in makers.items() if name in chosen}
    out: dict[str, Any] = {name: _stats(v) for name, v in _interleave(steppers, ticks, warmup).items()}
    ratios = {  # name -> (numerator variant, denominator variant, statistic)
        "naive_over_cache_p50": ("naive", "cache", "p50"), "naive_over_cache_mean": ("naive", "cache", "mean"),
        "fp32_over_bf16_p50": ("cache", "cache_bf16", "p50"), "fp32_over_mixed_p50": ("cache", "cache_mixed", "p50"),
        "fp32_over_mixed_p99": ("cache", "cache_mixed", "p99"),
        "whole_sequence_over_cache_p50": ("cache_whole_sequence", "cache", "p50"),
        "whole_sequence_over_cache_p99": ("cache_whole_sequence", "cache", "p99"),
        "torch_over_onnxruntime_p50": ("cache", "cache_onnxruntime", "p50"),
        "torch_over_onnxruntime_p99": ("cache", "cache_onnxruntime", "p99"),
        "full_over_skill_independent_p50": ("cache", "cache_skill_independent", "p50"),
        "full_over_skill_independent_p99": ("cache", "cache_skill_independent", "p99"),
        "full_over_skill_independent_onnxruntime_p50": ("cache_onnxruntime", "cache_onnxruntime_skill_independent",
                                                        "p50"),
        "full_over_skill_independent_onnxruntime_p99": ("cache_onnxruntime", "cache_onnxruntime_skill_independent",
                                                        "p99"),
        "full_over_skill_independent_mixed_p99": ("cache_mixed", "cache_mixed_skill_independent", "p99"),
    }
    for name, (top, bottom, stat) in ratios.items():
        if top in out and bottom in out:
            out[name] = out[top][f"{stat}_ms"] / out[bottom][f"{stat}_ms"]
    out["components"] = components({"torch": torch_engine, "onnxruntime": ort_engine}, model, embeddings,
                                   cache.memory.capacity, reps=max(10, ticks // 2))
    out["skills"] = task.num_skills
    out["memory_slots"] = cache.memory.capacity
    out["frames_encoded_per_tick"] = {"cache": 3, "naive": config.rgb_horizon + 2 * config.tactile_horizon}
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--ticks", type=int, default=120)
    parser.add_argument("--warmup", type=int, default=10)
    parser.add_argument("--threads", type=int, default=2, help="torch and onnxruntime intra-op threads")
    parser.add_argument("--checkpoints", nargs="+", type=Path, default=[], metavar="DIR",
                        help="checkpoints to time with both engines (their own task)")
    parser.add_argument("--tasks", nargs="+", default=builtin_task_names(), help="tasks of the --sizes runs")
    parser.add_argument("--sizes", nargs="*", choices=("cpu_default", "paper_fusion"),
                        default=["cpu_default", "paper_fusion"], help="random-model sizes (none: skip them)")
    parser.add_argument("--variants", nargs="+", choices=SIZE_VARIANTS, default=list(SIZE_VARIANTS),
                        help="variants of the --sizes runs (default all; cache always runs). Fewer variants "
                             "interleave less: the paper-size weights of seven models do not share the caches")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path, default=None, help="also write the JSON document to this file")
    args = parser.parse_args(argv)
    torch.set_num_threads(args.threads)
    configs = {
        "cpu_default": ModelConfig(),
        "paper_fusion": ModelConfig(d_model=512, n_heads=8, n_layers=4),
    }
    import onnxruntime

    results: dict[str, Any] = {
        "benchmark": "online_estimator_tick_latency",
        "command": " ".join([Path(sys.argv[0]).name, *(sys.argv[1:] if argv is None else argv)]),
        "machine": {"platform": platform.platform(), "processor": platform.processor(), "cpus": os.cpu_count(),
                    "torch": torch.__version__, "onnxruntime": onnxruntime.__version__,
                    "threads": torch.get_num_threads(), "omp_wait_policy": os.environ.get("OMP_WAIT_POLICY"),
                    "nice": os.nice(0)},
        "ticks": args.ticks, "warmup": args.warmup, "load_average_before": os.getloadavg(),
        "checkpoints": {}, "results": {},
    }
    for path in args.checkpoints:
        results["checkpoints"][path.name] = bench_checkpoint(path, args.ticks, args.warmup, args.seed, args.threads)
    with tempfile.TemporaryDirectory(prefix="bench-online-onnx-") as onnx_dir:
        for size in args.sizes:
            config = configs[size]
            results["results"][size] = {
                "config": {"d_model": config.d_model, "n_layers": config.n_layers, "n_heads": config.n_heads,
                           "rgb_horizon": config.rgb_horizon, "rgb_stride": config.rgb_stride,
                           "tactile_horizon": config.tactile_horizon, "tactile_stride": config.tactile_stride,
                           "encoders": "conv 64x48"},
                "tasks": {task: bench(config, task, args.ticks, args.warmup, args.seed, args.threads,
                                      Path(onnx_dir), tuple(args.variants))
                          for task in args.tasks},
            }
    results["load_average_after"] = os.getloadavg()
    document = json.dumps(results, indent=1)
    print(document)
    if args.out is not None:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        tmp = args.out.with_name(f".{args.out.name}.tmp")
        tmp.write_text(document + "\n")
        os.replace(tmp, args.out)  # a reader never sees half a document
    return 0


if __name__ == "__main__":
    sys.exit(main())
