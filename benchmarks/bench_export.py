"""Export speed: seconds of recording exported per second of wall time ("x real time").

Generates (or takes) two sets of recordings, one with a raw rgb8 camera and one with a JPEG camera
(GelSight raw bgr8 in both), exports each with 1 and with N workers, each with frames decoded in the reading thread and in
``DECODE_THREADS`` threads, and prints one JSON object::

    .venv/bin/python benchmarks/bench_export.py                    # synthetic episodes (skillformer_core.synth)
    .venv/bin/python benchmarks/bench_export.py --source pattern   # moving-pattern bags (no renderer needed)
    .venv/bin/python benchmarks/bench_export.py --raw-bags DIR --compressed-bags DIR

``x_realtime`` is recording seconds / wall seconds of :func:`skillformer_core.recordings.export.export_bags`;
``x_realtime_per_cpu`` divides by the CPU seconds of the export (parent + workers) instead, which is less
sensitive to other load on the machine. ``read_and_decode_only`` reads and decodes every image message to
the export size in one process and nothing else: its ``x_realtime_per_core`` bounds what any export of that
format can reach per core here. The synchronizer's own throughput is reported too. The bags
are generated first (not timed) and read from the page cache, as in a repeated export.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import shutil
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from skillformer_core.bag import find_bags  # noqa: E402
from skillformer_core.recordings.info import bag_info  # noqa: E402
from skillformer_core.recordings.export import DECODE_THREADS, ExportConfig, export_bags  # noqa: E402


def _cpu_s() -> float:
    own = resource.getrusage(resource.RUSAGE_SELF)
    children = resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + children.ru_utime + children.ru_stime


def generate(kind: str, source: str, out: Path, episodes: int, duration_s: float, workers: int) -> list[Path]:
    compressed = kind == "compressed"
    if source == "synth":
        from skillformer_core.synth.generate import SynthOptions, generate_dataset

        options = SynthOptions(compressed_rgb=compressed)
        return generate_dataset(["lamp_replacement"], episodes, seed=0, out_dir=out, options=options,
                                workers=workers, progress=False)
    from skillformer_core.recordings.pattern_bags import PatternBagSpec, write_pattern_bag

    paths = []
    for i in range(episodes):
        spec = PatternBagSpec(episode=f"{kind}_{i:03d}", duration_s=duration_s, seed=i,
                              rgb_compressed="jpeg" if compressed else None)
        paths.append(write_pattern_bag(out / spec.episode, spec).path)
    return paths


def measure(bags: list[Path], out_root: Path, workers: int, decode_threads: int = DECODE_THREADS) -> dict[str, Any]:
    shutil.rmtree(out_root, ignore_errors=True)
    cpu0, t0 = _cpu_s(), time.perf_counter()
    report = export_bags(bags, out_root, workers=workers, config=ExportConfig(), progress=False,
                         decode_threads=decode_threads)
    wall, cpu = time.perf_counter() - t0, _cpu_s() - cpu0
    return {
        "workers": workers,
        "decode_threads": decode_threads,
        "bags": len(report.exported),
        "ticks": sum(r["num_ticks"] for r in report.exported),
        "recording_s": round(report.recording_s, 3),
        "export_s": round(wall, 3),
        "cpu_s": round(cpu, 3),
        "x_realtime": round(report.recording_s / wall, 2),
        "x_realtime_per_cpu": round(report.recording_s / cpu, 2) if cpu > 0 else None,
    }


def decode_floor(bags: list[Path]) -> dict[str, Any]:
    """One process reads every image message of the bags and decodes it to the export size, nothing else:
    recording seconds per CPU second of that is a ceiling on any export of this format on one core (the
    export decodes only the members of emitted sets, so it needs a little less; it also synchronizes,
    writes and resamples)."""
    from skillformer_core.bag import BagReader
    from skillformer_core.recordings.export import _resolve_topics

    config = ExportConfig()
    sizes = (config.rgb_size, config.tactile_size, config.tactile_size)
    recording_s = decoded = 0
    cpu0 = time.process_time()
    for path in bags:
        with BagReader(path) as bag:
            topics = _resolve_topics(bag, config.topics)
            settings = {topic: (size, passthrough) for topic, size, passthrough
                        in zip(topics, sizes, config.passthrough_encodings)}
            first = last = None
            for record in bag.images(topics):
                first = record.log_time_ns if first is None else first
                last = record.log_time_ns
                size, passthrough = settings[record.topic]
                record.decode(size=size, passthrough=passthrough)
                decoded += 1
            recording_s += (last - first) / 1e9 if first is not None else 0.0
    cpu = time.process_time() - cpu0
    return {"messages": decoded, "cpu_s": round(cpu, 3), "ms_per_message": round(1e3 * cpu / max(decoded, 1), 3),
            "x_realtime_per_core": round(recording_s / cpu, 1) if cpu > 0 else None}


def sync_throughput(seconds: float = 120.0) -> dict[str, Any]:
    """Messages per second through ApproximateTimeSynchronizer on 30/25/25 Hz streams with jitter."""
    import random

    from skillformer_core.sync.policy import ApproximateTimeSynchronizer

    rng = random.Random(0)
    events = []
    for stream, (rate, lag_ms) in enumerate(((30.0, 0.0), (25.0, 15.0), (25.0, 18.0))):
        period = int(1e9 / rate)
        for k in range(int(seconds * rate)):
            if rng.random() < 0.02:
                continue
            stamp = k * period + int((lag_ms + rng.uniform(-4, 4)) * 1e6)
            events.append((stamp + int(rng.uniform(0, 5e6)), stream, stamp))
    events.sort()
    sync = ApproximateTimeSynchronizer(3, queue_size=30, max_interval_ns=40_000_000)
    t0 = time.perf_counter()
    sets = 0
    for _, stream, stamp in events:
        sets += len(sync.add(stream, stamp, None))
    sets += len(sync.flush())
    wall = time.perf_counter() - t0
    return {"messages": len(events), "sets": sets, "msgs_per_s": round(len(events) / wall)}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--source", choices=("synth", "pattern"), default="synth")
    parser.add_argument("--episodes", type=int, default=4, help="recordings per variant (default 4)")
    parser.add_argument("--duration", type=float, default=15.0, help="pattern bags: seconds each (default 15)")
    parser.add_argument("--workers", type=int, default=2, help="parallel workers of the second run (default 2)")
    parser.add_argument("--raw-bags", type=Path, default=None, help="use these raw-camera bags instead")
    parser.add_argument("--compressed-bags", type=Path, default=None, help="use these JPEG-camera bags instead")
    parser.add_argument("--workdir", type=Path, default=None, help="where to generate (default: a temp dir)")
    parser.add_argument("--keep", action="store_true", help="keep generated bags and exports")
    args = parser.parse_args(argv)

    if args.source == "synth":
        try:
            import skillformer_core.synth.generate  # noqa: F401
        except ImportError:
            args.source = "pattern"
    workdir = args.workdir or Path(tempfile.mkdtemp(prefix="bench_export_"))
    result: dict[str, Any] = {"cpus": os.cpu_count(), "source": args.source, "variants": {}}
    try:
        for kind, given in (("raw", args.raw_bags), ("compressed", args.compressed_bags)):
            t0 = time.perf_counter()
            bags = find_bags([given]) if given else generate(
                kind, args.source, workdir / f"bags_{kind}", args.episodes, args.duration, args.workers)
            generate_s = time.perf_counter() - t0
            runs = [measure(bags, workdir / f"out_{kind}_{w}_{d}", w, d)
                    for w in sorted({1, args.workers}) for d in sorted({1, DECODE_THREADS})]
            first = bag_info(bags[0])
            result["variants"][kind] = {
                "source": str(given) if given else args.source,
                "generate_s": round(generate_s, 2),
                "rgb_type": next(t["type"] for t in first["topics"] if "camera" in t["name"]),
                "bag_mb_per_recording_s": round(first["size_bytes"] / 1e6 / max(first["duration_s"], 1e-9), 1),
                "runs": runs,
                "read_and_decode_only": decode_floor(bags),
            }
        raw_best = max(r["x_realtime"] for r in result["variants"]["raw"]["runs"])
        jpeg_best = max(r["x_realtime"] for r in result["variants"]["compressed"]["runs"])
        result["x_realtime_raw"] = raw_best
        result["x_realtime_compressed"] = jpeg_best
        result["ratio_compressed_vs_raw"] = round(jpeg_best / raw_best, 3)
        result["sync"] = sync_throughput()
        result["load_average"] = [round(x, 2) for x in os.getloadavg()]
    finally:
        if not args.keep and args.workdir is None:
            shutil.rmtree(workdir, ignore_errors=True)
    print(json.dumps(result, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
