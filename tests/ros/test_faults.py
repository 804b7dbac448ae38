"""Sensor faults against the real nodes: skillformer-sync and skillformer-infer as separate processes,
fake UMI-Tac drivers (skillformer_ros.fake_drivers) in this process with stamps under the test's control.

Each fault: the nodes survive it, /diagnostics reports it, and progress resumes without a restart.
Covered here: a tactile sensor that bursts (flushes a backlog at once), arrives out of order, jumps its
clock (all sensors forwards, all backwards, one sensor for one message), and restarts (stops, a new
publisher, new stamps); and the inference node restarted mid-episode, which starts with empty event
memory and says so. A stalled sensor and malformed images are covered by tests/ros/test_nodes.py.
"""

from __future__ import annotations

import contextlib
import sys
import time
from pathlib import Path

import pytest

rclpy = pytest.importorskip("rclpy")

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus  # noqa: E402
from rclpy.node import Node  # noqa: E402

from skillformer_msgs.msg import SkillProgress  # noqa: E402
from skillformer_ros.fake_drivers import FakeUmiTacDrivers  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from factories import tiny_checkpoint  # noqa: E402
from ros.nodeproc import node_process, wait_for  # noqa: E402

pytestmark = [pytest.mark.ros, pytest.mark.slow]

TOPICS = ("/f/camera/color/image_raw", "/f/gsmini_left/image_raw", "/f/gsmini_right/image_raw")
LEFT = 1
PERIOD_NS = 40_000_000
S = 1_000_000_000


class Rig:
    """The drivers on a controllable sensor clock, plus everything the nodes publish, as received."""

    def __init__(self, node: Node, tmp_path: Path) -> None:
        self.node = node
        self.tmp_path = tmp_path
        self.drivers = FakeUmiTacDrivers(node, TOPICS, rgb_size=(96, 72), tactile_size=(64, 48),
                                         rates_hz=(25.0, 25.0, 25.0))
        self.clock_ns = self.drivers.now_ns()  # the sensors' clock: the tests move it
        self.progress: list[SkillProgress] = []
        self.diagnostics: dict[str, list[DiagnosticStatus]] = {"inference": [], "synchronizer": []}
        node.create_subscription(SkillProgress, "/f/skill_progress", self.progress.append, 200)
        node.create_subscription(DiagnosticArray, "/diagnostics", self._on_diagnostics, 100)
        self.held: list[int] = []  # left stamps held back (a hiccup), published later as a burst
        self.procs: dict[str, object] = {}

    def _on_diagnostics(self, array: DiagnosticArray) -> None:
        for status in array.status:
            for kind, statuses in self.diagnostics.items():
                if status.name.endswith(f": {kind}"):
                    statuses.append(status)

    def values(self, kind: str) -> dict[str, str]:
        assert self.diagnostics[kind], f"no {kind} diagnostics yet"
        return {kv.key: kv.value for kv in self.diagnostics[kind][-1].values}

    def count(self, kind: str, key: str) -> int:
        return int(self.values(kind)[key])

    def step(self, left: str = "send", left_stamp_ns: int | None = None) -> None:
        """One 25 Hz tick of all three sensors; ``left``: "send", "hold" (keep for a burst), "skip"."""
        self.clock_ns += PERIOD_NS
        self.drivers.publish(0, self.clock_ns)
        if left == "send":
            self.drivers.publish(LEFT, self.clock_ns + 4_000_000 if left_stamp_ns is None else left_stamp_ns)
        elif left == "hold":
            self.held.append(self.clock_ns + 4_000_000)
        self.drivers.publish(2, self.clock_ns + 8_000_000)

    def run(self, seconds: float, **step_kwargs) -> None:
        end = time.monotonic() + seconds
        due = time.monotonic()
        while time.monotonic() < end:
            if time.monotonic() >= due:
                self.step(**step_kwargs)
                due += PERIOD_NS / S
            rclpy.spin_once(self.node, timeout_sec=0.005)

    def spin(self) -> None:
        self.run(0.05)

    def stamps(self, since: int = 0) -> list[int]:
        return [m.header.stamp.sec * S + m.header.stamp.nanosec for m in self.progress[since:]]

    def wait_progress(self, count: int, since: int, timeout_s: float = 20.0, after_ns: int = 0) -> bool:
        """``count`` progress messages after index ``since`` stamped later than ``after_ns``."""
        return wait_for(lambda: sum(1 for s in self.stamps(since) if s > after_ns) >= count, timeout_s, spin=self.spin)

    def fresh_diagnostics(self, kind: str = "inference", count: int = 2) -> None:
        """Wait for ``count`` diagnostics published from now on (the counters then include what just happened)."""
        n = len(self.diagnostics[kind])
        assert wait_for(lambda: len(self.diagnostics[kind]) >= n + count, 10.0, spin=self.spin)

    def accounted(self) -> None:
        """Every set that reached the inference node is published or counted (<= 1 in the worker)."""
        v = {k: int(x) for k, x in self.values("inference").items() if x.lstrip("-").isdigit()}
        # A set resampled to the trained rate is published as many times as the ticks it became.
        counted = (v["published"] - v["rate_repeated"] + v["rate_skipped"] + v["rate_refused"] + v["queue_drops"]
                   + v["stale_skipped"] + v["bad_inputs"] + v["queue_len"])
        assert 0 <= v["observations_received"] - counted <= 1, self.values("inference")

    def log(self, name: str) -> str:
        return (self.tmp_path / f"{name}.log").read_text()


def _infer_params(checkpoint: Path) -> dict:
    return dict(checkpoint=str(checkpoint), task="lamp_replacement", synced_topic="/f/synced",
                progress_topic="/f/skill_progress", events_topic="/f/skill_events",
                active_skill_topic="/f/active_skill", stale_after_s=0.3, diagnostics_period_s=0.2,
                queue_size=4, num_threads=1)


@pytest.fixture(scope="module")
def rig(tmp_path_factory):
    tmp_path = tmp_path_factory.mktemp("faults")
    checkpoint = tiny_checkpoint(tmp_path / "ckpt")
    rclpy.init()
    node = Node("skillformer_fault_test")
    rig = Rig(node, tmp_path)
    sync_params = dict(rgb_topic=TOPICS[0], tactile_left_topic=TOPICS[1], tactile_right_topic=TOPICS[2],
                       output_topic="/f/synced", slop_ms=20.0)
    with contextlib.ExitStack() as stack:
        rig.procs["sync"] = stack.enter_context(
            node_process("skillformer_ros.sync_node", tmp_path / "sync.log", sync_params))
        rig.infer_stack = contextlib.ExitStack()
        rig.procs["infer"] = rig.infer_stack.enter_context(
            node_process("skillformer_ros.infer_node", tmp_path / "infer.log", _infer_params(checkpoint)))
        rig.checkpoint = checkpoint
        stack.callback(lambda: rig.infer_stack.close())
        assert rig.wait_progress(10, 0, timeout_s=60.0), rig.log("infer")
        # Both nodes' diagnostics are heard before any test reads them (discovery can lag on a loaded machine).
        assert wait_for(lambda: all(rig.diagnostics[k] for k in ("synchronizer", "inference")), 30.0, spin=rig.spin), \
            {k: len(v) for k, v in rig.diagnostics.items()}
        yield rig
    node.destroy_node()
    rclpy.try_shutdown()


def _alive(rig: Rig) -> None:
    for name, proc in rig.procs.items():
        assert proc.poll() is None, f"{name} died:\n{rig.log(name)[-3000:]}"


def test_burst_after_a_hiccup(rig: Rig) -> None:
    rig.fresh_diagnostics()
    stale_before = sum(1 for s in rig.diagnostics["inference"] if "stale" in s.message)
    left_received = rig.count("synchronizer", "tactile_left.received")
    since, last_stamp = len(rig.progress), max(rig.stamps())
    # The left GelSight driver hangs for 1 s, then flushes the 25 frames it captured, all at once.
    rig.run(1.0, left="hold")
    for stamp in rig.held:
        rig.drivers.publish(LEFT, stamp)
    rig.held.clear()
    burst_end = rig.clock_ns
    rig.run(0.5)
    assert rig.wait_progress(10, since, after_ns=burst_end), rig.log("infer")
    rig.fresh_diagnostics()
    rig.fresh_diagnostics("synchronizer", 1)
    _alive(rig)
    # Reported: the hiccup as stale input, the burst as received frames (none refused) and counted drops.
    assert sum(1 for s in rig.diagnostics["inference"] if "stale" in s.message) > stale_before
    assert rig.count("synchronizer", "tactile_left.received") - left_received >= 20
    assert rig.count("synchronizer", "tactile_left.rejected") == 0
    rig.accounted()
    stamps = rig.stamps(since)
    assert stamps == sorted(set(stamps)) and stamps[0] > last_stamp  # order kept through the burst


def test_out_of_order_tactile_frames(rig: Rig) -> None:
    rig.fresh_diagnostics("synchronizer", 1)
    dropped = rig.count("synchronizer", "tactile_left.sync_dropped")
    resets = rig.count("synchronizer", "clock_resets")
    since = len(rig.progress)
    # For 2 s the left driver swaps every pair of frames: frame k+1 goes out before frame k.
    end = time.monotonic() + 2.0
    pending: int | None = None
    while time.monotonic() < end:
        rig.clock_ns += PERIOD_NS
        rig.drivers.publish(0, rig.clock_ns)
        if pending is None:
            pending = rig.clock_ns + 4_000_000
        else:
            rig.drivers.publish(LEFT, rig.clock_ns + 4_000_000)
            rig.drivers.publish(LEFT, pending)
            pending = None
        rig.drivers.publish(2, rig.clock_ns + 8_000_000)
        t_next = time.monotonic() + PERIOD_NS / S
        while time.monotonic() < t_next:
            rclpy.spin_once(rig.node, timeout_sec=0.005)
    during = len(rig.progress) - since
    rig.run(0.5)
    rig.fresh_diagnostics("synchronizer", 1)
    rig.fresh_diagnostics()
    _alive(rig)
    # Each late frame is dropped by the synchronizer and counted; it is jitter, not a clock jump.
    assert rig.count("synchronizer", "tactile_left.sync_dropped") - dropped >= 15
    assert rig.count("synchronizer", "clock_resets") == resets
    assert during >= 10  # progress went on through the fault, from the in-order frames
    stamps = rig.stamps(since)
    assert stamps == sorted(set(stamps))
    rig.accounted()


def test_clock_jumps_forward_and_backward(rig: Rig) -> None:
    rig.fresh_diagnostics()
    base = rig.values("inference")
    sync_resets = rig.count("synchronizer", "clock_resets")

    # All sensors' clock steps 30 s forward (the host clock was stepped): counted, same episode.
    since = len(rig.progress)
    tick_before = rig.progress[-1].tick
    rig.clock_ns += 30 * S
    jumped_at = rig.clock_ns
    assert rig.wait_progress(10, since, after_ns=jumped_at), rig.log("infer")
    rig.fresh_diagnostics()
    after = rig.values("inference")
    assert int(after["clock_jumps_forward"]) == int(base["clock_jumps_forward"]) + 1
    assert after["episode"] == base["episode"] and int(after["clock_resets"]) == int(base["clock_resets"])
    ticks = [m.tick for m in rig.progress[since:]]
    assert ticks[0] == tick_before + 1 or ticks[0] > tick_before  # the episode went on (queue drops allowed)
    assert "stamps jumped forward" in rig.log("infer")

    # All sensors' clock goes 60 s back (a bag played in a loop): a new episode from empty memory.
    since = len(rig.progress)
    newest_before = max(rig.stamps())
    rig.clock_ns -= 60 * S
    looped_at = rig.clock_ns
    assert wait_for(lambda: sum(1 for s in rig.stamps(since) if looped_at < s < newest_before) >= 10, 20.0,
                    spin=rig.spin), rig.log("infer")
    rig.fresh_diagnostics()
    rig.fresh_diagnostics("synchronizer", 1)
    after = rig.values("inference")
    assert int(after["clock_resets"]) == int(base["clock_resets"]) + 1
    assert int(after["episode"]) == int(base["episode"]) + 1 and after["episode_origin"] == "clock_jump"
    assert rig.count("synchronizer", "clock_resets") == sync_resets + 1
    new_timeline = [m for m in rig.progress[since:] if m.header.stamp.sec * S + m.header.stamp.nanosec < newest_before]
    assert new_timeline[0].tick <= 2 and new_timeline[0].memory_size == 0  # ticks restarted with the episode
    assert "stamps jumped backwards: new episode" in rig.log("infer")
    _alive(rig)

    # One left frame stamped 10 s ahead (a glitch), then normal frames: the synchronizer restarts once.
    since = len(rig.progress)
    rig.run(0.2)
    rig.step(left_stamp_ns=rig.clock_ns + 10 * S + PERIOD_NS)
    glitch_at = rig.clock_ns
    assert rig.wait_progress(10, since, after_ns=glitch_at), rig.log("sync")
    rig.fresh_diagnostics("synchronizer", 1)
    rig.fresh_diagnostics()
    assert rig.count("synchronizer", "clock_resets") == sync_resets + 2
    assert rig.values("inference")["episode"] == after["episode"]  # the glitch never reached a set
    _alive(rig)
    rig.accounted()


def test_tactile_driver_restart(rig: Rig) -> None:
    rig.fresh_diagnostics()
    base = rig.values("inference")
    since = len(rig.progress)
    tick_before = rig.progress[-1].tick
    # The left driver process dies, and comes back 1 s later with a new publisher, stamping from the
    # host clock again (so the gap shows in its stamps as much as in its arrival times).
    rig.run(1.0, left="skip")
    rig.drivers.restart(LEFT)
    restarted_at = rig.clock_ns
    rig.run(0.2)
    assert rig.wait_progress(10, since, after_ns=restarted_at), rig.log("infer")
    paused = [s for s in rig.diagnostics["inference"] if s.level == DiagnosticStatus.ERROR]
    assert paused and "stale input, progress paused" in paused[-1].message
    rig.fresh_diagnostics()
    after = rig.values("inference")
    assert rig.diagnostics["inference"][-1].level == DiagnosticStatus.OK
    assert after["episode"] == base["episode"]  # same episode: the robot is still mid-task
    assert after["clock_jumps_forward"] == base["clock_jumps_forward"]  # a pause is not a clock jump
    assert int(after["stale_skipped"]) >= int(base["stale_skipped"])
    resumed = [m for m in rig.progress[since:]
               if m.header.stamp.sec * S + m.header.stamp.nanosec > restarted_at]
    assert resumed[0].tick > tick_before
    assert "all inputs fresh again, progress resumed" in rig.log("infer")
    _alive(rig)
    rig.accounted()


def test_restarted_inference_node_starts_empty_and_says_so(rig: Rig) -> None:
    rig.fresh_diagnostics()
    before = rig.values("inference")
    assert int(before["episode_ticks"]) > 50  # mid-episode
    rig.infer_stack.close()  # SIGINT: the node process ends; the sensors and skillformer-sync go on
    rig.run(1.0)  # whatever the old process published before it ended is delivered now, not later
    last_stamp = rig.stamps()[-1]
    rig.diagnostics["inference"].clear()
    since = len(rig.progress)
    rig.infer_stack = contextlib.ExitStack()
    rig.procs["infer"] = rig.infer_stack.enter_context(
        node_process("skillformer_ros.infer_node", rig.tmp_path / "infer2.log", _infer_params(rig.checkpoint)))
    rig.tmp_path.joinpath("infer.log").write_text(rig.log("infer2"))  # for _alive's message
    assert wait_for(lambda: bool(rig.diagnostics["inference"]), 60.0, spin=rig.spin), rig.log("infer2")
    first = rig.diagnostics["inference"][0]
    values = {kv.key: kv.value for kv in first.values}
    assert values["episode"] == "0" and values["episode_origin"] == "node_start"
    assert values["memory"] == "0/1"
    assert "event memory empty since node start (events before the start are unknown)" in first.message
    assert rig.wait_progress(10, since, after_ns=last_stamp), rig.log("infer2")
    # On a loaded machine the old process's last messages can still be in flight (reliable QoS); they
    # continue its tick count (> episode_ticks above), the new process counts from 0.
    old_ticks = int(before["episode_ticks"])
    new = [m for m in rig.progress[since:] if m.tick < old_ticks]
    assert new, [m.tick for m in rig.progress[since:]]
    # Reliable-volatile QoS delivers nothing published before the test's subscriber matched the new
    # publisher, so the first tick heard may be a few past 0 (CI saw 11); the count itself starts at 0:
    # the node's first diagnostics already count ticks of the new episode only, and the ticks heard are
    # consecutive from there.
    assert int(values["episode_ticks"]) < old_ticks, values
    resumed = new[0]
    assert resumed.tick < old_ticks  # mid-stream, but a new episode from nothing
    assert [m.tick for m in new[:5]] == list(range(resumed.tick, resumed.tick + min(5, len(new))))
    assert "episode 0 began at node start with empty event memory" in rig.log("infer2")
