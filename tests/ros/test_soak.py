"""The soak benchmark in its CI form: benchmarks/bench_soak.py's code for ~20 s, with loose limits.

Real processes (fake drivers, skillformer-sync, skillformer-infer with the shipped lamp checkpoint; or
skillformer-infer synchronizing the drivers itself, ``input_mode: in_process``),
small frames so the run measures the pipeline rather than DDS fragmentation. The same criteria as the
10-minute benchmark: nodes alive, every message well-formed, no tick lost inside the pipeline without
being counted on /diagnostics, the planner gets every published tick, a bounded queue, no growing lag;
memory growth only with a generous bound (20 s is mostly warm-up), and nothing about speed.
"""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import pytest

pytest.importorskip("rclpy")

pytestmark = [pytest.mark.ros, pytest.mark.slow]

ROOT = Path(__file__).resolve().parents[2]


def _bench():
    spec = importlib.util.spec_from_file_location("bench_soak", ROOT / "benchmarks" / "bench_soak.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules["bench_soak"] = module  # dataclasses resolve annotations through sys.modules
    spec.loader.exec_module(module)
    return module


@pytest.mark.parametrize("in_process", [False, True], ids=["sync_node", "in_process"])
def test_short_soak(tmp_path: Path, in_process: bool) -> None:
    bench = _bench()
    checkpoint = ROOT / "checkpoints" / "cpu_lamp_replacement"
    if not (checkpoint / "config.json").is_file():
        pytest.skip("the shipped checkpoint is not present")
    config = bench.SoakConfig(seconds=20.0, checkpoint=checkpoint, rgb_size=(128, 96), tactile_size=(64, 48),
                              sample_period_s=1.0, warmup_s=5.0, window_s=5.0, drain_s=2.0,
                              infer_overrides={"num_threads": 1, "trained_tick_rate_hz": 25.0},
                              in_process=in_process)
    result = bench.run_soak(config, tmp_path / "soak", log=lambda _: None)
    limits = bench.SoakLimits(max_rss_slope_mb_per_min=200.0, max_rss_delta_mb=60.0, max_lag_growth_ms=1500.0,
                              max_missed_ticks=5, max_missed_fraction=0.01, min_published_fraction=0.05)
    criteria = bench.evaluate(result, limits)
    failed = {name: c for name, c in criteria.items() if not c["ok"]}
    logs = {p.name: p.read_text()[-2000:] for p in (tmp_path / "soak").glob("*.log")}
    assert not failed, (failed, result["ticks"], result["messages"]["violations"], logs)

    ticks, messages = result["ticks"], result["messages"]
    assert ticks["expected"] > 100 and messages["progress"] > 20
    assert messages["progress"] == ticks["received_by_planner"] == ticks["published_by_infer"]
    assert messages["invalid"] == 0 and messages["violations"] == []
    # The accounting closes: expected = received + counted drops + the measured stages of what is left.
    assert ticks["expected"] == (ticks["received_by_planner"] + ticks["counted_total"]
                                 + sum(ticks["breakdown"].values()))
    # In process there is no skillformer-sync: the inference node counts the streams itself.
    assert set(result["memory"]) == ({"infer"} if in_process else {"sync", "infer"})
    for m in result["memory"].values():
        assert len(m["samples"]) >= 10
    assert {row["t"] for row in result["queue"]["series"]} and result["nodes_died"] == []


def test_sync_overrides_are_typed_by_the_node_config_and_unknown_keys_refused() -> None:
    from skillformer_core.live.node_config import SyncNodeConfig

    bench = _bench()
    got = bench.parse_overrides(["sync_policy=latest", "rgb_max_delay_ms=12.5", "age_penalty=5"], SyncNodeConfig)
    assert got == {"sync_policy": "latest", "rgb_max_delay_ms": 12.5, "age_penalty": 5.0}
    assert isinstance(got["age_penalty"], float)
    with pytest.raises(SystemExit, match="rgb_max_delay"):  # the message lists the parameters it knows
        bench.parse_overrides(["no_such_parameter=1"], SyncNodeConfig)
    with pytest.raises(SystemExit, match="takes a float"):
        bench.parse_overrides(["slop_ms=fast"], SyncNodeConfig)


def test_accounting_counts_rate_adaptation_and_frames_the_drivers_never_published() -> None:
    """A driver-form run's figures (lamp, `sync_policy: latest`, 60 s): the drivers lost 43 GelSight
    frames on purpose, which the synchronizer reports from stamp gaps; the inference node's rate
    adaptation skipped 66 sets and repeated 21 (input 25 Hz, trained 22.7 Hz). Everything is accounted."""
    bench = _bench()
    drivers = {"rgb": 1800, "tactile_left": 1470, "tactile_right": 1466}
    lost = {"rgb": 0, "tactile_left": 39, "tactile_right": 43}
    sync = {"sets_published": "1439", "output_queue_drops": "0", "tactile_right.received": "1466",
            "tactile_right.sync_dropped": "27", "tactile_right.missing_estimated": "43",
            "rgb.received": "1800", "rgb.missing_estimated": "0"}
    infer = {"observations_received": "1439", "published": "1394", "queue_drops": "0", "stale_skipped": "0",
             "bad_inputs": "0", "synced_missing": "0", "rate_skipped": "66", "rate_repeated": "21",
             "rate_refused": "0"}
    ticks = bench.tick_accounting(drivers, sync, infer, received=1394, lost_by_drivers=lost)
    assert ticks["limiting_stream"] == "tactile_right" and ticks["expected"] == 1466
    assert ticks["counted_drops"]["infer.rate_skipped"] == 66 and ticks["counted_drops"]["infer.rate_repeated"] == -21
    assert ticks["missed_beyond_counted"] == 0 and ticks["breakdown"]["in_infer_queue_or_worker"] == 0
    assert ticks["expected"] == ticks["received_by_planner"] + ticks["counted_total"] + sum(ticks["breakdown"].values())
    assert ticks["lost_by_drivers"] == 43
    limits = bench.SoakLimits()
    result = {"ticks": ticks, "nodes_died": [], "messages": {"invalid": 0, "progress": 1394},
              "queue": {"queue_len_max": 1, "queue_size": 2, "lag": {"growth_ms": 0.0}}, "memory": {}}
    criteria = bench.evaluate(result, limits)
    assert criteria["missed_in_pipeline_uncounted"]["ok"] and criteria["transport_loss_unreported"]["value"] == 0
    # Without the drivers' own count the 43 reported frames look like an over-report.
    ticks_blind = bench.tick_accounting(drivers, sync, infer, received=1394)
    assert bench.evaluate({**result, "ticks": ticks_blind}, limits)["transport_loss_unreported"]["value"] == -43
    # In process the inference node's diagnostics are both the synchronizer's and its own.
    merged = {**sync, **infer}
    ticks_ip = bench.tick_accounting(drivers, None, merged, received=1394, lost_by_drivers=lost)
    assert ticks_ip["missed_beyond_counted"] == 0 and "sync.output_queue_drops" not in ticks_ip["counted_drops"]
