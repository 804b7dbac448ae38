"""Per-tick latency of the online estimator: token cache vs. re-encoding every window (naive).

For each task (all its skills queried, its event-memory K) and each model size -- the CPU default
(``ModelConfig()``: d=128, conv encoders at 64x48) and the paper-size fusion (d=512, 4 layers, 8
heads, same conv encoders: CLIP/FAF weights are not on this machine) -- three variants run side by
side on the same random frames, interleaved tick by tick so machine noise hits them alike:

- ``cache``: :meth:`OnlineEstimator.step` with frames already at the encoder size (export size);
- ``cache_raw``: the same with camera-size frames (640x480 RGB, 320x240 tactile), so the resize the
  live node pays is included;
- ``naive``: every tick re-encodes all ``H_rgb + 2 H_tac`` frames of the current window, then the
  same batched fusion;
- ``cache_bf16``: ``cache`` with the model in bfloat16 (a separate copy of the same weights);
- ``cache_mixed``: bf16 fusion with fp32 encoders (the inference node's ``precision: mixed``);
- ``cache_whole_sequence``: ``cache`` with ``state_token_inference = False``: every token of the
  sequence through every layer, instead of only what the state token's output needs.

plus the components of a cached tick measured alone (``encode_rgb`` of 1 frame, ``encode_tactile`` of
2, one ``fuse`` of all S skills with K memory slots). Prints one JSON document: p50 / p99 / mean
milliseconds per variant, the naive / cache and fp32 / bf16 ratios, and the load average before and
after (the machines are shared: compare variants within one run, not across runs).

    .venv/bin/python benchmarks/bench_online.py --ticks 120 --warmup 10
    .venv/bin/python benchmarks/bench_online.py --sizes cpu_default --out artifacts/benchmarks/bench_online.json

``--out`` also writes the document to a file (atomically), where ``make report`` reads it.
"""

from __future__ import annotations

import argparse
import copy
import json
import os
import platform
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from skillformer_core.memory import EventMemory  # noqa: E402
from skillformer_core.model import ModelConfig, WindowTokens, build_model  # noqa: E402
from skillformer_core.online import OnlineEstimator  # noqa: E402
from skillformer_core.tasks import builtin_task, builtin_task_names  # noqa: E402
from skillformer_core.windows import window_indices  # noqa: E402


def _to_tensor(frames: np.ndarray) -> torch.Tensor:
    return torch.from_numpy(np.ascontiguousarray(frames)).permute(0, 3, 1, 2).float().div_(255.0)  # (N, 3, H, W)


class NaiveWindowEstimator:
    """Re-encodes the whole current window each tick (what the token cache avoids), same fusion."""

    def __init__(self, model: torch.nn.Module, skill_embeddings: torch.Tensor, capacity: int) -> None:
        self.model = model.eval()
        self.config = model.config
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
            rgb_tokens = self.model.encode_rgb(_to_tensor(np.stack([self.rgb[i] for i in rgb_idx])))  # (H_rgb, d)
            tactile = np.stack([self.left[i] for i in tac_idx] + [self.right[i] for i in tac_idx])  # (2 H_tac, h, w, 3)
            tac_tokens = self.model.encode_tactile(_to_tensor(tactile))  # (2 H_tac, d)
            h = c.tactile_horizon
            current = WindowTokens(rgb_tokens[None], tac_tokens[None, :h], tac_tokens[None, h:])
            memory = EventMemory(self.capacity).tokens(like=current) if self.capacity else None
            self.model.fuse(current, memory, self.embeddings)
        return (time.perf_counter() - started) * 1e3


def _stats(values: list[float]) -> dict[str, float]:
    a = np.asarray(values)
    return {"p50_ms": float(np.percentile(a, 50)), "p99_ms": float(np.percentile(a, 99)),
            "mean_ms": float(a.mean()), "ticks": int(a.size)}


def components(model: torch.nn.Module, embeddings: torch.Tensor, capacity: int, reps: int) -> dict[str, Any]:
    """Time the three calls of a cached tick alone."""
    c = model.config
    (w, h), (tw, th) = c.rgb_encoder.image_size, c.tactile_encoder.image_size
    rgb, tactile = torch.rand(1, 3, h, w), torch.rand(2, 3, th, tw)
    d = c.d_model
    current = WindowTokens(torch.randn(1, c.rgb_horizon, d), torch.randn(1, c.tactile_horizon, d),
                           torch.randn(1, c.tactile_horizon, d))
    memory = EventMemory(capacity).tokens(like=current) if capacity else None
    whole = copy.deepcopy(model)
    whole.state_token_inference = False
    calls = {
        "encode_rgb_1": lambda: model.encode_rgb(rgb),
        "encode_tactile_2": lambda: model.encode_tactile(tactile),
        "fuse_all_skills": lambda: model.fuse(current, memory, embeddings),
        "fuse_all_skills_whole_sequence": lambda: whole.fuse(current, memory, embeddings),
    }
    times: dict[str, list[float]] = {name: [] for name in calls}
    with torch.inference_mode():
        for rep in range(reps + 3):
            for name, call in calls.items():
                started = time.perf_counter()
                call()
                if rep >= 3:
                    times[name].append((time.perf_counter() - started) * 1e3)
    return {name: _stats(v) for name, v in times.items()}


def bench(config: ModelConfig, task_name: str, ticks: int, warmup: int, seed: int) -> dict[str, Any]:
    torch.manual_seed(seed)
    task = builtin_task(task_name)
    model = build_model(config).eval()
    model_bf16 = copy.deepcopy(model)
    embeddings = torch.randn(task.num_skills, config.text_dim)
    cache = OnlineEstimator(model, task, embeddings)
    cache_raw = OnlineEstimator(model, task, embeddings)
    cache_bf16 = OnlineEstimator(model_bf16, task, embeddings, dtype=torch.bfloat16)
    cache_mixed = OnlineEstimator(copy.deepcopy(model), task, embeddings, dtype=torch.bfloat16,
                                  encoder_dtype=torch.float32)
    whole_model = copy.deepcopy(model)
    whole_model.state_token_inference = False
    cache_whole = OnlineEstimator(whole_model, task, embeddings)
    naive = NaiveWindowEstimator(model, embeddings, cache.memory.capacity)
    rng = np.random.default_rng(seed)
    (w, h), (tw, th) = config.rgb_encoder.image_size, config.tactile_encoder.image_size
    small = [rng.integers(0, 256, (8, h, w, 3), dtype=np.uint8),
             rng.integers(0, 256, (8, th, tw, 3), dtype=np.uint8),
             rng.integers(0, 256, (8, th, tw, 3), dtype=np.uint8)]
    raw = [rng.integers(0, 256, (8, 480, 640, 3), dtype=np.uint8),
           rng.integers(0, 256, (8, 240, 320, 3), dtype=np.uint8),
           rng.integers(0, 256, (8, 240, 320, 3), dtype=np.uint8)]
    times: dict[str, list[float]] = {"cache": [], "cache_raw": [], "naive": [], "cache_bf16": [], "cache_mixed": [],
                                     "cache_whole_sequence": []}
    for t in range(warmup + ticks):
        k = t % 8
        stamps = (t * 40_000_000,) * 3
        a = cache.step(small[0][k], small[1][k], small[2][k], stamps).latency_ms
        started = time.perf_counter()
        cache_raw.step(raw[0][k], raw[1][k], raw[2][k], stamps)
        b = (time.perf_counter() - started) * 1e3  # includes the resize from camera size
        c = naive.step(small[0][k], small[1][k], small[2][k])
        d = cache_bf16.step(small[0][k], small[1][k], small[2][k], stamps).latency_ms
        e = cache_mixed.step(small[0][k], small[1][k], small[2][k], stamps).latency_ms
        f = cache_whole.step(small[0][k], small[1][k], small[2][k], stamps).latency_ms
        if t >= warmup:
            times["cache_whole_sequence"].append(f)
            times["cache_mixed"].append(e)
            times["cache"].append(a)
            times["cache_raw"].append(b)
            times["naive"].append(c)
            times["cache_bf16"].append(d)
    out = {name: _stats(v) for name, v in times.items()}
    out["naive_over_cache_p50"] = out["naive"]["p50_ms"] / out["cache"]["p50_ms"]
    out["naive_over_cache_mean"] = out["naive"]["mean_ms"] / out["cache"]["mean_ms"]
    out["fp32_over_bf16_p50"] = out["cache"]["p50_ms"] / out["cache_bf16"]["p50_ms"]
    out["fp32_over_mixed_p50"] = out["cache"]["p50_ms"] / out["cache_mixed"]["p50_ms"]
    out["whole_sequence_over_cache_p50"] = out["cache_whole_sequence"]["p50_ms"] / out["cache"]["p50_ms"]
    out["whole_sequence_over_cache_p99"] = out["cache_whole_sequence"]["p99_ms"] / out["cache"]["p99_ms"]
    out["components_fp32"] = components(model, embeddings, cache.memory.capacity, reps=max(10, ticks // 2))
    out["skills"] = task.num_skills
    out["memory_slots"] = cache.memory.capacity
    out["frames_encoded_per_tick"] = {"cache": 3, "naive": config.rgb_horizon + 2 * config.tactile_horizon}
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--ticks", type=int, default=120)
    parser.add_argument("--warmup", type=int, default=10)
    parser.add_argument("--threads", type=int, default=2, help="torch intra-op threads")
    parser.add_argument("--tasks", nargs="+", default=builtin_task_names())
    parser.add_argument("--sizes", nargs="+", choices=("cpu_default", "paper_fusion"),
                        default=["cpu_default", "paper_fusion"])
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path, default=None, help="also write the JSON document to this file")
    args = parser.parse_args(argv)
    torch.set_num_threads(args.threads)
    configs = {
        "cpu_default": ModelConfig(),
        "paper_fusion": ModelConfig(d_model=512, n_heads=8, n_layers=4),
    }
    results: dict[str, Any] = {
        "benchmark": "online_estimator_tick_latency",
        "machine": {"platform": platform.platform(), "processor": platform.processor(),
                    "torch": torch.__version__, "threads": torch.get_num_threads()},
        "ticks": args.ticks, "warmup": args.warmup, "load_average_before": os.getloadavg(), "results": {},
    }
    for size in args.sizes:
        config = configs[size]
        results["results"][size] = {
            "config": {"d_model": config.d_model, "n_layers": config.n_layers, "n_heads": config.n_heads,
                       "rgb_horizon": config.rgb_horizon, "rgb_stride": config.rgb_stride,
                       "tactile_horizon": config.tactile_horizon, "tactile_stride": config.tactile_stride,
                       "encoders": "conv 64x48"},
            "tasks": {task: bench(config, task, args.ticks, args.warmup, args.seed) for task in args.tasks},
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
