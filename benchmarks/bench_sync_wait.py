"""How long the synchronizer holds a set back: the part of end-to-end latency the policy itself adds.

ApproximateTime emits a set only once it can prove that no later message would give a better one, so
a set is released when some *later* message arrives, not when its own newest member does. This replays
recordings through the one synchronizer (``skillformer_core.sync.policy``) in their recorded arrival order
(log time = when the recorder received each message) and measures, per emitted set,

    wait = when the set was released - arrival of the set's newest member

(released by a later message's arrival, or with receipt delay bounds by the node's clock: the replay
then runs the sync node's release timer between arrivals at its ``release_period_ms``)

for several settings of the node's stamp-gap bounds (``rgb_min_interval_ms`` / ``tactile_min_interval_ms``),
arrival lag bounds (``rgb_max_lag_ms`` / ``tactile_max_lag_ms``), receipt delay bounds (``rgb_max_delay_ms`` /
``tactile_max_delay_ms``: the clock releases sets), age penalty and the ``latest`` policy (no
wait by construction; it pays in spread, reported per setting). It also reports ``rate``: sets per frame of
the slowest tactile stream, lowest and highest over the inputs (1.0 = a set for every frame of the sensor
that limits the rate). The replay is deterministic (no timing noise): it isolates the policy's share of
the end-to-end latency that ``benchmarks/bench_pipeline.py`` measures on the live nodes, and checks that
the bounded settings form exactly the sets the exact policy forms.

``--driver-form N`` replays N 20 s streams of issue #16's driver form instead of recordings (camera 30 Hz
stamped at capture and received 3-12 ms later; GelSight 25 Hz stamped at publish time 5-28 ms after
capture and received 0.5-2 ms later; 2% of tactile frames lost; the sensors' phases drawn per stream):
``skillformer_core.recordings.pattern_bags.pattern_timing`` without the pixels.

    .venv/bin/python benchmarks/bench_sync_wait.py                         # the sample bags
    .venv/bin/python benchmarks/bench_sync_wait.py data/raw --max-bags 6   # synthetic training recordings
    .venv/bin/python benchmarks/bench_sync_wait.py --driver-form 8         # issue #16's driver form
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
from skillformer_core.live.node_config import SyncNodeConfig  # noqa: E402
from skillformer_core.recordings.pattern_bags import PatternBagSpec, pattern_timing, receive_order  # noqa: E402

_NO_LAG = dict(rgb_max_lag_ms=0.0, tactile_max_lag_ms=0.0)
SETTINGS = {
    "exact (no bounds)": dict(rgb_min_interval_ms=0.0, tactile_min_interval_ms=0.0, **_NO_LAG),
    "intervals 25/10 ms, no lag bound": dict(rgb_min_interval_ms=25.0, tactile_min_interval_ms=10.0, **_NO_LAG),
    "intervals 25/10 + tactile lag 30 ms (default)": dict(rgb_min_interval_ms=25.0, tactile_min_interval_ms=10.0),
    "intervals 25/10 + lags 15/5 ms": dict(rgb_min_interval_ms=25.0, tactile_min_interval_ms=10.0,
                                           rgb_max_lag_ms=15.0, tactile_max_lag_ms=5.0),
    "default + clock, delays 15/5 ms": dict(rgb_max_delay_ms=15.0, tactile_max_delay_ms=5.0),
    "lags 15/5 + clock, delays 15/5 ms": dict(rgb_min_interval_ms=25.0, tactile_min_interval_ms=10.0,
                                              rgb_max_lag_ms=15.0, tactile_max_lag_ms=5.0,
                                              rgb_max_delay_ms=15.0, tactile_max_delay_ms=5.0),
    "default + age penalty 5": dict(age_penalty=5.0),
    "lags 15/5 ms + age penalty 5": dict(rgb_max_lag_ms=15.0, tactile_max_lag_ms=5.0, age_penalty=5.0),
    "clock, delays 15/5 ms + age penalty 5": dict(rgb_max_delay_ms=15.0, tactile_max_delay_ms=5.0, age_penalty=5.0),
    "sync_policy: latest": dict(sync_policy="latest"),
}
#: issue #16's driver form (see the module docstring)
DRIVER_FORM = dict(rgb_hz=30.0, tactile_hz=25.0, tactile_lag_ms=16.5, tactile_jitter_ms=11.5, drop_probability=0.02)
DRIVER_FORM_LATENCY_MS = ((3.0, 12.0), (0.5, 2.0), (0.5, 2.0))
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


def _driver_form(seed: int, duration_s: float = 20.0) -> list[tuple[int, int, int]]:
    """(arrival_ns, stream, stamp_ns) of one driver-form stream."""
    spec = PatternBagSpec(episode=f"driver_form_{seed}", duration_s=duration_s, seed=seed, **DRIVER_FORM)  # type: ignore[arg-type]
    return receive_order(pattern_timing(spec), DRIVER_FORM_LATENCY_MS, seed=1000 + seed)


def replay(messages: list[tuple[int, int, int]], settings: dict[str, Any]) -> dict[str, Any]:
    config = SyncNodeConfig(**settings)
    sync = config.make_synchronizer()
    period_ns = int(round(config.release_period_ms * 1e6))
    timer = sync.clock_release != "off"  # the sync node starts its release timer only then
    arrival: dict[tuple[int, int], int] = {}
    waits, sets, spreads = [], [], []

    def take(released: list, now: int) -> None:
        for synced in released:
            newest = max(arrival[(i, s)] for i, s in enumerate(synced.stamps_ns))
            waits.append((now - newest) / 1e6)
            sets.append(synced.stamps_ns)
            spreads.append(synced.spread_ns / 1e6)

    tick = None
    for now, stream, stamp in messages:
        if timer and tick is not None:
            while tick < now:
                if sync.waiting:
                    take(sync.advance(tick), tick)
                tick += period_ns
        arrival[(stream, stamp)] = now
        take(sync.add_message(stream, stamp, now, None), now)
        if tick is None:
            tick = now + period_ns
    return {"waits": waits, "sets": sets, "spreads": spreads, "violations": sync.bound_violations,
            "lag_violations": sync.lag_violations, "delay_violations": sync.delay_violations}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("paths", nargs="*", type=Path, default=[ROOT / "bags"])
    parser.add_argument("--max-bags", type=int, default=6)
    parser.add_argument("--driver-form", type=int, default=0, metavar="N",
                        help="replay N 20 s streams of issue #16's driver form instead of recordings")
    parser.add_argument("--out", type=Path, default=None)
    args = parser.parse_args(argv)
    if args.driver_form:
        sources = [f"driver_form:{seed}" for seed in range(args.driver_form)]
    else:
        sources = [str(b) for b in sorted(find_bags(args.paths))[: args.max_bags]]
    if not sources:
        raise SystemExit(f"no recordings under {[str(p) for p in args.paths]}")
    waits: dict[str, list[float]] = {name: [] for name in SETTINGS}
    spreads: dict[str, list[float]] = {name: [] for name in SETTINGS}
    same = {name: True for name in SETTINGS}
    violations = {name: 0 for name in SETTINGS}
    lag_violations = {name: 0 for name in SETTINGS}
    delay_violations = {name: 0 for name in SETTINGS}
    counts = {name: 0 for name in SETTINGS}
    rates: dict[str, list[float]] = {name: [] for name in SETTINGS}
    for source in sources:
        messages = _driver_form(int(source.split(":")[1])) if args.driver_form else _streams(Path(source))
        slowest = min(sum(1 for _, stream, _ in messages if stream == s) for s in (1, 2))
        exact = None
        for name, settings in SETTINGS.items():
            result = replay(messages, settings)
            waits[name] += result["waits"]
            spreads[name] += result["spreads"]
            counts[name] += len(result["sets"])
            rates[name].append(len(result["sets"]) / slowest)
            violations[name] += sum(result["violations"])
            lag_violations[name] += sum(result["lag_violations"])
            delay_violations[name] += sum(result["delay_violations"])
            if exact is None:
                exact = result["sets"]
            elif not any(tag in name for tag in OTHER_SETS):
                same[name] = same[name] and result["sets"][: len(exact)] == exact[: len(result["sets"])]
    rows = {}
    for name in SETTINGS:
        a, sp = np.asarray(waits[name]), np.asarray(spreads[name])
        rows[name] = {"sets": counts[name], "p50_ms": round(float(np.percentile(a, 50)), 1),
                      "p90_ms": round(float(np.percentile(a, 90)), 1), "p99_ms": round(float(np.percentile(a, 99)), 1),
                      "max_ms": round(float(a.max()), 1),
                      "rate_min": round(min(rates[name]), 3), "rate_max": round(max(rates[name]), 3),
                      "spread_p50_ms": round(float(np.percentile(sp, 50)), 1),
                      "spread_p99_ms": round(float(np.percentile(sp, 99)), 1),
                      "same_sets_as_exact": None if any(tag in name for tag in OTHER_SETS) else same[name],
                      "bound_violations": violations[name], "lag_violations": lag_violations[name],
                      "delay_violations": delay_violations[name]}
    doc = {"benchmark": "bench_sync_wait", "bags": sources, "settings": rows}
    print(f"{'setting':46s} {'sets':>6s} {'rate':>10s} {'p50':>6s} {'p90':>6s} {'p99':>6s} {'max':>6s}  "
          "spread p50/p99  same sets  violations (interval/lag/delay)")
    for name, r in rows.items():
        print(f"{name:46s} {r['sets']:6d} {r['rate_min']:4.2f}-{r['rate_max']:4.2f} {r['p50_ms']:6.1f} {r['p90_ms']:6.1f} "
              f"{r['p99_ms']:6.1f} {r['max_ms']:6.1f}  {r['spread_p50_ms']:6.1f} /{r['spread_p99_ms']:5.1f}   "
              f"{str(r['same_sets_as_exact']):9s}  {r['bound_violations']}/{r['lag_violations']}/{r['delay_violations']}")
    if args.out is not None:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps(doc, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
