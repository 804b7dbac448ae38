"""InferenceRuntime with sensors at another rate than trained, and naming the culprit stream."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

from skillformer_core.model import load_checkpoint
from skillformer_core.sync.monitor import Health, Level, StreamMonitor, stream_verdict, summarize, with_upstream
from skillformer_core.live.runtime import InferenceRuntime
from skillformer_core.tasks import builtin_task

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))
from factories import tiny_checkpoint  # noqa: E402

FRAME = np.zeros((48, 64, 3), dtype=np.uint8)


@pytest.fixture(scope="module")
def loaded(tmp_path_factory):
    return load_checkpoint(tiny_checkpoint(tmp_path_factory.mktemp("ckpt") / "ckpt"))


def _run(runtime: InferenceRuntime, rate_hz: float, seconds: float) -> list[int]:
    period = round(1e9 / rate_hz)
    counts = []
    for k in range(int(rate_hz * seconds)):
        t = 10**18 + k * period
        counts.append(len(runtime.process_ticks(FRAME, FRAME, FRAME, (t, t + 1_000_000, t + 2_000_000))))
    return counts


def test_20hz_sets_give_25hz_ticks_and_the_status_says_so(loaded) -> None:
    runtime = InferenceRuntime(loaded, builtin_task("lamp_replacement"))
    counts = _run(runtime, 20.0, 4.0)
    assert sum(counts) == runtime.counters.ticks == 80 + runtime.counters.rate_repeated
    assert runtime.counters.rate_repeated == pytest.approx((80 - 8) / 4, abs=1)  # every 4th set held once
    status = runtime.status(0.0)
    assert status.trained_rate.rate_hz == 25.0 and status.trained_rate.source == "checkpoint"
    assert status.input_rate_hz == pytest.approx(20.0) and status.rate_state == "resampling"
    assert status.rate_note == "input sets at 20.0 Hz, trained at 25 Hz: resampled to 25 Hz (repeating held sets)"
    assert status.rate_note in status.messages
    # A held set's ticks are 1 ns apart: strictly increasing stamps for the planner and the episode format.
    held = []
    for k in range(80, 84):
        t = 10**18 + k * 50_000_000
        held += runtime.process_ticks(FRAME, FRAME, FRAME, (t, t, t))
    stamps = [r.stamp_ns for r in held]
    assert len(stamps) == 5 and all(b > a for a, b in zip(stamps, stamps[1:]))
    assert 1 in np.diff(stamps)


def test_refused_rate_estimates_nothing(loaded) -> None:
    runtime = InferenceRuntime(loaded, builtin_task("lamp_replacement"), rate_adaptation="refuse")
    counts = _run(runtime, 20.0, 2.0)
    assert counts[:8] == [1] * 8 and sum(counts[8:]) == 0 and runtime.counters.rate_refused == 32
    assert runtime.status(0.0).rate_state == "refused"


def test_matching_rate_changes_nothing(loaded) -> None:
    runtime = InferenceRuntime(loaded, builtin_task("lamp_replacement"))
    assert _run(runtime, 25.0, 2.0) == [1] * 50 and runtime.status(0.0).rate_note == ""


def test_upstream_health_names_the_stopped_stream_only() -> None:
    monitors = [StreamMonitor(n) for n in ("rgb", "tactile_left", "tactile_right")]
    for m in monitors:
        m.record(0.0)
    local = [m.status(5.0) for m in monitors]  # the sets stopped: all stale here
    named = with_upstream(local, {"rgb": Health.OK, "tactile_left": Health.OK, "tactile_right": Health.STALE},
                          "skillformer_sync")
    assert [s.health for s in named] == [Health.OK, Health.OK, Health.STALE]
    level, message = summarize([stream_verdict(s) for s in named])
    assert level is Level.WARN and message == "tactile_right: stale, nothing for 5.0 s (reported by skillformer_sync)"
    # An upstream calling everything OK cannot explain stopped sets: the local view stays.
    unchanged = with_upstream(local, {n: Health.OK for n in ("rgb", "tactile_left", "tactile_right")}, "x")
    assert [s.health for s in unchanged] == [Health.STALE] * 3


def test_every_message_rejected_is_an_error_with_the_reason() -> None:
    monitor = StreamMonitor("tactile_left")
    for _ in range(3):
        monitor.reject("/gs: image encoding 'yuv422' is packed YUV")
    verdict = stream_verdict(monitor.status(1.0))
    assert verdict.level is Level.ERROR
    assert verdict.reason == "every message rejected (3): /gs: image encoding 'yuv422' is packed YUV"


def test_a_checkpoint_without_its_rate_is_not_resampled(tmp_path) -> None:
    # Older checkpoints do not record the rate they were trained at: 25 Hz is only assumed, which is no
    # ground for repeating or skipping sets, so each set is one tick.
    path = tiny_checkpoint(tmp_path / "old")
    import json

    document = json.loads((path / "config.json").read_text())
    del document["metadata"]["tick_rate_hz"]
    (path / "config.json").write_text(json.dumps(document))
    runtime = InferenceRuntime(load_checkpoint(path), builtin_task("lamp_replacement"))
    counts = _run(runtime, 20.0, 2.0)
    assert counts == [1] * 40 and runtime.counters.rate_repeated == 0
    assert runtime.status(0.0).trained_rate.source == "assumed"


def test_sets_dropped_before_estimation_do_not_look_like_slow_sensors(loaded) -> None:
    # A busy node's drop-oldest queue estimates every other set of 25 Hz input. Measured from the sets it
    # estimates, the input looks like 12.5 Hz (held sets repeated: more compute, more drops); measured
    # from arrivals (observe_set, as the node calls it), the input is at the trained rate: one tick per set.
    period = 40_000_000
    for observe, repeated in ((False, True), (True, False)):
        runtime = InferenceRuntime(loaded, builtin_task("lamp_replacement"), trained_rate_hz=25.0)
        counts = []
        for k in range(100):
            t = 10**18 + k * period
            stamps = (t, t + 1_000_000, t + 2_000_000)
            if observe:
                runtime.observe_set(stamps)
            if k % 2 == 0:  # the other set is dropped from the queue while the model is busy
                counts.append(len(runtime.process_ticks(FRAME, FRAME, FRAME, stamps)))
        assert (runtime.counters.rate_repeated > 0) is repeated
        if observe:
            assert set(counts) == {1} and runtime.resampler.state == "matched"
            assert runtime.resampler.input_rate_hz == pytest.approx(25.0)
