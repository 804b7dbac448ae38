"""The batched event selection equals the online estimator (oracle and tracker mode: same ticks, skills,
outcomes, progress), and the trainer's selection built on it."""

from __future__ import annotations


import numpy as np
import pytest
import torch

from skillformer_core.recordings.dataset import open_dataset
from skillformer_core.errors import ModelError
from skillformer_core.estimator.memory import memory_schedule
from skillformer_core.model import ModelConfig, build_model
from skillformer_core.estimator.online import OnlineEstimator, run_episode
from skillformer_core.tasks import task_from_dict
from skillformer_core.estimator.batched import encode_episode, select_episode_events
from skillformer_core.training.events import select_events

from training.conftest import random_embeddings, tiny_model_dict, write_tiny_export

SKILLS = [
    {"name": "reach box", "progress_type": "continuous", "next": "inspect box"},
    {"name": "inspect box", "progress_type": "conditional", "on_success": "grasp cube", "on_failure": "withdraw"},
    {"name": "withdraw", "progress_type": "continuous"},
    {"name": "grasp cube", "progress_type": "discrete", "next": "lift cube"},
    {"name": "lift cube", "progress_type": "continuous"},
]


def _task(thresholds: list[float] | None = None, memory_slots: int = 2):
    skills = [dict(s) for s in SKILLS]
    for skill, tau in zip(skills, thresholds or [1.0] * len(skills)):
        skill["event_threshold"] = float(tau)
    return task_from_dict({"name": "toy_search", "memory_slots": memory_slots, "start": "reach box",
                           "skills": skills})


@pytest.fixture(scope="module")
def setup(tmp_path_factory: pytest.TempPathFactory):
    task = _task()
    root = write_tiny_export(tmp_path_factory.mktemp("events"), task, num_train=3, num_ticks=60, seed=5)
    episodes = open_dataset(root, "train")
    torch.manual_seed(0)
    model = build_model(ModelConfig.from_dict(tiny_model_dict(dropout=0.0)))
    embeddings = random_embeddings(task).embeddings
    # Thresholds the model actually crosses in some runs: the 60th percentile of |p| of the active skill
    # with events disabled (tau = 1 is never reached by tanh), per skill.
    estimator = OnlineEstimator(model, task, embeddings, active_source="oracle")
    values: dict[int, list[float]] = {i: [] for i in range(task.num_skills)}
    for episode in episodes:
        run = run_episode(estimator, episode)
        assert run.events == ()
        active = np.asarray(episode.active)
        for t in np.flatnonzero(active >= 0):
            values[int(active[t])].append(abs(float(run.progress[t, active[t]])))
    thresholds = [min(0.999, float(np.quantile(v, 0.6))) if v else 0.5 for v in values.values()]
    return _task(thresholds), episodes, model, embeddings


def test_batched_selection_equals_online_oracle(setup) -> None:
    task, episodes, model, embeddings = setup
    estimator = OnlineEstimator(model, task, embeddings, active_source="oracle")
    total = 0
    for episode in episodes:
        online = run_episode(estimator, episode).events
        batched = select_episode_events(model.eval(), task, episode, embeddings, capacity=task.memory_slots)
        assert [(e.retained_tick, e.skill_index, e.outcome) for e in online] == \
            [(e.tick, e.skill_index, e.outcome) for e in batched]
        np.testing.assert_allclose([e.progress for e in batched], [e.progress for e in online], atol=1e-5)
        total += len(batched)
    # The comparison means something only if events fired, and not at every run.
    runs = sum(int((np.diff(np.asarray(ep.active)) != 0).sum()) + 1 for ep in episodes)
    assert 0 < total < runs


def _retained(events):
    """Online events less those a later revision superseded (the selection lists retained windows)."""
    kept = []
    for event in events:
        if event.trigger == "revision":
            assert kept and kept[-1].skill_index == event.skill_index and kept[-1].outcome == -event.outcome
            kept.pop()
        kept.append(event)
    return kept


@pytest.mark.parametrize("evidence", [None, "successor", "plateau", "entry_guard", "revision", "confirm"])
def test_batched_tracker_selection_equals_online_tracker(setup, evidence) -> None:
    task, episodes, model, embeddings = setup
    if evidence == "successor":  # the tracker may also end a skill on its successors' evidence
        task = task_from_dict({**task.to_dict(), "successor_evidence": 0.02, "successor_ticks": 3})
    elif evidence == "plateau":  # ... or a continuous skill whose progress sits still (never crossing tau)
        data = task.to_dict()
        for skill in data["skills"]:
            if skill["progress_type"] == "continuous":
                skill["event_threshold"] = 1.0
        task = task_from_dict({**data, "plateau_level": 1e-3, "plateau_ticks": 3, "plateau_tolerance": 0.5})
    elif evidence == "entry_guard":  # ... or hold a discrete / conditional event back until it crosses
        data = task.to_dict()
        for skill in data["skills"]:
            if skill["progress_type"] != "continuous":
                skill["event_threshold"] = 0.01  # above it from the first tick of nearly every run
        task = task_from_dict({**data, "entry_guard_ticks": 5})
        plain = task_from_dict(data)
    elif evidence == "revision":  # ... or take the other branch of a conditional skill read the other way
        # A tiny model whose memory enters through a gate (so retained windows do not swamp its output) and
        # whose progress, recentred and scaled to about -0.15..0.15, changes sign within a run; reach box
        # ends at once, inspect box soon after, and nothing after it ends: the tracker stays in the branch
        # it took for the rest of the episode, and the revision rule alone can move it.
        torch.manual_seed(0)
        model = build_model(ModelConfig.from_dict(tiny_model_dict(dropout=0.0, memory_gate=True)))
        with torch.no_grad():
            model.head[2].bias.sub_(0.08)
            model.head[2].weight.mul_(10.0)
            model.head[2].bias.mul_(10.0)
        data = task.to_dict()
        for skill in data["skills"]:
            skill["event_threshold"] = {"reach box": 0.1, "inspect box": 0.05}.get(skill["name"], 1.0)
        task = task_from_dict({**data, "revision_level": 0.01, "revision_ticks": 2})
    elif evidence == "confirm":  # ... or retain a discrete / conditional window at once, move on later
        data = task.to_dict()
        for skill in data["skills"]:
            if skill["progress_type"] != "continuous":
                skill["event_threshold"] = 0.01
        task = task_from_dict({**data, "confirm_level": 0.03, "confirm_ticks": 4})
    estimator = OnlineEstimator(model, task, embeddings, active_source="tracker")
    total, triggers, held = 0, set(), 0
    for episode in episodes:
        published = run_episode(estimator, episode).events
        online = _retained(published)
        batched = select_episode_events(model.eval(), task, episode, embeddings, capacity=task.memory_slots,
                                        active_source="tracker", chunk=7)
        assert [(e.retained_tick, e.skill_index, e.outcome) for e in online] == \
            [(e.tick, e.skill_index, e.outcome) for e in batched]
        if evidence == "confirm":  # announced later than retained: the progress is the confirming tick's
            held += sum(e.tick > e.retained_tick for e in online)
            assert all(e.tick >= e.retained_tick for e in online)
            np.testing.assert_allclose([e.progress for e in batched][-task.memory_slots:],
                                       [m.progress for m in estimator.memory.events], atol=1e-5)
        else:
            np.testing.assert_allclose([e.progress for e in batched], [e.progress for e in online], atol=1e-5)
        # The memory the node ends with holds the windows the selection lists (a revised window replaced).
        assert [(m.tick, m.outcome) for m in estimator.memory.events] == \
            [(e.tick, e.outcome) for e in batched][-task.memory_slots:]
        total += len(batched)
        triggers |= {e.trigger for e in published}
    assert total > 0
    if evidence in ("successor", "plateau", "revision"):
        assert evidence in triggers  # the recovery path was exercised
    if evidence == "confirm":
        assert held > 0  # some events were announced after their window was retained
    if evidence == "entry_guard":  # the guard held at least one event back
        unguarded = OnlineEstimator(model, plain, embeddings, active_source="tracker")
        assert any([e.retained_tick for e in run_episode(unguarded, episode).events] !=
                   [e.retained_tick for e in run_episode(estimator, episode).events] for episode in episodes)
    with pytest.raises(ModelError, match="active_source"):
        select_episode_events(model.eval(), task, episodes[0], embeddings, capacity=1, active_source="planner")


def test_select_events_restores_training_mode_and_schedule(setup) -> None:
    task, episodes, model, embeddings = setup
    model.train()
    events = select_events(model, task, episodes, embeddings, capacity=2)
    assert model.training
    assert len(events) == len(episodes)
    tokens = encode_episode(model.eval(), episodes[0])
    assert tokens.rgb.shape == tokens.tactile_left.shape == (episodes[0].num_ticks, 16)
    ticks = [e.tick for e in events[0]]
    schedule = memory_schedule(ticks, episodes[0].num_ticks, 2)
    for t in range(episodes[0].num_ticks):
        usable = [x for x in ticks if x < t][-2:]  # stored at x, usable from x + 1, LastK
        assert list(schedule[t][: len(usable)]) == usable
        assert (schedule[t][len(usable):] == -1).all()


def test_annotated_events_apply_the_rule_to_the_targets() -> None:
    from types import SimpleNamespace

    from skillformer_core.tasks import builtin_task
    from skillformer_core.training.events import annotated_events

    task = builtin_task("blind_cube_search")
    reach, inspect, withdraw = (task.index(n) for n in ("reach box 1", "inspect box 1", "withdraw box 1"))
    active = np.array([reach] * 20 + [inspect] * 10 + [withdraw] * 10 + [-1] * 2)
    targets = np.zeros((42, task.num_skills))
    targets[:20, reach] = np.arange(20) / 19  # crosses 0.95 at tick 19 (18/19 = 0.947 does not)
    targets[20:, reach] = 1
    targets[25:30, inspect] = [-0.2, -0.4, -0.6, -0.8, -1.0]  # a failed inspection: |p| >= 0.25 at tick 26
    targets[30:, inspect] = -1
    targets[30:40, withdraw] = np.arange(10) / 20  # never reaches 0.95: no event
    events = annotated_events(task, SimpleNamespace(active=active, targets=targets))
    assert [(e.tick, e.skill_index, e.outcome) for e in events] == [(19, reach, 1), (26, inspect, -1)]
    assert events[1].progress == pytest.approx(-0.4)


def test_stage2_events_config_is_validated(tmp_path) -> None:
    from skillformer_core.errors import ConfigError
    from skillformer_core.training.config import train_config_from_dict

    from training.conftest import tiny_train_dict

    with pytest.raises(ConfigError, match="stage2_events must be one of selected, tracker, mixed, annotated"):
        train_config_from_dict(tiny_train_dict(tmp_path, tmp_path / "x", stage2_events="oracle"))


@pytest.mark.parametrize("source", ["oracle", "tracker"])
def test_batched_selection_equals_online_with_event_tags(setup, source) -> None:
    """A model whose memory slots carry event tags: the selection tags each retained window as the
    online estimator does (the same events and progress), and the tags change what the memory says."""
    task, episodes, plain, embeddings = setup
    torch.manual_seed(0)
    model = build_model(ModelConfig.from_dict(tiny_model_dict(dropout=0.0, memory_event_tags=True)))
    model.load_state_dict(plain.state_dict(), strict=False)  # the same model, plus its tags
    with torch.no_grad():
        model.event_skill.weight.normal_(std=1.0)
        model.event_outcome.normal_(std=1.0)
    tagged = OnlineEstimator(model, task, embeddings, active_source=source)
    untagged = OnlineEstimator(plain, task, embeddings, active_source=source)
    changed, total = 0, 0
    for episode in episodes:
        run = run_episode(tagged, episode)
        online = _retained(run.events)
        batched = select_episode_events(model.eval(), task, episode, embeddings, capacity=task.memory_slots,
                                        active_source=source)
        assert [(e.retained_tick, e.skill_index, e.outcome) for e in online] == \
            [(e.tick, e.skill_index, e.outcome) for e in batched]
        np.testing.assert_allclose([e.progress for e in batched], [e.progress for e in online], atol=1e-5)
        total += len(batched)
        changed += int(np.abs(run.progress - run_episode(untagged, episode).progress).max() > 1e-3)
    assert total > 0 and changed > 0
