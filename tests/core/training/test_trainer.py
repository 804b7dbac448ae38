"""The SkillFormer trainer: learning, stages, determinism, bit-identical resume, atomic checkpoints."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest
import torch

from skillformer_core.errors import CheckpointError, ConfigError, DatasetError, TrainingError
from skillformer_core.estimator.memory import memory_capacity_for
from skillformer_core.model.checkpoint import load_checkpoint
from skillformer_core.recordings.dataset import open_dataset
from skillformer_core.training import base_trainer
from skillformer_core.training.config import train_config_from_dict
from skillformer_core.training.optimization import build_param_groups, lr_factor
from skillformer_core.training.trainer import SkillFormerTrainer

from .conftest import eager_events_task, tiny_model_dict, tiny_train_dict


def _trainer(lamp_export: Path, out: Path, embeddings, **changes) -> SkillFormerTrainer:
    config = train_config_from_dict(tiny_train_dict(lamp_export, out, **changes))
    return SkillFormerTrainer(config, skill_embeddings=embeddings, log=lambda _m: None)


def _weights(model: torch.nn.Module) -> dict[str, torch.Tensor]:
    return {k: v.detach().clone() for k, v in model.state_dict().items()}


def _assert_identical(a: dict[str, torch.Tensor], b: dict[str, torch.Tensor]) -> None:
    assert a.keys() == b.keys()
    different = [k for k in a if not torch.equal(a[k], b[k])]
    assert not different, f"tensors differ: {different[:5]}"


def test_loss_decreases_on_learnable_data(lamp_export: Path, lamp_embeddings, tmp_path: Path) -> None:
    trainer = _trainer(lamp_export, tmp_path / "run", lamp_embeddings, stage1_epochs=20, stage2_epochs=0,
                       samples_per_epoch=64, log_every=1, model=tiny_model_dict(dropout=0.0))
    result = trainer.fit()
    losses = [json.loads(line)["loss"] for line in (tmp_path / "run" / "train_log.jsonl").read_text().splitlines()
              if "loss" in json.loads(line)]
    assert result.finished and result.global_step == 160 == len(losses)
    # Predicting the mean target gives ~0.16 here; the model must do clearly better than that.
    assert np.mean(losses[-20:]) < 0.7 * np.mean(losses[:20])


def test_stage_one_memory_is_zero_slots_then_selected_windows(lamp_export: Path, lamp_embeddings,
                                                              tmp_path: Path, monkeypatch) -> None:
    # Tiny thresholds make the event rule fire, so stage 2 has windows to remember.
    trainer = _trainer(lamp_export, tmp_path / "run", lamp_embeddings, task=str(eager_events_task(tmp_path)))
    assert trainer.capacity == 1  # lamp: K = 1 (the model has 3 slots)
    seen: list[tuple[int, torch.Tensor]] = []
    original = trainer.model.fuse

    def spy(current, memory, skill_embedding, *args, **kwargs):
        assert memory is not None, "a memory model must get zero memory tokens, not None"
        seen.append((trainer.epoch, memory.rgb.detach().clone()))
        return original(current, memory, skill_embedding, *args, **kwargs)

    monkeypatch.setattr(trainer.model, "fuse", spy)
    trainer.fit()
    stage1 = [m for epoch, m in seen if epoch < 1]
    stage2 = [m for epoch, m in seen if epoch >= 1]
    assert stage1 and stage2
    assert all(m.shape[1:3] == (1, 2) and not m.any() for m in stage1)  # (B, K=1, H_rgb=2, d), all zero
    assert any(m.abs().sum() > 0 for m in stage2)
    assert trainer.events is not None and sum(map(len, trainer.events)) > 0
    events = json.loads((tmp_path / "run" / "events.json").read_text())
    assert events["epoch"] == 2 and set(events["episodes"]) == {ep.episode for ep in trainer.episodes}


def test_no_memory_models_get_none(lamp_export: Path, lamp_embeddings, tmp_path: Path, monkeypatch) -> None:
    for name, model in (("no_events", tiny_model_dict(use_memory=False)),
                        ("film", tiny_model_dict(fusion="film")),
                        ("vision_only", tiny_model_dict(use_tactile=False))):
        trainer = _trainer(lamp_export, tmp_path / name, lamp_embeddings, model=model, stage2_epochs=1)
        seen = []
        original = trainer.model.fuse
        monkeypatch.setattr(trainer.model, "fuse", lambda c, m, s, *a, **k: (seen.append((c, m)), original(c, m, s))[1])
        result = trainer.fit()
        assert result.finished and np.isfinite(result.last_loss)
        current, memory = seen[-1]
        if name == "vision_only":
            assert current.tactile_left is None and memory is not None and memory.tactile_left is None
        else:
            assert memory is None and trainer.capacity == 0 and trainer.events is None


def test_same_seed_same_weights_other_seed_differs(lamp_export: Path, lamp_embeddings, tmp_path: Path) -> None:
    a = _trainer(lamp_export, tmp_path / "a", lamp_embeddings)
    a.fit()
    b = _trainer(lamp_export, tmp_path / "b", lamp_embeddings)
    b.fit()
    _assert_identical(_weights(a.model), _weights(b.model))
    c = _trainer(lamp_export, tmp_path / "c", lamp_embeddings, seed=4)
    c.fit()
    assert not torch.equal(_weights(a.model)["head.2.weight"], _weights(c.model)["head.2.weight"])


@pytest.mark.parametrize("stop_at", [2, 3, 5])  # mid stage 1, at the stage boundary, mid stage 2
def test_resume_is_bit_identical(lamp_export: Path, lamp_embeddings, tmp_path: Path, stop_at: int) -> None:
    full = _trainer(lamp_export, tmp_path / "full", lamp_embeddings)
    full.fit()
    first = _trainer(lamp_export, tmp_path / "split", lamp_embeddings)
    stopped = first.fit(max_steps=stop_at)
    assert not stopped.finished and stopped.global_step == stop_at and stopped.model_dir is None
    second = _trainer(lamp_export, tmp_path / "split", lamp_embeddings, progress_bar=False, log_every=5)
    resumed = second.fit(resume=True)
    assert resumed.finished and resumed.global_step == full.global_step == 9
    _assert_identical(_weights(full.model), _weights(second.model))
    # The optimizer moments match too (a later continuation would stay identical).
    for group_a, group_b in zip(full.optimizer.param_groups, second.optimizer.param_groups):
        for p, q in zip(group_a["params"], group_b["params"]):
            sa, sb = full.optimizer.state[p], second.optimizer.state[q]
            assert torch.equal(sa["exp_avg"], sb["exp_avg"]) and torch.equal(sa["exp_avg_sq"], sb["exp_avg_sq"])
    # The final model on disk is the trained model, loadable by the model package.
    loaded = load_checkpoint(tmp_path / "split" / "model")
    _assert_identical(_weights(second.model), _weights(loaded.model))
    assert loaded.metadata["memory_capacity"] == 1 and loaded.metadata["global_step"] == 9
    steps = [json.loads(x)["step"] for x in (tmp_path / "split" / "train_log.jsonl").read_text().splitlines()]
    assert steps == sorted(steps)


def test_resume_refuses_a_changed_config(lamp_export: Path, lamp_embeddings, tmp_path: Path) -> None:
    _trainer(lamp_export, tmp_path / "run", lamp_embeddings).fit(max_steps=2)
    with pytest.raises(CheckpointError, match=r"\['lr'\]"):
        _trainer(lamp_export, tmp_path / "run", lamp_embeddings, lr=1e-3).fit(resume=True)
    with pytest.raises(CheckpointError, match="already holds checkpoints"):
        _trainer(lamp_export, tmp_path / "run", lamp_embeddings).fit()
    with pytest.raises(CheckpointError, match="nothing to resume"):
        _trainer(lamp_export, tmp_path / "empty", lamp_embeddings).fit(resume=True)


def test_checkpoint_is_atomic(lamp_export: Path, lamp_embeddings, tmp_path: Path, monkeypatch) -> None:
    trainer = _trainer(lamp_export, tmp_path / "run", lamp_embeddings, checkpoint_every=1, keep_checkpoints=2)
    trainer.fit(max_steps=2)
    checkpoints = tmp_path / "run" / "checkpoints"
    assert (checkpoints / "LATEST").read_text().strip() == "step_00000002"
    assert sorted(p.name for p in checkpoints.iterdir()) == ["LATEST", "step_00000001", "step_00000002"]

    def broken(*_args, **_kwargs):
        raise OSError("disk full")

    monkeypatch.setattr(base_trainer, "save_optimizer_state", broken)
    trainer.global_step = 3
    with pytest.raises(OSError, match="disk full"):
        trainer.save_checkpoint()
    # The failed write left nothing behind and LATEST still names a complete checkpoint.
    assert sorted(p.name for p in checkpoints.iterdir()) == ["LATEST", "step_00000001", "step_00000002"]
    state = json.loads((checkpoints / "step_00000002" / "state.json").read_text())
    assert state["global_step"] == 2 and state["epoch"] == 0 and state["step_in_epoch"] == 2


def test_lr_schedule_and_param_groups(lamp_export: Path, lamp_embeddings, tmp_path: Path) -> None:
    config = train_config_from_dict(tiny_train_dict(lamp_export, tmp_path, schedule="cosine", warmup_steps=4,
                                                    min_lr_ratio=0.1))
    factors = [lr_factor(s, 20, config) for s in range(20)]
    assert factors[:4] == [0.25, 0.5, 0.75, 1.0]
    assert factors[4] == pytest.approx(1.0) and factors[-1] == pytest.approx(0.1)
    assert all(a >= b for a, b in zip(factors[4:], factors[5:]))
    constant = train_config_from_dict(tiny_train_dict(lamp_export, tmp_path))
    assert {lr_factor(s, 20, constant) for s in range(20)} == {1.0}

    trainer = _trainer(lamp_export, tmp_path / "run", lamp_embeddings, lr=1e-3, encoder_lr=1e-5)
    groups = {g["group"]: g for g in trainer.optimizer.param_groups}
    assert set(groups) == {"encoder/decay", "encoder/no_decay", "fusion/decay", "fusion/no_decay"}
    assert groups["encoder/decay"]["lr"] == 1e-5 and groups["fusion/decay"]["lr"] == 1e-3
    assert groups["fusion/no_decay"]["weight_decay"] == 0.0
    names = {id(p): n for n, p in trainer.model.named_parameters()}
    no_decay = {names[id(p)] for p in groups["fusion/no_decay"]["params"]}
    assert {"segment", "state_token", "modality"} <= no_decay
    assert all(names[id(p)].startswith(("rgb_encoder.", "tactile_encoder."))
               for p in groups["encoder/decay"]["params"])
    frozen = torch.nn.Linear(2, 2)
    frozen.requires_grad_(False)
    with pytest.raises(ConfigError, match="no trainable parameters"):
        build_param_groups(frozen, 1e-3, 1e-4, 0.0)


def test_memory_capacity_rule(lamp) -> None:
    from skillformer_core.model import ModelConfig
    from skillformer_core.tasks import builtin_task

    blind = builtin_task("blind_cube_search")
    assert memory_capacity_for(ModelConfig(memory_slots=3), blind) == 3
    assert memory_capacity_for(ModelConfig(memory_slots=1), blind) == 1  # the K=1 ablation
    assert memory_capacity_for(ModelConfig(memory_slots=3), lamp) == 1
    assert memory_capacity_for(ModelConfig(use_memory=False), blind) == 0
    assert memory_capacity_for(ModelConfig(fusion="film"), blind) == 0


def test_memory_grad_trains_through_memory(lamp_export: Path, lamp_embeddings, tmp_path: Path) -> None:
    """With memory_grad the encoders also get gradient through the memory windows: other weights."""
    task = eager_events_task(tmp_path)
    runs = {}
    for flag in (False, True):
        trainer = _trainer(lamp_export, tmp_path / str(flag), lamp_embeddings, memory_grad=flag, task=str(task))
        trainer.fit()
        assert sum(map(len, trainer.events)) > 0
        runs[flag] = _weights(trainer.model)
    encoder_keys = [k for k in runs[False] if k.startswith("rgb_encoder.") and k.endswith("weight")]
    assert any(not torch.equal(runs[False][k], runs[True][k]) for k in encoder_keys)



def test_all_queries_give_the_expected_one_query_loss(lamp_export: Path, lamp_embeddings, tmp_path: Path) -> None:
    """queries_per_tick >= S: the loss is E over the alpha rule's query draw of the paper's one-query loss."""
    trainer = _trainer(lamp_export, tmp_path / "run", lamp_embeddings, queries_per_tick=50,
                       model=tiny_model_dict(dropout=0.0))
    trainer.model.eval()
    samples = trainer.epoch_samples(0).take(slice(0, 8))
    alpha, num_skills = trainer.config.alpha, trainer.task.num_skills
    assert samples.queries.shape == (8, num_skills)
    with torch.no_grad():
        expected_loss = trainer.loss(samples)
        total = 0.0
        for i in range(len(samples)):
            one = samples.take(slice(i, i + 1))
            active = int(trainer.episodes[int(one.episode[0])].active[int(one.tick[0])])
            for k in range(num_skills):
                query = type(one)(one.episode, one.tick, np.array([k]), np.array([k == active]))
                probability = (alpha if k == active else (1 - alpha) / (num_skills - 1)) if active >= 0 \
                    else 1.0 / num_skills
                batch = trainer.batcher.build(query, trainer._schedules)
                predicted = trainer.forward_module(batch, trainer.embedding_table[batch.skill])
                total += probability * float((predicted - batch.target).pow(2).sum())
    assert float(expected_loss) == pytest.approx(total / len(samples), rel=1e-5)


def test_several_queries_learn_and_keep_the_tick_draws(lamp_export: Path, lamp_embeddings, tmp_path: Path) -> None:
    trainer = _trainer(lamp_export, tmp_path / "run", lamp_embeddings, stage1_epochs=20, stage2_epochs=0,
                       samples_per_epoch=64, log_every=1, queries_per_tick=3, model=tiny_model_dict(dropout=0.0))
    single = _trainer(lamp_export, tmp_path / "one", lamp_embeddings, stage1_epochs=20, stage2_epochs=0,
                      samples_per_epoch=64, model=tiny_model_dict(dropout=0.0))
    several, one = trainer.epoch_samples(3), single.epoch_samples(3)
    np.testing.assert_array_equal(several.tick, one.tick)  # the queries come from a stream of their own
    assert several.queries.shape == (64, 3) and one.queries is None
    trainer.fit()
    losses = [json.loads(line)["loss"] for line in (tmp_path / "run" / "train_log.jsonl").read_text().splitlines()
              if "loss" in json.loads(line)]
    assert np.mean(losses[-20:]) < 0.7 * np.mean(losses[:20])
    with pytest.raises(ConfigError, match="queries_per_tick must be an integer >= 1"):
        train_config_from_dict(tiny_train_dict(lamp_export, tmp_path / "x", queries_per_tick=0))


def test_precision_auto_picks_bf16_only_where_it_is_native(monkeypatch) -> None:
    from skillformer_core.training.optimization import resolve_precision

    cpu = torch.device("cpu")
    assert resolve_precision("fp32", cpu) == "fp32" and resolve_precision("bf16", cpu) == "bf16"
    monkeypatch.setattr(torch.ops.mkldnn, "_is_mkldnn_bf16_supported", lambda: True)
    assert resolve_precision("auto", cpu) == "bf16"
    monkeypatch.setattr(torch.ops.mkldnn, "_is_mkldnn_bf16_supported", lambda: False)
    assert resolve_precision("auto", cpu) == "fp32"


def test_stage2_events_annotated_fill_memory_from_the_targets(lamp_export: Path, lamp_embeddings,
                                                              tmp_path: Path) -> None:
    from skillformer_core.training.events import annotated_events

    trainer = _trainer(lamp_export, tmp_path / "run", lamp_embeddings, stage2_events="annotated")
    trainer.on_epoch_start(trainer.config.stage1_epochs)
    expected = [annotated_events(trainer.task, ep) for ep in trainer.episodes]
    assert trainer.events == expected and sum(map(len, expected)) > 0
    first = expected[0][0].tick
    assert trainer._schedules[0][first, 0] == -1 and trainer._schedules[0][first + 1, 0] == first  # usable from t+1


def test_selection_thresholds_move_the_selected_events_not_the_task(lamp_export: Path, lamp_embeddings,
                                                                     tmp_path: Path) -> None:
    """A stricter training-time threshold for the discrete "twist bulb" retains its window later on the
    ramp to 1; the other skills' events, and the task the checkpoint stores, are unchanged."""
    paper = _trainer(lamp_export, tmp_path / "p", lamp_embeddings, stage2_events="annotated")
    strict = _trainer(lamp_export, tmp_path / "s", lamp_embeddings, stage2_events="annotated",
                      selection_thresholds={"twist bulb": 0.9})
    assert strict.task == paper.task and strict.selection_task.thresholds()[-1] == 0.9
    twist = paper.task.index("twist bulb")
    later = 0
    for a, b in zip(paper.select_events(), strict.select_events()):
        assert [(e.tick, e.skill_index) for e in a if e.skill_index != twist] == \
            [(e.tick, e.skill_index) for e in b if e.skill_index != twist]
        ticks_a = [e.tick for e in a if e.skill_index == twist]
        ticks_b = [e.tick for e in b if e.skill_index == twist]
        assert len(ticks_a) == len(ticks_b) and all(tb >= ta for ta, tb in zip(ticks_a, ticks_b))
        later += sum(tb > ta for ta, tb in zip(ticks_a, ticks_b))
    assert later > 0


def test_terminal_weight_draws_the_terminal_ticks_more_often(lamp_export: Path, lamp_embeddings,
                                                             tmp_path: Path) -> None:
    from skillformer_core.tasks import ProgressType

    def terminal_fraction(trainer: SkillFormerTrainer) -> float:
        samples = trainer.epoch_samples(0)
        discrete = {i for i, s in enumerate(trainer.task.skills) if s.progress_type is not ProgressType.CONTINUOUS}
        hits = [int(a) in discrete and trainer.episodes[e].targets[t, int(a)] != 0
                for e, t in zip(samples.episode, samples.tick)
                for a in [trainer.episodes[e].active[t]]]
        return float(np.mean(hits))

    uniform = _trainer(lamp_export, tmp_path / "u", lamp_embeddings, samples_per_epoch=4096)
    boosted = _trainer(lamp_export, tmp_path / "b", lamp_embeddings, samples_per_epoch=4096, terminal_weight=20)
    base, boost = terminal_fraction(uniform), terminal_fraction(boosted)
    # p' = 20 p / (1 - p + 20 p) for the fraction p of terminal ticks among all ticks.
    assert 0.0 < base < 0.5  # short test episodes: the ramps are a large share
    assert boost == pytest.approx(20 * base / (1 - base + 20 * base), rel=0.25)
    with pytest.raises(ConfigError, match="terminal_weight must be a number in"):
        train_config_from_dict(tiny_train_dict(lamp_export, tmp_path / "x", terminal_weight=0))


def test_continuous_terminal_weight_draws_the_ticks_past_the_threshold_more_often(lamp_export: Path, lamp_embeddings,
                                                                                   tmp_path: Path) -> None:
    from skillformer_core.tasks import ProgressType

    def past_threshold(trainer: SkillFormerTrainer) -> float:
        samples = trainer.epoch_samples(0)
        continuous = {i for i, s in enumerate(trainer.task.skills) if s.progress_type is ProgressType.CONTINUOUS}
        levels = trainer.task.thresholds()
        hits = [int(a) in continuous and trainer.episodes[e].targets[t, int(a)] >= levels[int(a)]
                for e, t in zip(samples.episode, samples.tick)
                for a in [trainer.episodes[e].active[t]]]
        return float(np.mean(hits))

    uniform = _trainer(lamp_export, tmp_path / "u", lamp_embeddings, samples_per_epoch=4096)
    boosted = _trainer(lamp_export, tmp_path / "b", lamp_embeddings, samples_per_epoch=4096,
                       continuous_terminal_weight=20)
    base, boost = past_threshold(uniform), past_threshold(boosted)
    assert 0.0 < base < 0.2
    assert boost == pytest.approx(20 * base / (1 - base + 20 * base), rel=0.25)
    with pytest.raises(ConfigError, match="continuous_terminal_weight must be a number in"):
        train_config_from_dict(tiny_train_dict(lamp_export, tmp_path / "x", continuous_terminal_weight=0))


def test_post_terminal_weight_draws_the_ticks_after_a_discrete_end_more_often(lamp_export: Path, lamp_embeddings,
                                                                               tmp_path: Path) -> None:
    from skillformer_core.tasks import ProgressType

    def post_fraction(trainer: SkillFormerTrainer, ticks: int) -> float:
        samples = trainer.epoch_samples(0)
        discrete = [i for i, s in enumerate(trainer.task.skills) if s.progress_type is not ProgressType.CONTINUOUS]
        marked = []
        for ep in trainer.episodes:
            active = np.asarray(ep.active)
            after = np.zeros(len(active), dtype=bool)
            for end in np.nonzero(np.isin(active[:-1], discrete) & (active[1:] != active[:-1]))[0]:
                after[end + 1:end + 1 + ticks] = True
            marked.append(after)
        return float(np.mean([marked[e][t] for e, t in zip(samples.episode, samples.tick)]))

    uniform = _trainer(lamp_export, tmp_path / "u", lamp_embeddings, samples_per_epoch=4096)
    boosted = _trainer(lamp_export, tmp_path / "b", lamp_embeddings, samples_per_epoch=4096,
                       post_terminal_weight=8, post_terminal_ticks=6)
    base, boost = post_fraction(uniform, 6), post_fraction(boosted, 6)
    assert 0.0 < base < 0.3
    assert boost == pytest.approx(8 * base / (1 - base + 8 * base), rel=0.25)
    # The weight is off by default: the uniform trainer drew no tick more often than another.
    assert uniform.config.post_terminal_weight == 1.0 and uniform.config.post_terminal_ticks == 25
    with pytest.raises(ConfigError, match="post_terminal_weight must be a number in"):
        train_config_from_dict(tiny_train_dict(lamp_export, tmp_path / "x", post_terminal_weight=0))
    with pytest.raises(ConfigError, match="post_terminal_ticks must be an integer >= 1"):
        train_config_from_dict(tiny_train_dict(lamp_export, tmp_path / "x", post_terminal_ticks=0))


def test_hard_negatives_are_the_zero_target_ticks_the_model_already_predicts_and_are_drawn_more_often(
        lamp_export: Path, lamp_embeddings, tmp_path: Path) -> None:
    from skillformer_core.tasks import ProgressType
    from skillformer_core.training.sampler import TickSamples

    level = 0.02  # below the tiny model's outputs on most of the test set's few candidates
    trainer = _trainer(lamp_export, tmp_path / "run", lamp_embeddings, samples_per_epoch=4096,
                       hard_negative_weight=8, hard_negative_level=level)
    # Stage 2 is epochs 1-2, refreshed every epoch: not at its start, from one refresh into it.
    assert [trainer.hard_negatives_due(e) for e in range(3)] == [False, False, True]
    trainer.on_epoch_start(1)
    assert trainer.hard_negatives is None
    uniform_samples = trainer.epoch_samples(2)
    trainer.on_epoch_start(2)  # events, then hard negatives with those memories
    assert trainer.hard_negatives_epoch == 2 and trainer.hard_negatives is not None
    terminal = {i for i, s in enumerate(trainer.task.skills) if s.progress_type is not ProgressType.CONTINUOUS}
    trainer.model.eval()
    found = checked = 0
    values: list[float] = []
    with torch.no_grad():
        for e, (ep, hard) in enumerate(zip(trainer.episodes, trainer.hard_negatives)):
            active, targets = np.asarray(ep.active), np.asarray(ep.targets)
            candidates = [t for t in range(ep.num_ticks) if active[t] in terminal and targets[t, active[t]] == 0]
            for t in candidates:  # one tick at a time, not in the search's chunks
                batch = trainer.batcher.build(TickSamples(np.array([e]), np.array([t]), np.array([active[t]]),
                                                          np.array([True])), trainer._schedules)
                value = float(trainer.forward_module(batch, trainer.embedding_table[batch.skill])[0])
                assert (t in set(hard.tolist())) == (abs(value) >= level), (e, t, value)
                values.append(abs(value))
                checked += 1
            assert set(hard.tolist()) <= set(candidates)
            found += hard.size
    trainer.model.train()
    assert checked >= 10 and found > 0
    # A level between the candidates' values splits them the same way.
    middle = float(np.median(values))
    trainer.config = dataclasses.replace(trainer.config, hard_negative_level=middle)
    split = trainer.find_hard_negatives()
    assert sum(x.size for x in split) == sum(v >= middle for v in values)

    def hard_fraction(samples) -> float:
        marked = [set(h.tolist()) for h in trainer.hard_negatives]
        return float(np.mean([t in marked[e] for e, t in zip(samples.episode, samples.tick)]))

    base, boost = hard_fraction(uniform_samples), hard_fraction(trainer.epoch_samples(2))
    assert 0.0 < base < 0.5
    assert boost == pytest.approx(8 * base / (1 - base + 8 * base), rel=0.25)
    with pytest.raises(ConfigError, match="hard_negative_level must be a number in"):
        train_config_from_dict(tiny_train_dict(lamp_export, tmp_path / "x", hard_negative_level=0))
    with pytest.raises(ConfigError, match="hard_negative_weight must be a number in"):
        train_config_from_dict(tiny_train_dict(lamp_export, tmp_path / "x", hard_negative_weight=-1))


@pytest.mark.parametrize("memory", [True, False])
def test_resume_with_hard_negatives_is_bit_identical(lamp_export: Path, lamp_embeddings, tmp_path: Path,
                                                     memory: bool) -> None:
    changes = dict(hard_negative_weight=5, hard_negative_level=0.02)
    if not memory:
        changes["model"] = tiny_model_dict(use_memory=False)
    full = _trainer(lamp_export, tmp_path / "full", lamp_embeddings, **changes)
    full.fit()
    first = _trainer(lamp_export, tmp_path / "split", lamp_embeddings, **changes)
    first.fit(max_steps=7)  # mid epoch 2, after the search: the checkpoint holds the hard negatives
    second = _trainer(lamp_export, tmp_path / "split", lamp_embeddings, **changes)
    second.fit(resume=True)
    assert second.hard_negatives_epoch == full.hard_negatives_epoch == 2
    assert all(np.array_equal(a, b) for a, b in zip(full.hard_negatives, second.hard_negatives))
    _assert_identical(_weights(full.model), _weights(second.model))


def test_evaluation_during_training_is_logged_every_n_epochs(lamp_export: Path, lamp_embeddings,
                                                             tmp_path: Path) -> None:
    # 3 epochs, every 2: after epoch 1 and after the last one (epoch 2), on the one held-out episode.
    trainer = _trainer(lamp_export, tmp_path / "run", lamp_embeddings, stage1_epochs=1, stage2_epochs=2,
                       eval={"every_epochs": 2, "split": "test", "max_episodes": 0})
    trainer.fit()
    records = [json.loads(line) for line in (tmp_path / "run" / "train_log.jsonl").read_text().splitlines()]
    evals = [r for r in records if "eval_episodes" in r]
    assert [r["epoch"] for r in evals] == [1, 2]
    for record in evals:
        assert record["eval_episodes"] == 1 and record["eval_seconds"] > 0
        assert 0.0 < record["eval_mse"] <= 4.0 and 0.0 < record["eval_mae"] <= 2.0
    assert trainer.model.training  # evaluation hands the model back in training mode
    # The evaluation is the deployed one: the same figure from skillformer_core.evaluation.run directly.
    from skillformer_core.recordings.dataset import open_dataset
    from skillformer_core.evaluation.run import evaluate

    report = evaluate(trainer.model, open_dataset(lamp_export, "test"), trainer.task,
                      skill_embeddings=trainer.embedding_table, memory_capacity=trainer.capacity)
    assert evals[-1]["eval_mse"] == pytest.approx(report.aggregate.overall["mse"].mean, rel=1e-5)
    trainer.model.train()


def test_no_evaluation_without_every_epochs(lamp_export: Path, lamp_embeddings, tmp_path: Path) -> None:
    trainer = _trainer(lamp_export, tmp_path / "run", lamp_embeddings)
    trainer.fit()
    assert not any("eval_episodes" in line for line in (tmp_path / "run" / "train_log.jsonl").read_text().splitlines())


def _encoder_weights(model: torch.nn.Module) -> dict[str, torch.Tensor]:
    return {k: v for k, v in _weights(model).items() if k.startswith(("rgb_encoder.", "tactile_encoder."))}


def test_encoder_epochs_freeze_the_encoders_then_train_from_cached_features(lamp_export: Path, lamp_embeddings,
                                                                           tmp_path: Path, monkeypatch) -> None:
    # 3 epochs of 3 steps; encoders train in epoch 0 only. Record the encoders after each epoch.
    trainer = _trainer(lamp_export, tmp_path / "run", lamp_embeddings, encoder_epochs=1,
                       model=tiny_model_dict(dropout=0.0))
    snapshots: list[dict[str, torch.Tensor]] = []
    fused: list[dict[str, torch.Tensor]] = []
    original = trainer.on_epoch_end

    def record(epoch: int):
        snapshots.append(_encoder_weights(trainer.model))
        fused.append({k: v for k, v in _weights(trainer.model).items() if k.startswith("transformer.")})
        return original(epoch)

    monkeypatch.setattr(trainer, "on_epoch_end", record)
    initial = _encoder_weights(trainer.model)
    trainer.fit()
    assert trainer.encoders_frozen and set(trainer.frozen) == {"rgb", "tactile"}
    assert any(not torch.equal(initial[k], snapshots[0][k]) for k in initial)  # epoch 0 trained them
    _assert_identical(snapshots[0], snapshots[1])  # then they stay fixed
    _assert_identical(snapshots[0], snapshots[2])
    assert any(not torch.equal(fused[0][k], fused[2][k]) for k in fused[0])  # while the fusion keeps learning
    # The cached features are the trained encoders' output on the frames (what inference computes).
    from skillformer_core.model.inputs import frames_to_tensor
    from skillformer_core.model.inputs import prepare_frames

    episode = trainer.episodes[0]
    size = tuple(trainer.model.config.rgb_encoder.image_size)
    with torch.no_grad():
        direct = trainer.model.rgb_encoder.eval()(frames_to_tensor(prepare_frames(np.asarray(episode.rgb[:5]), size),
                                                                   torch.device("cpu")))
    torch.testing.assert_close(trainer.frozen["rgb"].episode(0, "rgb")[:5], direct, rtol=1e-5, atol=1e-5)


def test_resume_across_the_encoder_freeze_is_bit_identical(lamp_export: Path, lamp_embeddings, tmp_path: Path) -> None:
    full = _trainer(lamp_export, tmp_path / "full", lamp_embeddings, encoder_epochs=1)
    full.fit()
    first = _trainer(lamp_export, tmp_path / "split", lamp_embeddings, encoder_epochs=1)
    first.fit(max_steps=5)  # mid epoch 1, after the switch
    second = _trainer(lamp_export, tmp_path / "split", lamp_embeddings, encoder_epochs=1)
    second.fit(resume=True)
    _assert_identical(_weights(full.model), _weights(second.model))


def test_encoder_epochs_must_leave_epochs_to_train(lamp_export: Path, tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="encoder_epochs=3 must be below the 3 epochs"):
        train_config_from_dict(tiny_train_dict(lamp_export, tmp_path / "x", encoder_epochs=3))


def test_init_from_copies_a_checkpoint_and_trains_on_its_frozen_encoders(lamp_export: Path, lamp_embeddings,
                                                                         tmp_path: Path) -> None:
    first = _trainer(lamp_export, tmp_path / "a", lamp_embeddings)
    first.fit()
    frozen = tiny_model_dict()
    frozen["rgb_encoder"] = {**frozen["rgb_encoder"], "freeze": True}
    frozen["tactile_encoder"] = {**frozen["tactile_encoder"], "freeze": True}
    second = _trainer(lamp_export, tmp_path / "b", lamp_embeddings, init_from=str(tmp_path / "a" / "model"),
                      model=frozen, seed=11)
    # Before training: every tensor is the first run's (the seed would have drawn others).
    _assert_identical(_weights(first.model), _weights(second.model))
    assert set(second.frozen) == {"rgb", "tactile"}  # served from cached features of those encoders
    second.fit()
    _assert_identical(_encoder_weights(first.model), _encoder_weights(second.model))
    assert not torch.equal(_weights(first.model)["head.2.weight"], _weights(second.model)["head.2.weight"])
    meta = load_checkpoint(tmp_path / "b" / "model").metadata["init_from"]
    assert meta["path"] == str(tmp_path / "a" / "model") and meta["fresh"] == [] and len(meta["weights_sha256"]) == 64


def test_init_from_names_what_does_not_fit(lamp_export: Path, lamp_embeddings, tmp_path: Path) -> None:
    _trainer(lamp_export, tmp_path / "a", lamp_embeddings).fit()
    messages: list[str] = []
    config = train_config_from_dict(tiny_train_dict(lamp_export, tmp_path / "b", init_from=str(tmp_path / "a" / "model"),
                                                    model=tiny_model_dict(n_layers=2)))
    SkillFormerTrainer(config, skill_embeddings=lamp_embeddings, log=messages.append)
    assert any("keep the weights the model was built with (fresh, or shipped init_weights: transformer.layers.1." in m for m in messages)
    with pytest.raises(CheckpointError, match="not a checkpoint"):
        _trainer(lamp_export, tmp_path / "c", lamp_embeddings, init_from=str(tmp_path / "missing"))


def test_a_non_finite_loss_stops_training_with_a_training_error(lamp_export: Path, lamp_embeddings,
                                                                tmp_path: Path, monkeypatch) -> None:
    trainer = _trainer(lamp_export, tmp_path / "run", lamp_embeddings, stage1_epochs=1, stage2_epochs=0,
                       samples_per_epoch=64)
    original = trainer.model.head.forward

    def poisoned(x):  # the head's output is NaN from the first step on
        return original(x) * float("nan")

    monkeypatch.setattr(trainer.model.head, "forward", poisoned)
    with pytest.raises(TrainingError, match=r"step 0: the loss is nan \(not finite\)") as info:
        trainer.fit()
    assert not isinstance(info.value, ConfigError)
    assert not (tmp_path / "run" / "model").exists()  # nothing is shipped from a diverged run


def test_conditional_targets_ramp_trains_on_a_ramp_and_leaves_the_rest(tmp_path: Path) -> None:
    from skillformer_core.tasks import ProgressType, resolve_task
    from skillformer_core.training.train_data import training_targets

    from .conftest import random_embeddings, write_tiny_export

    task = resolve_task("blind_cube_search")
    root = write_tiny_export(tmp_path / "export", task, num_train=2, num_ticks=60)
    exported = {ep.episode: ep.targets.copy() for ep in open_dataset(root, "train")}
    trainer = SkillFormerTrainer(train_config_from_dict(tiny_train_dict(
        root, tmp_path / "run", task="blind_cube_search", conditional_targets="ramp")),
        skill_embeddings=random_embeddings(task), log=lambda _m: None)
    conditional = [i for i, s in enumerate(task.skills) if s.progress_type is ProgressType.CONDITIONAL]
    checked = 0
    for ep in trainer.episodes:
        old, new = exported[ep.episode], ep.targets
        others = [k for k in range(task.num_skills) if k not in conditional]
        assert np.array_equal(old[:, others], new[:, others])  # only conditional skills change
        for k in conditional:
            rows = np.flatnonzero(ep.active == k)
            if rows.size < 5:
                continue
            # terminal: the outcome on the last tick only; ramp: outcome * (1..5)/5 over the last five.
            assert np.array_equal(old[rows[:-1], k], np.zeros(rows.size - 1, dtype=np.float32))
            np.testing.assert_allclose(new[rows[-5:], k], old[rows[-1], k] * np.arange(1, 6) / 5, rtol=1e-6)
            assert old[rows[-1], k] == new[rows[-1], k] != 0
            checked += 1
    assert checked >= 1
    # Evaluation keeps scoring the exported targets.
    assert all(np.array_equal(ep.targets, exported[ep.episode]) for ep in open_dataset(root, "train"))
    # An export whose stored targets its annotation no longer gives is refused, naming the episode.
    ep = trainer.episodes[0]
    ep.targets = exported[ep.episode] + 0.5
    with pytest.raises(DatasetError, match=rf"{ep.episode}: the stored targets differ"):
        training_targets(ep, task, "ramp")
    with pytest.raises(ConfigError, match="conditional_targets must be one of exported, terminal, ramp"):
        train_config_from_dict(tiny_train_dict(root, tmp_path / "x", conditional_targets="soft"))


def test_ramp_frames_shortens_the_training_ramp_and_leaves_the_rest(tmp_path: Path) -> None:
    from skillformer_core.tasks import ProgressType, resolve_task
    from skillformer_core.training.train_data import training_targets

    from .conftest import random_embeddings, write_tiny_export

    task = resolve_task("blind_cube_search")
    root = write_tiny_export(tmp_path / "export", task, num_train=2, num_ticks=60)
    exported = {ep.episode: ep.targets.copy() for ep in open_dataset(root, "train")}
    trainer = SkillFormerTrainer(train_config_from_dict(tiny_train_dict(
        root, tmp_path / "run", task="blind_cube_search", conditional_targets="ramp", ramp_frames=2)),
        skill_embeddings=random_embeddings(task), log=lambda _m: None)
    conditional = [i for i, s in enumerate(task.skills) if s.progress_type is ProgressType.CONDITIONAL]
    others = [k for k in range(task.num_skills) if k not in conditional]
    checked = 0
    for ep in trainer.episodes:
        old, new = exported[ep.episode], ep.targets
        assert np.array_equal(old[:, others], new[:, others])
        for k in conditional:
            rows = np.flatnonzero(ep.active == k)
            if rows.size < 3:
                continue
            outcome = old[rows[-1], k]
            # 0 until the last two ticks, then outcome / 2, outcome; held at the outcome after the end.
            assert np.array_equal(new[rows[:-2], k], np.zeros(rows.size - 2, dtype=np.float32))
            np.testing.assert_allclose(new[rows[-2:], k], [outcome / 2, outcome], rtol=1e-6)
            assert np.all(new[rows[-1] + 1:, k] == outcome) and outcome != 0
            checked += 1
    assert checked >= 1
    # With the export's three-valued targets kept, a ramp length of its own changes nothing here.
    ep = open_dataset(root, "train")[0]
    assert np.array_equal(training_targets(ep, task, "exported", 2), exported[ep.episode])
    with pytest.raises(ConfigError, match=r"ramp_frames must be an integer >= 1, got 0"):
        train_config_from_dict(tiny_train_dict(root, tmp_path / "x", ramp_frames=0))
    with pytest.raises(ConfigError, match=r"ramp_frames must be an integer >= 1 or None, got 0"):
        training_targets(ep, task, "ramp", 0)


def test_ramp_frames_shortens_a_discrete_skills_exported_ramp(lamp_export: Path, lamp_embeddings,
                                                              tmp_path: Path) -> None:
    from skillformer_core.tasks import ProgressType

    exported = {ep.episode: ep.targets.copy() for ep in open_dataset(lamp_export, "train")}
    trainer = SkillFormerTrainer(train_config_from_dict(tiny_train_dict(
        lamp_export, tmp_path / "run", ramp_frames=2)), skill_embeddings=lamp_embeddings, log=lambda _m: None)
    discrete = [i for i, s in enumerate(trainer.task.skills) if s.progress_type is ProgressType.DISCRETE]
    assert discrete
    checked = 0
    for ep in trainer.episodes:
        for k in discrete:
            rows = np.flatnonzero(ep.active == k)
            if rows.size < 6:
                continue
            old, new = exported[ep.episode][rows, k], ep.targets[rows, k]
            assert old[-5] > 0 and np.count_nonzero(old) == 5  # the export's five-tick ramp
            np.testing.assert_allclose(new[-2:], [0.5, 1.0], rtol=1e-6)
            assert np.count_nonzero(new) == 2
            checked += 1
    assert checked >= 1


def test_event_dropout_leaves_some_selected_events_out_of_memory(lamp_export: Path, lamp_embeddings,
                                                                  tmp_path: Path) -> None:
    from skillformer_core.estimator.memory import memory_schedule

    task = str(eager_events_task(tmp_path))
    full = _trainer(lamp_export, tmp_path / "a", lamp_embeddings, task=task)
    dropped = _trainer(lamp_export, tmp_path / "b", lamp_embeddings, task=task, event_dropout=0.5)
    selected = full.select_events()  # whatever the rule selects with these tiny thresholds
    assert sum(map(len, selected)) >= 4
    full._set_events(selected, epoch=1)
    dropped._set_events(selected, epoch=1)
    expected = [memory_schedule([e.tick for e in evs], ep.num_ticks, full.capacity)
                for ep, evs in zip(full.episodes, selected)]
    assert all(np.array_equal(a, b) for a, b in zip(full._schedules, expected))  # 0: every event in memory
    assert any(not np.array_equal(a, b) for a, b in zip(dropped._schedules, expected))  # 0.5: some left out
    again = _trainer(lamp_export, tmp_path / "c", lamp_embeddings, task=task, event_dropout=0.5)
    again._set_events(selected, epoch=1)  # a resumed run draws the same
    assert all(np.array_equal(a, b) for a, b in zip(again._schedules, dropped._schedules))
    again._set_events(selected, epoch=5)  # the next refresh draws anew
    assert any(not np.array_equal(a, b) for a, b in zip(again._schedules, dropped._schedules))
    with pytest.raises(ConfigError, match=r"event_dropout must be a number in \[0.0, 0.9\]"):
        train_config_from_dict(tiny_train_dict(lamp_export, tmp_path / "x", event_dropout=1.0))


def test_stage2_events_tracker_and_mixed_select_as_deployed(lamp_export: Path, lamp_embeddings,
                                                            tmp_path: Path) -> None:
    from skillformer_core.estimator.batched import select_episode_events

    task = str(eager_events_task(tmp_path))
    by_mode = {mode: _trainer(lamp_export, tmp_path / mode, lamp_embeddings, task=task, stage2_events=mode)
               for mode in ("selected", "tracker", "mixed")}
    selected = by_mode["selected"].select_events()
    tracker = by_mode["tracker"].select_events()
    trainer = by_mode["tracker"]
    expected = [select_episode_events(trainer.model.eval(), trainer.task, ep, trainer.embedding_table,
                                      trainer.capacity, active_source="tracker") for ep in trainer.episodes]
    assert tracker == expected and sum(map(len, tracker)) > 0
    mixed = by_mode["mixed"].select_events()
    assert all(m in (s, t) for m, s, t in zip(mixed, selected, tracker))  # each episode from one of the two
    assert by_mode["mixed"].select_events() == mixed  # the same step draws the same


def test_event_max_lead_replaces_events_fired_well_before_the_annotated_end(lamp_export: Path, lamp_embeddings,
                                                                           tmp_path: Path) -> None:
    from skillformer_core.estimator.batched import SelectedEvent, active_runs
    from skillformer_core.training.events import annotated_events, replace_early_events

    trainer = _trainer(lamp_export, tmp_path / "a", lamp_embeddings)
    ep = trainer.episodes[0]
    truth = annotated_events(trainer.task, ep)
    runs = {(s, e, k) for s, e, k in active_runs(np.asarray(ep.active))}
    # One event of each annotated instance: one tick too early (inside its run), and just early enough.
    early, in_time = [], []
    for ev in truth:
        start = next(s for s, e, k in runs if k == ev.skill_index and s <= ev.tick < e)
        if ev.tick - 4 >= start:
            early.append(SelectedEvent(ev.tick - 4, ev.skill_index, ev.outcome, 0.99))
        in_time.append(SelectedEvent(max(start, ev.tick - 3), ev.skill_index, ev.outcome, 0.97))
    assert len(early) >= 3
    fixed, replaced = replace_early_events(trainer.task, ep, early, max_lead=3)
    assert replaced == len(early)
    assert fixed == [t for t in truth if any(e.skill_index == t.skill_index and e.tick == t.tick - 4 for e in early)]
    kept, replaced = replace_early_events(trainer.task, ep, in_time, max_lead=3)
    assert (kept, replaced) == (in_time, 0)
    # An event of a skill outside any annotated instance of it is kept.
    k = truth[0].skill_index
    outside = next(t for t in range(ep.num_ticks) if ep.active[t] != k)
    stray = [SelectedEvent(outside, k, 1, 0.96)]
    assert replace_early_events(trainer.task, ep, stray, max_lead=0) == (stray, 0)

    # Through the trainer: with lead 0 no selected event of an annotated instance precedes its annotated event.
    task = str(eager_events_task(tmp_path))
    plain = _trainer(lamp_export, tmp_path / "b", lamp_embeddings, task=task).select_events()
    guarded = _trainer(lamp_export, tmp_path / "c", lamp_embeddings, task=task, event_max_lead=0)
    corrected = guarded.select_events()
    assert guarded.events_replaced > 0 and sum(map(len, plain)) == sum(map(len, corrected))
    for ep, evs in zip(guarded.episodes, corrected):
        assert replace_early_events(guarded.task, ep, evs, max_lead=0)[1] == 0
    with pytest.raises(ConfigError, match=r"event_max_lead must be an integer >= 0"):
        train_config_from_dict(tiny_train_dict(lamp_export, tmp_path / "x", event_max_lead=-1))
