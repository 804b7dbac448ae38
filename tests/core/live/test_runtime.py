"""InferenceRuntime: estimation, staleness pause/resume, clock-jump reset, planner commands, bad input."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))
from factories import tiny_checkpoint  # noqa: E402

from skillformer_core.errors import CheckpointError, ImageError, ModelError, TaskError  # noqa: E402
from skillformer_core.live.runtime import EpisodeOrigin, InferenceRuntime  # noqa: E402
from skillformer_core.tasks import builtin_task  # noqa: E402

S = 1_000_000_000


@pytest.fixture(scope="module")
def checkpoint(tmp_path_factory) -> Path:
    return tiny_checkpoint(tmp_path_factory.mktemp("ckpt") / "tiny")


def _frames(rng: np.random.Generator):
    return (rng.integers(0, 255, (48, 64, 3), dtype=np.uint8),
            rng.integers(0, 255, (48, 64, 3), dtype=np.uint8),
            rng.integers(0, 255, (48, 64, 3), dtype=np.uint8))


def _feed_fresh(rt: InferenceRuntime, now: float) -> None:
    for name in rt.monitors:
        rt.record(name, now)


def test_ticks_and_all_skills(checkpoint) -> None:
    rt = InferenceRuntime.load(checkpoint, "lamp_replacement")
    rng = np.random.default_rng(0)
    _feed_fresh(rt, 1.0)
    results = [rt.process(*_frames(rng), (t * 40_000_000,) * 3, now_s=1.0) for t in range(5)]
    assert [r.tick for r in results] == [0, 1, 2, 3, 4]
    assert all(r.progress.shape == (5,) and np.all(np.abs(r.progress) <= 1) for r in results)
    status = rt.status(1.0)
    assert status.healthy and status.counters.ticks == 5 and status.active_skill == "reach bulb"


def test_stale_input_pauses_and_recovers(checkpoint) -> None:
    rt = InferenceRuntime.load(checkpoint, "lamp_replacement", stale_after_s=0.5)
    rng = np.random.default_rng(1)
    for name in rt.monitors:
        rt.record(name, 0.0)
    assert rt.process(*_frames(rng), (0, 0, 0), now_s=0.1) is not None
    rt.record("rgb", 2.0)  # the tactile sensors stopped at t=0
    rt.record("tactile_right", 2.0)
    assert rt.stale_streams(2.0) == ["tactile_left"]
    assert rt.process(*_frames(rng), (S, S, S), now_s=2.0) is None
    status = rt.status(2.0)
    assert not status.healthy and status.counters.stale_skipped == 1
    assert any("tactile_left is stale" in m for m in status.messages)
    rt.record("tactile_left", 2.1)  # it comes back
    result = rt.process(*_frames(rng), (S, S, S), now_s=2.1)
    assert result is not None and result.tick == 1  # the episode continues where it was


def test_backward_stamp_starts_a_new_episode(checkpoint) -> None:
    rt = InferenceRuntime.load(checkpoint, "blind_cube_search")
    rng = np.random.default_rng(2)
    for t in range(3):
        rt.process(*_frames(rng), (10 * S + t,) * 3)
    looped = rt.process(*_frames(rng), (S, S, S))
    assert looped.tick == 0 and rt.status(0).counters.clock_resets == 1


def test_planner_commands(checkpoint) -> None:
    rt = InferenceRuntime.load(checkpoint, "blind_cube_search")
    assert rt.set_active("inspect box 2") == "reach box 1"
    assert rt.status(0).active_skill == "inspect box 2" and rt.status(0).active_source == "planner"
    with pytest.raises(TaskError, match="no skill 'inspect box 9'"):
        rt.set_active("inspect box 9")
    assert rt.reset("reach box 2") == 0 and rt.status(0).active_skill == "reach box 2"
    task = rt.set_task("bottle_capping")
    assert task.name == "bottle_capping" and rt.status(0).active_skill == "reach bottle cap"
    with pytest.raises(TaskError, match="task 'juggling' is neither a built-in task"):
        rt.set_task("juggling")
    assert rt.task.name == "bottle_capping"  # the failed switch kept the old task


def test_bad_frames_change_nothing(checkpoint) -> None:
    rt = InferenceRuntime.load(checkpoint, "lamp_replacement")
    rng = np.random.default_rng(3)
    rt.process(*_frames(rng), (0, 0, 0))
    rgb, left, right = _frames(rng)
    with pytest.raises(ImageError, match="tactile_left"):
        rt.process(rgb, left.astype(np.float32) * np.nan, right, (S, S, S))
    with pytest.raises(ImageError):
        rt.process(rgb[:, :, :2], left, right, (S, S, S))
    assert rt.process(rgb, left, right, (S, S, S)).tick == 1  # state untouched by the refused inputs


def test_missing_checkpoint_is_a_typed_error(tmp_path) -> None:
    with pytest.raises(CheckpointError):
        InferenceRuntime.load(tmp_path / "nothing", "lamp_replacement")


def test_every_episode_says_why_it_began(checkpoint) -> None:
    rt = InferenceRuntime.load(checkpoint, "lamp_replacement")
    rng = np.random.default_rng(4)
    # A node (re)started mid-episode: stamps far into a recording, memory empty, and the status says so.
    status = rt.status(0.0)
    assert (status.episode, status.episode_origin) == (0, EpisodeOrigin.NODE_START)
    assert status.memory_size == 0 and "empty since node start" in status.episode_note
    assert status.episode_note in status.messages
    first = rt.process(*_frames(rng), (500 * S,) * 3)
    assert first.tick == 0 and "empty since node start" in rt.status(0.0).episode_note  # still nothing in memory

    assert rt.reset() == 0
    status = rt.status(0.0)
    assert (status.episode, status.episode_origin) == (1, EpisodeOrigin.RESET)
    assert status.episode_note == "new episode (reset) with empty event memory"
    rt.process(*_frames(rng), (501 * S,) * 3)
    assert rt.status(0.0).episode_note == ""  # a running episode of its own: nothing to warn about

    rt.process(*_frames(rng), (5 * S,) * 3)  # stamps jump backwards
    status = rt.status(0.0)
    assert (status.episode, status.episode_origin) == (2, EpisodeOrigin.CLOCK_JUMP)
    assert status.counters.clock_resets == 1 and status.counters.episode_ticks == 1

    rt.set_task("bottle_capping")
    status = rt.status(0.0)
    assert (status.episode, status.episode_origin) == (3, EpisodeOrigin.TASK_SWITCH)
    assert status.episode_note == "new episode (task_switch) with empty event memory"


def test_forward_clock_jump_is_reported_and_the_episode_goes_on(checkpoint) -> None:
    rt = InferenceRuntime.load(checkpoint, "lamp_replacement")
    rng = np.random.default_rng(5)
    now, stamp = 10.0, 100 * S

    def tick(stamp_ns: int, now_s: float):
        _feed_fresh(rt, now_s)
        return rt.process(*_frames(rng), (stamp_ns,) * 3, now_s=now_s)

    for _ in range(3):
        now, stamp = now + 0.04, stamp + 40_000_000
        tick(stamp, now)
    # A pause is not a jump: stamps and arrival times advance together (a driver restarted after 2 s).
    now, stamp = now + 2.0, stamp + 2 * S
    tick(stamp, now)
    assert rt.status(now).counters.clock_jumps_forward == 0
    # The host clock steps 60 s forward between two frames 40 ms apart.
    now, stamp = now + 0.04, stamp + 60 * S
    result = tick(stamp, now)
    status = rt.status(now)
    assert status.counters.clock_jumps_forward == 1 and status.counters.clock_resets == 0
    assert result.tick == 4 and status.episode == 0  # same episode: the robot is still mid-task
    now, stamp = now + 0.04, stamp + 40_000_000
    assert tick(stamp, now).tick == 5 and rt.status(now).counters.clock_jumps_forward == 1


def test_late_delivery_after_a_gap_is_not_a_forward_jump(checkpoint) -> None:
    rt = InferenceRuntime.load(checkpoint, "lamp_replacement")
    rng = np.random.default_rng(6)
    _feed_fresh(rt, 10.6)
    rt.process(*_frames(rng), (100 * S,) * 3, now_s=10.6)  # a set delivered 0.6 s late (machine busy)
    # The next set is 1.2 s of stamps later (no sets in between: camera frames lost) but arrives promptly.
    _feed_fresh(rt, 11.21)
    rt.process(*_frames(rng), (100 * S + 1_200_000_000,) * 3, now_s=11.21)
    # Playback at 4x: stamps advance 40 ms per 10 ms of arrival.
    for k in range(1, 20):
        _feed_fresh(rt, 11.21 + 0.01 * k)
        rt.process(*_frames(rng), (100 * S + 1_200_000_000 + k * 40_000_000,) * 3, now_s=11.21 + 0.01 * k)
    assert rt.status(12.0).counters.clock_jumps_forward == 0


def test_sensor_bookkeeping_never_waits_for_a_tick_in_progress(checkpoint) -> None:
    """record()/reject()/stale_streams() are called from subscription callbacks: a tick being estimated
    (holding the estimator) must not block them, or the callbacks starve and DDS drops sensor messages."""
    import threading

    rt = InferenceRuntime.load(checkpoint, "lamp_replacement")
    rng = np.random.default_rng(5)
    _feed_fresh(rt, 1.0)
    entered, release = threading.Event(), threading.Event()
    step = rt.estimator.step

    def held_step(*args, **kwargs):
        entered.set()
        assert release.wait(10.0)
        return step(*args, **kwargs)

    rt.estimator.step = held_step  # type: ignore[method-assign]
    results: list = []
    worker = threading.Thread(target=lambda: results.append(rt.process(*_frames(rng), (0, 0, 0), now_s=1.0)))
    worker.start()
    try:
        assert entered.wait(10.0)  # the tick is inside the estimator now
        done = threading.Event()

        def callbacks() -> None:
            rt.record("rgb", 1.05, 40_000_000)
            rt.reject("tactile_left")
            assert rt.stale_streams(1.05) == []
            done.set()

        threading.Thread(target=callbacks, daemon=True).start()
        assert done.wait(5.0), "sensor bookkeeping blocked behind the tick in progress"
    finally:
        release.set()
        worker.join(10.0)
    assert results and results[0] is not None and results[0].tick == 0
    assert rt.status(1.05).counters.bad_inputs == 1


def test_recovered_events_are_counted_apart(checkpoint, tmp_path) -> None:
    # A task file that enables recovery: "inspect box 1" (conditional) counts as under way at any nonzero
    # progress (threshold 1e-6), so "reach box 1" -- which the tiny model never drives to 0.95 -- is
    # recovered after two ticks, and "inspect box 1" then fires by its own threshold.
    data = builtin_task("blind_cube_search").to_dict() | {"successor_evidence": 0.7, "successor_ticks": 2}
    data.pop("entry_guard_ticks")  # the shipped guard would hold "inspect box 1" back on its first tick
    data.pop("confirm_level")  # ... and the shipped confirmation its announcement
    data["skills"][1]["event_threshold"] = 1e-6
    path = tmp_path / "blind_recovering.yaml"
    path.write_text(yaml.safe_dump(data))
    rt = InferenceRuntime.load(checkpoint, str(path))
    rng = np.random.default_rng(4)
    events = [rt.process(*_frames(rng), (S + t * 40_000_000,) * 3).event for t in range(3)]
    assert [None if e is None else (e.skill, e.trigger) for e in events] == [
        None, ("reach box 1", "successor"), ("inspect box 1", "threshold")]
    counters = rt.status(0).counters
    assert (counters.events, counters.events_recovered) == (2, 1)


def _custom_checkpoint(path: Path) -> Path:
    """A tiny checkpoint trained (as the trainer records it) on a task that is no built-in one."""
    import torch

    from factories import tiny_model_config
    from skillformer_core.model import SkillEmbeddings, build_model, save_checkpoint
    from skillformer_core.tasks import task_from_dict

    task = task_from_dict({"name": "squeeze_test", "memory_slots": 1, "skills": [
        {"name": "grasp ball", "progress_type": "continuous", "next": "squeeze ball"},
        {"name": "squeeze ball", "progress_type": "discrete", "event_threshold": 0.5}]})
    torch.manual_seed(0)
    embeddings = SkillEmbeddings(task.name, task.skill_names, torch.nn.functional.normalize(torch.randn(2, 384), dim=1))
    save_checkpoint(path, build_model(tiny_model_config()), skill_embeddings=[embeddings],
                    metadata={"task": task.name, "task_spec": task.to_dict(), "tick_rate_hz": 25.0})
    return path


def test_the_checkpoint_carries_its_task(tmp_path) -> None:
    checkpoint = _custom_checkpoint(tmp_path / "squeeze")
    rt = InferenceRuntime.load(checkpoint)  # no task: the stored graph (no YAML file anywhere)
    assert rt.task.name == "squeeze_test" and rt.task.skill_names == ("grasp ball", "squeeze ball")
    assert rt.task.thresholds() == (0.95, 0.5) and rt.status(0).active_skill == "grasp ball"
    assert InferenceRuntime.load(checkpoint, "").task == rt.task  # the node's default parameter
    assert InferenceRuntime.load(checkpoint, "squeeze_test").task == rt.task  # its name: the stored graph
    with pytest.raises(TaskError, match=r"was not trained on task 'lamp_replacement' .*squeeze_test: "
                                        r"\['grasp ball', 'squeeze ball'\]"):
        InferenceRuntime.load(checkpoint, "lamp_replacement")
    other = tmp_path / "renamed_skill.yaml"
    other.write_text(yaml.safe_dump({"name": "squeeze_test", "memory_slots": 1, "skills": [
        {"name": "grasp ball", "progress_type": "continuous", "next": "press ball"},
        {"name": "press ball", "progress_type": "discrete"}]}))
    with pytest.raises(TaskError, match=r"trained on \['grasp ball', 'squeeze ball'\] \(missing \['press ball'\], "
                                        r"extra \['squeeze ball'\]\)"):
        InferenceRuntime.load(checkpoint, str(other))
    # The same vocabulary with other thresholds is a deliberate choice and is used as given.
    tuned = tmp_path / "tuned.yaml"
    tuned.write_text(yaml.safe_dump({**rt.task.to_dict(), "skills": [
        {"name": "grasp ball", "progress_type": "continuous", "event_threshold": 0.9, "next": "squeeze ball"},
        {"name": "squeeze ball", "progress_type": "discrete", "event_threshold": 0.3}]}))
    assert InferenceRuntime.load(checkpoint, str(tuned)).task.thresholds() == (0.9, 0.3)
    assert rt.set_task("").name == "squeeze_test"


def test_a_checkpoint_without_a_recorded_task_needs_one(checkpoint) -> None:
    with pytest.raises(TaskError, match="does not record the task it was trained on .*blind_cube_search, bottle_capping"):
        InferenceRuntime.load(checkpoint)


def test_diagnostic_level_and_message() -> None:
    from skillformer_core.sync.monitor import Health, Level, StreamStatus, StreamVerdict
    from skillformer_core.live.runtime import RuntimeCounters, RuntimeStatus

    def status(health: Health, **kw) -> RuntimeStatus:
        streams = (StreamStatus("rgb", Health.OK, 30.0, 10, 0, 0.01),
                   StreamStatus("tactile_left", health, 25.0, 10, 0, 0.9))
        return RuntimeStatus(task="t", healthy=health is Health.OK, streams=streams, active_skill=None,
                             active_source="tracker", memory_size=0, memory_capacity=1,
                             counters=RuntimeCounters(), latency_ms_p50=1.0, latency_ms_p99=2.0, **kw)

    ok = [StreamVerdict("rgb", Level.OK, ""), StreamVerdict("tactile_left", Level.OK, "")]
    stale = [ok[0], StreamVerdict("tactile_left", Level.WARN, "stale for 0.9 s")]
    assert status(Health.OK).diagnostic(ok, published=5) == (Level.OK, "ok")
    assert status(Health.STALE).stale_streams == ("tactile_left",)
    # Stale before anything was published is start-up (WARN); after, a planner relied on it (ERROR).
    assert status(Health.STALE).diagnostic(stale, published=0) == (
        Level.WARN, "stale input, progress paused: tactile_left: stale for 0.9 s")
    assert status(Health.STALE).diagnostic(stale, published=3)[0] is Level.ERROR
    # A stream the synchronizer judges bad while fresh is named without "paused".
    assert status(Health.OK).diagnostic(stale, published=3) == (Level.WARN, "tactile_left: stale for 0.9 s")
    refused = status(Health.OK, rate_state="refused", rate_note="input at 15 Hz, trained at 30 Hz",
                     episode_note="episode 2 began: clock reset")
    assert refused.diagnostic(ok, published=3) == (
        Level.ERROR, "input at 15 Hz, trained at 30 Hz; episode 2 began: clock reset")
    unadapted = status(Health.OK, rate_state="unadapted", rate_note="input at 15 Hz")
    assert unadapted.diagnostic(ok, published=3) == (Level.WARN, "input at 15 Hz")


def test_malformed_stamps_are_a_model_error_and_change_nothing(checkpoint) -> None:
    rt = InferenceRuntime.load(checkpoint, "lamp_replacement")
    rng = np.random.default_rng(7)
    _feed_fresh(rt, 1.0)
    first = rt.process(*_frames(rng), (0, 0, 0), now_s=1.0)
    for bad in ((1, 2), (1, 2, 3, 4), (-1, 0, 0), ("a", 0, 0), (1.5, 0, 0), (True, 0, 0), None, 7):
        with pytest.raises(ModelError, match="three non-negative integer stamps"):
            rt.process(*_frames(rng), bad, now_s=1.0)
    after = rt.process(*_frames(rng), (40_000_000,) * 3, now_s=1.0)
    assert first.tick == 0 and after.tick == 1 and rt.status(1.0).counters.ticks == 2


def test_frames_encoded_ahead_are_counted_and_give_the_same_progress(checkpoint) -> None:
    ahead = InferenceRuntime.load(checkpoint, "lamp_replacement")
    plain = InferenceRuntime.load(checkpoint, "lamp_replacement")
    rng = np.random.default_rng(3)
    for t in range(6):
        frames = _frames(rng)
        stamps = (t * 40_000_000,) * 3
        assert ahead.encode_ahead("rgb", frames[0]) and ahead.encode_ahead("tactile_right", frames[2])
        np.testing.assert_allclose(ahead.process(*frames, stamps).progress, plain.process(*frames, stamps).progress,
                                   atol=1e-5)
    counters = ahead.status(0.0).counters
    assert counters.encoded_ahead == 12 and counters.encoded_ahead_used == 12
    assert plain.status(0.0).counters.encoded_ahead_used == 0
