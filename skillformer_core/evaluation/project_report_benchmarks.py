"""The project report's latency and throughput section, from the JSON files of ``benchmarks/*.py``.

The online estimator, pipeline, synchronizer-wait and soak benchmarks each get a table of their own; any
other JSON document is shown as its first scalar values, one row each.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any, Iterable, Mapping

from .project_report_document import Block, Section, Table, Text
from .project_report_inputs import NOT_RUN, _is_dir, _read_json

__all__ = ["benchmarks_section"]


#: Column order of the online benchmark's variants (``benchmarks/bench_online.py``); others follow in
#: the order they first appear.
_ONLINE_VARIANTS = ("torch", "onnxruntime", "naive_torch", "naive_onnxruntime", "cache", "cache_onnxruntime",
                    "cache_raw", "naive", "cache_bf16", "cache_mixed", "cache_whole_sequence",
                    "cache_skill_independent", "cache_onnxruntime_skill_independent", "cache_mixed_skill_independent")


def _ratio_name(key: str) -> str:
    """``naive_over_cache_onnxruntime_p50`` -> ``naive / cache_onnxruntime (p50)``."""
    stat = ""
    for suffix in ("_p50", "_p99"):
        if key.endswith(suffix):
            key, stat = key[: -len(suffix)], f" ({suffix[1:]})"
    return key.replace("_over_", " / ", 1) + stat


def _online_rows(runs: list[tuple[tuple[str, ...], Mapping[str, Any]]],
                 labels: tuple[str, ...]) -> list[Block]:
    """A table of every variant timed (p50 / p99 ms, a column each) and one of every ratio computed, for
    ``runs`` = [(row labels, result)]; a variant or ratio a run lacks is "--"."""
    found: list[str] = []
    for _, r in runs:
        found += [k for k, v in r.items() if isinstance(v, Mapping) and "p50_ms" in v and k not in found]
    variants = [v for v in _ONLINE_VARIANTS if v in found] + [v for v in found if v not in _ONLINE_VARIANTS]

    def ms(r: Mapping[str, Any], variant: str) -> str:
        v = r.get(variant) or {}
        return "--" if v.get("p50_ms") is None else f"{v['p50_ms']:.1f} / {v['p99_ms']:.1f}"

    rows = [(*label, str(r.get("skills", "?")), str(r.get("memory_slots", "?")), *(ms(r, v) for v in variants))
            for label, r in runs]
    ratios = [(" / ".join(label), _ratio_name(key), f"{value:.2f}x")
              for label, r in runs for key, value in r.items()
              if "_over_" in key and isinstance(value, (int, float)) and not key.endswith("_mean")]
    blocks: list[Block] = [Table((*labels, "skills", "K", *variants), tuple(rows))]
    if ratios:
        blocks.append(Table(("run", "ratio", "value"), tuple(ratios)))
    return blocks


def _online_benchmark(doc: Mapping[str, Any], name: str) -> list[Block]:
    machine = doc.get("machine", {})
    load = doc.get("load_average_before")
    blocks: list[Block] = [
        Text(f"`{name}`: per-tick latency of the online estimator (all skills queried, task K), p50 / p99 ms over "
             f"{doc.get('ticks', '?')} ticks, each variant a column (`benchmarks/bench_online.py` says what each "
             f"is), then their ratios; machine {machine.get('platform', '?')}, torch {machine.get('torch', '?')}, "
             f"{machine.get('threads', '?')} threads, load average before "
             f"{', '.join(f'{x:.2f}' for x in load) if isinstance(load, list) else '?'}."),
    ]
    checkpoints = [((checkpoint,), r) for checkpoint, r in doc.get("checkpoints", {}).items() if isinstance(r, Mapping)]
    if checkpoints:
        blocks += _online_rows(checkpoints, ("checkpoint",))
    sizes = [((size, task), r) for size, entry in doc.get("results", {}).items()
             for task, r in entry.get("tasks", {}).items() if isinstance(r, Mapping)]
    if sizes:
        blocks += _online_rows(sizes, ("size", "task"))
    return blocks


def _ms_row(stats: Mapping[str, Any]) -> tuple[str, str, str]:
    def f(key: str) -> str:
        v = stats.get(key)
        return "--" if not isinstance(v, (int, float)) else f"{v:.1f}"
    return f("p50_ms"), f("p99_ms"), str(stats.get("n", "?"))


def _pipeline_benchmark(doc: Mapping[str, Any], name: str) -> list[Block]:
    rows = []
    for task, value in doc.get("tasks", {}).items():
        # {task: result} (one setting) or {task: {"policy/precision": result}} (--settings side by side)
        per_setting = {"approximate/fp32": value} if "end_to_end" in value else value
        for setting, r in per_setting.items():
            if not isinstance(r, Mapping):
                continue
            e2e, compute = r.get("end_to_end", {}), r.get("compute", {})
            rows.append((task, setting, str(r.get("progress_messages", "?")), *_ms_row(e2e)[:2],
                         *_ms_row(compute)[:2]))
    load = doc.get("load_before")
    return [
        Text(f"`{name}`: end-to-end latency while a sample recording plays at 1x through skillformer-sync and "
             "skillformer-infer (arrival of the newest sensor message of a tick -> arrival of its progress, both "
             "seen by one listener), and the node's compute per tick, p50 / p99 ms; load average before "
             f"{', '.join(f'{x:.2f}' for x in load) if isinstance(load, list) else '?'}. Target: end-to-end p99 "
             "<= 25 ms."),
        Table(("task", "sync policy / precision", "progress msgs", "e2e p50", "e2e p99", "compute p50",
               "compute p99"), tuple(rows)),
    ]


def _sync_wait_benchmark(doc: Mapping[str, Any], name: str) -> list[Block]:
    rows = []
    for setting, r in doc.get("settings", {}).items():
        same = r.get("same_sets_as_exact")
        rows.append((setting, str(r.get("sets", "?")), *(f"{r.get(k, float('nan')):.1f}" for k in
                                                          ("p50_ms", "p90_ms", "p99_ms", "spread_p50_ms",
                                                           "spread_p99_ms")),
                     "--" if same is None else ("yes" if same else "no"), str(r.get("bound_violations", "?"))))
    return [
        Text(f"`{name}`: how long the synchronizer holds a set back after its newest member arrived, and the "
             f"sets' stamp spread, replayed deterministically from {len(doc.get('bags', []))} recordings (ms)."),
        Table(("setting", "sets", "wait p50", "wait p90", "wait p99", "spread p50", "spread p99",
               "same sets as exact", "bound violations"), tuple(rows)),
    ]


def _soak_benchmark(doc: Mapping[str, Any], name: str) -> list[Block]:
    rows = []
    for criterion, r in doc.get("criteria", {}).items():
        if isinstance(r, Mapping):
            value = r.get("value")
            rows.append((criterion, "--" if value in (None, "") else (f"{value:.4g}" if isinstance(value, float)
                                                                       else str(value)),
                         "--" if r.get("limit") in (None, "") else str(r.get("limit")),
                         "pass" if r.get("ok") else "FAIL"))
    run_s = doc.get("run_s")
    return [
        Text(f"`{name}`: the nodes against fake drivers at 30 / 25 / 25 Hz for "
             f"{'?' if not isinstance(run_s, (int, float)) else f'{run_s / 60:.1f}'} min; overall: "
             f"{'pass' if doc.get('ok') else 'FAIL'}."),
        Table(("criterion", "measured", "limit", "result"), tuple(rows)),
    ]


_BENCHMARK_RENDERERS = {
    "online_estimator_tick_latency": _online_benchmark,
    "bench_pipeline": _pipeline_benchmark,
    "bench_sync_wait": _sync_wait_benchmark,
    "bench_soak": _soak_benchmark,
}


def _leaves(value: Any, prefix: str = "") -> Iterable[tuple[str, str]]:
    if isinstance(value, Mapping):
        for key, item in value.items():
            yield from _leaves(item, f"{prefix}.{key}" if prefix else str(key))
    elif isinstance(value, list) and len(value) <= 8 and all(isinstance(v, (int, float)) for v in value):
        yield prefix, ", ".join(f"{v:g}" for v in value)
    elif isinstance(value, list):
        for i, item in enumerate(value[:8]):
            yield from _leaves(item, f"{prefix}[{i}]")
    elif isinstance(value, bool) or value is None:
        yield prefix, str(value)
    elif isinstance(value, (int, float)):
        yield prefix, f"{value:.4g}" if isinstance(value, float) and math.isfinite(value) else str(value)
    elif isinstance(value, str) and len(value) <= 80:
        yield prefix, value


def benchmarks_section(benchmarks: Path | None, max_rows: int = 40) -> Section:
    section = Section("Latency and throughput (benchmarks)")
    files = sorted(Path(benchmarks).glob("*.json")) if _is_dir(benchmarks) else []
    if not files:
        section.blocks.append(Text(NOT_RUN["benchmarks"]))
        return section
    for path in files:
        doc = _read_json(path)
        renderer = _BENCHMARK_RENDERERS.get(doc.get("benchmark")) if isinstance(doc, Mapping) else None
        if renderer is not None:
            section.blocks += renderer(doc, path.name)
            continue
        leaves = list(_leaves(doc))
        shown = leaves[:max_rows]
        more = f" (first {max_rows} of {len(leaves)} values)" if len(leaves) > max_rows else ""
        section.blocks += [Text(f"`{path.name}`{more}:"), Table(("value", path.stem), tuple(shown))]
    return section
