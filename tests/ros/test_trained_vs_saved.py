"""What training measured is what the saved checkpoint does: in-memory model vs ``skillformer-bag eval``.

The trainer's final model and ``skillformer-bag eval`` of the checkpoint it saved must give the same
progress on every tick of every held-out episode, and fire the same events. Trained with tactile
background subtraction, the flag a save once dropped silently (the loaded model then ran on raw
frames and scored as if untrained).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import yaml

from core.training.conftest import random_embeddings, tiny_model_dict, tiny_train_dict, write_tiny_export
from skillformer_core.recordings.dataset import open_dataset
from skillformer_core.evaluation.run import evaluate
from skillformer_core.model.checkpoint import load_checkpoint
from skillformer_core.tasks import builtin_task
from skillformer_core.training.config import train_config_from_dict
from skillformer_core.training.trainer import SkillFormerTrainer
from skillformer_ros.bag_cli import main


@pytest.mark.parametrize("background_subtraction,event_tags,attention", [
    (True, False, "full"), (False, False, "full"), (True, True, "full"), (True, True, "skill_independent")])
def test_trainer_final_evaluation_equals_eval_of_the_saved_checkpoint(tmp_path: Path, background_subtraction: bool,
                                                                      event_tags: bool, attention: str) -> None:
    task = builtin_task("lamp_replacement")
    export = write_tiny_export(tmp_path / "export", task, num_train=3, num_test=2, seed=4)
    model = tiny_model_dict(memory_event_tags=event_tags, context_attention=attention)
    model["tactile_encoder"] = {**model["tactile_encoder"], "background_subtraction": background_subtraction}
    task_name = task.name
    if event_tags:  # thresholds a tiny model crosses, so that tagged windows are in memory on the compared ticks
        data = task.to_dict()
        for skill in data["skills"]:
            skill["event_threshold"] = 0.02
        task_name = str(tmp_path / "low_thresholds.yaml")
        Path(task_name).write_text(yaml.safe_dump(data, sort_keys=False))
    config = train_config_from_dict(tiny_train_dict(export, tmp_path / "run", model=model, task=task_name,
                                                    stage1_epochs=1,
                                                    stage2_epochs=1,
                                                    eval={"every_epochs": 1, "split": "test", "max_episodes": 0}))
    trainer = SkillFormerTrainer(config, skill_embeddings=random_embeddings(task), log=lambda _m: None)
    result = trainer.fit()
    assert result.model_dir is not None

    if event_tags:  # the slots' tags trained away from their zero start (stage 2 retained windows)
        assert trainer.model.event_outcome.abs().max() > 0 and trainer.model.event_skill.weight.abs().max() > 0
    trainer.model.eval()
    in_memory = evaluate(trainer.model, open_dataset(export, "test"), trainer.task,
                         skill_embeddings=trainer.embedding_table, memory_capacity=trainer.capacity)
    loaded = load_checkpoint(result.model_dir)
    assert loaded.config.tactile_encoder.background_subtraction is background_subtraction
    assert loaded.config.memory_event_tags is event_tags
    assert loaded.config.context_attention == attention
    assert loaded.metadata["tick_rate_hz"] == 25.0  # what the live node resamples other rates to

    out = tmp_path / "eval"
    assert main(["eval", "--checkpoint", str(result.model_dir), "--data", str(export), "--split", "test",
                 "--out", str(out), "--plots", "0", "--quiet"]) == 0
    assert len(in_memory.episodes) == 2
    for episode in in_memory.episodes:
        saved = np.load(out / "predictions" / f"{episode.episode}.npz")
        assert saved["progress"].shape == episode.run.progress.shape
        np.testing.assert_allclose(saved["progress"], episode.run.progress, rtol=0, atol=1e-6)
        np.testing.assert_array_equal(saved["active"], episode.run.active)
        np.testing.assert_array_equal(saved["memory_size"], episode.run.memory_size)
    if event_tags:  # tagged windows were in memory on some ticks compared
        assert any(int(episode.run.memory_size.max()) > 0 for episode in in_memory.episodes)
    report = json.loads((out / "report.json").read_text())
    logged = [json.loads(line) for line in (tmp_path / "run" / "train_log.jsonl").read_text().splitlines()]
    final_eval = [r for r in logged if "eval_mse" in r][-1]
    # The figure training logged is the figure eval reports.
    assert report["aggregate"]["overall"]["mse"]["mean"] == pytest.approx(final_eval["eval_mse"], rel=1e-5)
