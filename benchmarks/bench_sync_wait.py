"""How long the synchronizer holds a set back: the part of end-to-end latency the policy itself adds.

ApproximateTime emits a set only once it can prove that no later message would give a better one, so
a set is released when some *later* message arrives, not when its own newest member does. This replays
recordings through the one synchronizer (``skillformer_core.sync``) in their recorded arrival order
(log time = when the recorder received each message) and measures, per emitted set,

    wait = arrival of the message whose arrival released the set - arrival of the set's newest member

for several settings of the node's stamp-gap bounds (``rgb_min_interval_ms`` / ``tactile_min_interval_ms``),
age penalty and the ``latest`` policy (no wait by construction; it pays in spread, reported per setting). The replay is deterministic (no timing noise): it isolates the policy's share of the
end-to-end latency that ``benchmarks/bench_pipeline.py`` measures on the live nodes, and checks that the
bounded settings form exactly the sets the exact policy forms.

    .venv/bin/python benchmarks/bench_sync_wait.py                         # the sample bags
    .venv/bin/python benchmarks/bench_sync_wait.py data/raw --max-bags 6   # synthetic training recordings
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from skillformer_core.bag import BagReader, find_bags  # noqa: E402
from skillformer_core.node_config import SyncNodeConfig  # noqa: E402

SETTINGS = {
    "exact (no bounds)": dict(rgb_min_interval_ms=0.0, tactile_min_interval_ms=0.0),
    "bounds 25/10 ms (default)": dict(rgb_min_interval_ms=25.0, tactile_min_interval_ms=10.0),
    "bounds 30/15 ms": dict(rgb_min_interval_ms=30.0, tactile_min_interval_ms=15.0),
    "bounds 25/10 + age penalty 5": dict(rgb_min_interval_ms=25.0, tactile_min_interval_ms=10.0, age_penalty=5.0),
    "sync_policy: latest": dict(sync_policy="latest"),
}
#: settings that form other sets than exact ApproximateTime by design (no same-sets check)
OTHER_SETS = ("age penalty", "latest")


def _streams(bag: Path) -> list[tuple[int, int, int]]:
    """(arrival_ns, stream, stamp_ns) of the three sensor streams in arrival order."""
    with BagReader(bag) as reader:
        topics = list(reader.topics)
        role = {t: 0 if "camera" in t else 1 if "left" in t else 2 for t in topics
                if "camera" in t or "left" in t or "right" in t}
        out = [(rec.log_time_ns, role[rec.topic], rec.stamp_ns) for rec in reader.images(list(role))]
    return sorted(out)


def replay(messages: list[tuple[int, int, int]], settings: dict[str, Any]) -> dict[str, Any]:
    sync = SyncNodeConfig(**settings).make_synchronizer()
    arrival: dict[tuple[int, int], int] = {}
    waits, sets, spreads = [], [], []
    for now, stream, stamp in messages:
        arrival[(stream, stamp)] = now
        for synced in sync.add(stream, stamp, None):
            newest = max(arrival[(i, s)] for i, s in enumerate(synced.stamps_ns))
            waits.append((now - newest) / 1e6)
            sets.append(synced.stamps_ns)
            spreads.append(synced.spread_ns / 1e6)
    return {"waits": waits, "sets": sets, "spreads": spreads, "violations": sync.bound_violations}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("paths", nargs="*", type=Path, default=[ROOT / "bags"])
    parser.add_argument("--max-bags", type=int, default=6)
    parser.add_argument("--out", type=Path, default=None)
    args = parser.parse_args(argv)
    bags = sorted(find_bags(args.paths))[: args.max_bags]
    if not bags:
        raise SystemExit(f"no recordings under {[str(p) for p in args.paths]}")
    waits: dict[str, list[float]] = {name: [] for name in SETTINGS}
    spreads: dict[str, list[float]] = {name: [] for name in SETTINGS}
    same = {name: True for name in SETTINGS}
    violations = {name: 0 for name in SETTINGS}
    counts = {name: 0 for name in SETTINGS}
    for bag in bags:
        messages = _streams(bag)
        exact = None
        for name, settings in SETTINGS.items():
            result = replay(messages, settings)
            waits[name] += result["waits"]
            spreads[name] += result["spreads"]
            counts[name] += len(result["sets"])
            violations[name] += sum(result["violations"])
            if exact is None:
                exact = result["sets"]
            elif not any(tag in name for tag in OTHER_SETS):
                same[name] = same[name] and result["sets"][: len(exact)] == exact[: len(result["sets"])]
    rows = {}
    for name in SETTINGS:
        a, sp = np.asarray(waits[name]), np.asarray(spreads[name])
        rows[name] = {"sets": counts[name], "p50_ms": round(float(np.percentile(a, 50)), 1),
                      "p90_ms": round(float(np.percentile(a, 90)), 1), "p99_ms": round(float(np.percentile(a, 99)), 1),
                      "spread_p50_ms": round(float(np.percentile(sp, 50)), 1),
                      "spread_p99_ms": round(float(np.percentile(sp, 99)), 1),
                      "same_sets_as_exact": None if any(tag in name for tag in OTHER_SETS) else same[name],
                      "bound_violations": violations[name]}
    doc = {"benchmark": "bench_sync_wait", "bags": [str(b) for b in bags], "settings": rows}
    print(f"{'setting':34s} {'sets':>6s} {'p50':>6s} {'p90':>6s} {'p99':>6s}  spread p50/p99  same sets  violations")
    for name, r in rows.items():
        print(f"{name:34s} {r['sets']:6d} {r['p50_ms']:6.1f} {r['p90_ms']:6.1f} {r['p99_ms']:6.1f}  "
              f"{r['spread_p50_ms']:6.1f} /{r['spread_p99_ms']:5.1f}   {str(r['same_sets_as_exact']):9s}  "
              f"{r['bound_violations']}")
    if args.out is not None:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps(doc, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
