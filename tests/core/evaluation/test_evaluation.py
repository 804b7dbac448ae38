"""End-to-end evaluation on a tiny exported dataset written to tmp_path in the CONTRACTS format."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest
import torch
from torch import nn

from skillformer_core.recordings.annotations import EpisodeAnnotation, SkillInstance, active_skill_indices, progress_targets
from skillformer_core.recordings.dataset import EpisodeData, open_dataset, write_episode, write_index
from skillformer_core.errors import CheckpointError, DatasetError
from skillformer_core.evaluation.combined import combined_markdown
from skillformer_core.evaluation.metrics import tracker_agrees
from skillformer_core.evaluation.run import EvalSpec, evaluate, evaluate_many
from skillformer_core.model.resolve import skill_embeddings_for
from skillformer_core.model import EncoderConfig, ModelConfig, WindowTokens, build_model
from skillformer_core.estimator.perturbations import MemoryBlackout
from skillformer_core.tasks import builtin_task

LAMP = builtin_task("lamp_replacement")
W, H = 64, 48
T0 = 1_700_000_000_000_000_000
TICK_NS = 40_000_000  # 25 Hz


def tiny_config(**changes) -> ModelConfig:
    enc = EncoderConfig(channels=(8, 8, 8, 8))
    base = ModelConfig(d_model=16, n_heads=2, n_layers=1, ff_mult=2, dropout=0.0, rgb_horizon=2, rgb_stride=2,
                       tactile_horizon=3, tactile_stride=1, memory_slots=1, rgb_encoder=enc, tactile_encoder=enc)
    return dataclasses.replace(base, **changes)


def encode_value(value: float) -> tuple[int, int]:
    """16-bit code of a progress value in two uint8 channels."""
    code = int(round((value + 1.0) / 2.0 * 65535))
    return code >> 8, code & 0xFF


class TargetCopyModel(nn.Module):
    """A 'perfect' model with the model API: it reads each skill's target from pixel (row 0, col s) of
    the newest RGB frame (red = high byte, green = low byte). Evaluating it must give ~zero error and
    near-zero delays."""

    def __init__(self, config: ModelConfig, num_skills: int) -> None:
        super().__init__()
        self.config = config
        self.num_skills = num_skills
        self.anchor = nn.Parameter(torch.zeros(1))

    def encode_rgb(self, frames: torch.Tensor) -> torch.Tensor:
        s = self.num_skills
        hi = torch.round(frames[:, 0, 0, :s] * 255.0)
        lo = torch.round(frames[:, 1, 0, :s] * 255.0)
        tokens = torch.zeros(frames.shape[0], self.config.d_model, dtype=torch.float64)
        tokens[:, :s] = (hi * 256 + lo) / 65535 * 2.0 - 1.0
        return tokens.float()

    def encode_tactile(self, frames: torch.Tensor) -> torch.Tensor:
        return torch.zeros(frames.shape[0], self.config.d_model)

    def fuse(self, current: WindowTokens, memory, skill_embedding: torch.Tensor) -> torch.Tensor:
        return (current.rgb[:, -1, : self.num_skills] * skill_embedding).sum(-1)


def lamp_annotation(episode: str, ticks: int) -> EpisodeAnnotation:
    bounds = np.linspace(0, ticks - 1, LAMP.num_skills + 1).astype(int)
    skills = []
    for i, spec in enumerate(LAMP.skills):
        start = bounds[i] + (1 if i else 3)  # idle for the first 3 ticks, as recordings are
        skills.append(SkillInstance(spec.name, spec.progress_type, T0 + int(start) * TICK_NS,
                                    T0 + int(bounds[i + 1]) * TICK_NS, 1))
    return EpisodeAnnotation(task=LAMP.name, episode=episode, skills=tuple(skills))


def write_lamp_episode(root, episode: str, ticks: int, seed: int, split_hint: str = "test") -> None:
    rng = np.random.default_rng(seed)
    stamps = np.stack([T0 + np.arange(ticks) * TICK_NS - 2_000_000,
                       T0 + np.arange(ticks) * TICK_NS - 1_000_000,
                       T0 + np.arange(ticks) * TICK_NS], axis=1).astype(np.int64)
    tick_stamps = stamps.max(axis=1)
    annotation = lamp_annotation(episode, ticks)
    targets = progress_targets(annotation, LAMP, tick_stamps, ramp_frames=5)
    active = active_skill_indices(annotation, LAMP, tick_stamps)
    rgb = rng.integers(0, 256, (ticks, H, W, 3), dtype=np.uint8)
    for t in range(ticks):
        for s in range(LAMP.num_skills):
            rgb[t, 0, s, 0], rgb[t, 0, s, 1] = encode_value(float(targets[t, s]))  # red, green
    meta = {
        "task": LAMP.name, "episode": episode, "source_bag": f"bags/{episode}", "skill_names": list(LAMP.skill_names),
        "num_ticks": ticks, "tick_rate_hz": 25.0, "rgb_size": [W, H], "tactile_size": [W, H], "ramp_frames": 5,
        "annotation": annotation.to_dict(), "sync": {},
    }
    arrays = {
        "rgb": rgb,
        "tactile_left": rng.integers(0, 256, (ticks, H, W, 3), dtype=np.uint8),
        "tactile_right": rng.integers(0, 256, (ticks, H, W, 3), dtype=np.uint8),
        "stamps_ns": stamps, "tick_stamps_ns": tick_stamps, "targets": targets, "active": active,
    }
    write_episode(root, meta, arrays)


@pytest.fixture(scope="module")
def dataset(tmp_path_factory) -> list[EpisodeData]:
    root = tmp_path_factory.mktemp("export")
    for i, ticks in enumerate((40, 48)):
        write_lamp_episode(root, f"lamp_{i:03d}", ticks, seed=i)
    write_index(root, [json.loads((root / f"lamp_{i:03d}" / "episode.json").read_text()) for i in range(2)],
                test_fraction=1.0)
    return open_dataset(root, "test")


def test_perfect_model_scores_perfectly_and_tracks_the_annotated_skills(dataset) -> None:
    model = TargetCopyModel(tiny_config(), LAMP.num_skills)
    report = evaluate(model, dataset, LAMP, skill_embeddings=torch.eye(LAMP.num_skills))
    assert len(report.episodes) == 2 and report.memory_capacity == 1 and report.perturbation == "clean"
    for ep in report.episodes:
        for name, m in ep.metrics.items():
            assert m.mse < 1e-8 and m.mae < 1e-4
            assert m.delay_ticks <= 1.0 and not m.delay_censored and not m.false_detection
            assert m.pearson_r == pytest.approx(1.0, abs=1e-6)
        # Every skill completes in order: five events, the tracker visits the annotated sequence.
        assert [e.skill for e in ep.events] == list(LAMP.skill_names)
        assert ep.events[-1].next_skill is None
        annotated = [a for a in dict.fromkeys(ep.annotated_active.tolist()) if a >= 0]
        visited = [a for a in dict.fromkeys(ep.run.active.tolist()) if a >= 0]
        assert visited == annotated == [0, 1, 2, 3, 4]
    # The tracker moves at each event, a tick or two after the annotated boundary (continuous skills fire
    # at 0.95 of their ramp): what the planner reads agrees on most ticks, not all.
    tracking = report.tracking()
    active = np.concatenate([ep.run.active for ep in report.episodes])
    annotated = np.concatenate([ep.annotated_active for ep in report.episodes])
    # Before the first instance nothing is executed and the tracker already holds "reach bulb": that agrees.
    assert (annotated[:3] == -1).all() and (active[:3] == 0).all()
    assert tracking["agreement"] == pytest.approx(float(np.mean(tracker_agrees(active, annotated))))
    assert float(np.mean(active == annotated)) < tracking["agreement"] < 1.0
    assert tracking["per_skill"]["reach bulb"] == pytest.approx(1.0)  # the tracker starts there
    assert tracking["events_by_trigger"] == {"threshold": 10}
    # Each event against its skill's annotated end: a perfect predictor fires a continuous skill where its
    # ramp reaches 0.95 (a tick or two before the end) and a discrete one where its target reaches 0.25.
    lag = tracking["switch_lag"]
    assert set(lag) == set(LAMP.skill_names)
    for name, entry in lag.items():
        assert entry["instances"] == 2 and entry["missed"] == 0, name
        assert -3 <= entry["median"] <= 0 and entry["mean_abs"] <= 3, (name, entry)
    assert "| its event against the annotated end, ticks: median (mean abs.; missed) |" in report.to_markdown()
    assert [ep.to_dict()["active_agreement"] for ep in report.episodes] == pytest.approx(
        [float(np.mean(tracker_agrees(ep.run.active, ep.annotated_active))) for ep in report.episodes])
    assert "| active skill agrees with the annotation (tracker) |" in report.to_markdown()
    agg = report.aggregate
    assert agg.overall["mse"].count == 10 and agg.overall["delay_ticks"].count == 10
    assert agg.overall["pearson_r"].mean == pytest.approx(1.0, abs=1e-6)
    assert agg.per_skill["twist bulb"]["delay_ticks"].mean <= 1.0


def test_report_files_and_consistency_with_predictions(dataset, tmp_path) -> None:
    torch.manual_seed(0)
    model = build_model(tiny_config())
    embeddings = torch.randn(LAMP.num_skills, 384)
    report = evaluate(model, dataset, LAMP, active_source="oracle", skill_embeddings=embeddings, label="tiny")
    written = report.write(tmp_path / "out", plots=1)
    data = json.loads((tmp_path / "out" / "report.json").read_text())
    assert data["format"] == "skillformer.eval_report" and data["active_source"] == "oracle"
    assert data["tracking"]["agreement"] == 1.0  # oracle mode: the annotated skill itself
    assert data["task"]["name"] == LAMP.name and data["model_config"]["d_model"] == 16
    assert data["environment"]["torch"] == torch.__version__ and "git" not in json.dumps(data["environment"])
    assert len(data["episodes"]) == 2 and data["latency"]["ticks"] == 88
    # Metrics in the JSON equal a recomputation from the saved raw curves.
    for ep in data["episodes"]:
        curves = np.load(tmp_path / "out" / "predictions" / f"{ep['episode']}.npz")
        assert curves["progress"].shape == curves["targets"].shape == (ep["num_ticks"], 5)
        for s, name in enumerate(LAMP.skill_names):
            err = curves["progress"][:, s].astype(np.float64) - curves["targets"][:, s]
            assert ep["metrics"][name]["mse"] == pytest.approx(float(np.mean(err**2)), rel=1e-9)
        np.testing.assert_array_equal(curves["active"], curves["annotated_active"])  # oracle mode
    overall = data["aggregate"]["overall"]["mse"]
    pair_mse = [ep["metrics"][n]["mse"] for ep in data["episodes"] for n in LAMP.skill_names]
    assert overall["mean"] == pytest.approx(np.mean(pair_mse)) and overall["count"] == 10
    # The phase split adds up to the pooled MSE of the saved curves (summed squared error / ticks x skills).
    phases = data["error_by_phase"]
    squared = sum(float(((np.load(tmp_path / "out" / "predictions" / f"{ep['episode']}.npz")["progress"]
                          .astype(np.float64) - np.load(tmp_path / "out" / "predictions" / f"{ep['episode']}.npz")
                          ["targets"]) ** 2).sum()) for ep in data["episodes"])
    assert phases["pooled_mse"] == pytest.approx(squared / (88 * 5), rel=1e-9)
    assert sum(sum(cells.values()) for cells in phases["per_skill"].values()) == pytest.approx(phases["pooled_mse"])
    assert sum(phases["share"].values()) == pytest.approx(1.0)
    md = (tmp_path / "out" / "report.md").read_text()
    assert "## Where the error is" in md and "| **share** |" in md
    assert "| Metric | reach bulb | grasp bulb | reach lamp socket | align bulb | twist bulb | **Overall** |" in md
    assert "Delay@0.9 (ticks)" in md and "MSE (×10⁻³)" in md and "Pearson r" in md and " ± " in md
    png = written["plots"][0].read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 10_000
    assert len(written["plots"]) == 1 and len(written["predictions"]) == 2


def test_perturbation_is_recorded_and_changes_nothing_for_memory_free_inputs(dataset) -> None:
    model = TargetCopyModel(tiny_config(), LAMP.num_skills)
    clean = evaluate(model, dataset[:1], LAMP, skill_embeddings=torch.eye(5))
    hidden = evaluate(model, dataset[:1], LAMP, perturbation=MemoryBlackout(), skill_embeddings=torch.eye(5))
    assert hidden.perturbation == "memory_blackout"
    # This model ignores memory, so hiding it must not change a single prediction.
    np.testing.assert_array_equal(clean.episodes[0].run.progress, hidden.episodes[0].run.progress)


def test_combined_table_of_several_models(dataset, tmp_path) -> None:
    torch.manual_seed(0)
    specs = [
        EvalSpec("perfect", TargetCopyModel(tiny_config(), 5), LAMP, dataset, skill_embeddings=torch.eye(5)),
        EvalSpec("tiny random", build_model(tiny_config()), LAMP, dataset, skill_embeddings=torch.randn(5, 384)),
    ]
    reports = evaluate_many(specs, out_dir=tmp_path / "many")
    md = (tmp_path / "many" / "results.md").read_text()
    assert md == combined_markdown(reports)
    assert "## lamp_replacement" in md and "| perfect | Delay@0.9 (ticks)" in md and "| tiny random |" in md
    assert "## Overall across tasks" in md
    results = json.loads((tmp_path / "many" / "results.json").read_text())
    assert set(results["tasks"]["lamp_replacement"]) == {"perfect", "tiny random"}
    assert results["across_tasks"]["perfect"]["overall"]["mse"]["mean"] < 1e-8
    assert (tmp_path / "many" / "lamp_replacement" / "tiny_random" / "report.json").is_file()


def test_embedding_and_episode_checks(dataset) -> None:
    from skillformer_core.model.text import SkillEmbeddings

    stored = SkillEmbeddings(LAMP.name, LAMP.skill_names, torch.randn(5, 384))
    assert skill_embeddings_for({LAMP.name: stored}, LAMP).shape == (5, 384)
    assert skill_embeddings_for(stored, LAMP) is stored.embeddings
    with pytest.raises(CheckpointError, match="bottle_capping"):
        skill_embeddings_for({"bottle_capping": stored}, LAMP)
    with pytest.raises(CheckpointError, match="do not fit"):
        skill_embeddings_for(torch.randn(4, 384), LAMP)
    with pytest.raises(DatasetError, match="skill names"):
        evaluate(TargetCopyModel(tiny_config(), 5), dataset, builtin_task("bottle_capping"),
                 skill_embeddings=torch.eye(5))
    with pytest.raises(DatasetError):
        evaluate(TargetCopyModel(tiny_config(), 5), [], LAMP, skill_embeddings=torch.eye(5))


def test_report_from_precomputed_predictions(dataset) -> None:
    from skillformer_core.evaluation.run import report_from_predictions

    perfect = {ep.episode: np.asarray(ep.targets) for ep in dataset}
    report = report_from_predictions(perfect, dataset, LAMP, label="rewind")
    assert report.aggregate.overall["mse"].mean == 0.0 and report.aggregate.overall["delay_ticks"].mean == 0.0
    assert report.active_source == "none" and report.latency["ticks"] == 0
    assert "| rewind | Delay@0.9 (ticks)" in combined_markdown([report])
    with pytest.raises(DatasetError, match="no predictions"):
        report_from_predictions({}, dataset, LAMP)
    with pytest.raises(DatasetError, match="shape"):
        report_from_predictions({ep.episode: np.zeros((3, 5)) for ep in dataset}, dataset, LAMP)


def test_a_non_window_model_is_refused_with_a_pointer() -> None:
    class ClipModel(nn.Module):
        config = tiny_config()

    with pytest.raises(CheckpointError, match="report_from_predictions"):
        evaluate(ClipModel(), [object()], LAMP, skill_embeddings=torch.eye(5))

