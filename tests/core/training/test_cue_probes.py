"""Cue probes: labels from hand-made annotations, the probe on planted and label-free features, the
features of a tick's window, and one run end to end on a tiny checkpoint and export."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch

from skillformer_core.recordings.annotations import EpisodeAnnotation, SkillInstance
from skillformer_core.recordings.dataset import open_dataset
from skillformer_core.errors import DatasetError
from skillformer_core.model import EncoderConfig
from skillformer_core.tasks import ProgressType
from skillformer_core.training.cue_probes import (
    CUES,
    ConvProbeConfig,
    CueSamples,
    ModalityFeatures,
    bootstrap_interval,
    conv_probe,
    cue_samples,
    frozen_modalities,
    generator_facts,
    markdown_table,
    outcome_labels,
    probe_view,
    run_cue_probes,
    same_phase_windows,
    skill_end_labels,
    view_features,
    which_box_labels,
    window_labels,
)
from skillformer_core.synth.generate import RenderedEpisode, SynthOptions
from skillformer_core.training.feature_cache import FrozenFeatures
from skillformer_core.training.tactile_pretraining.probe import pixel_features
from tests.factories import tiny_checkpoint, tiny_export

TICK_NS = 40_000_000  # 25 Hz
STAMPS = np.arange(100, dtype=np.int64) * TICK_NS  # tick i at i * 40 ms


def _instance(skill: str, first: int, last: int, outcome: int = 1,
              kind: ProgressType = ProgressType.DISCRETE) -> SkillInstance:
    return SkillInstance(skill, kind, first * TICK_NS, last * TICK_NS, outcome)


def _annotation(*instances: SkillInstance) -> EpisodeAnnotation:
    return EpisodeAnnotation("lamp_replacement", "e0", tuple(instances))


def test_end_labels_take_the_last_seconds_against_as_many_earlier_ticks() -> None:
    annotation = _annotation(_instance("align bulb", 0, 9), _instance("twist bulb", 10, 40))
    labels = skill_end_labels(annotation, STAMPS, "twist bulb", end_s=0.5)
    # (1.6 s - 0.5 s, 1.6 s]: ticks 28..40 (tick 27 is at 1.08 s)
    positives = labels.ticks[labels.labels == 1]
    negatives = labels.ticks[labels.labels == 0]
    assert positives.tolist() == list(range(28, 41))
    assert negatives.size == 13 and set(negatives) <= set(range(10, 28))
    assert negatives.min() <= 11 and negatives.max() >= 26  # spread over the whole earlier part
    assert (labels.instance_start_ns == 10 * TICK_NS).all()


def test_end_labels_by_ticks_with_negatives_close_before() -> None:
    annotation = _annotation(_instance("slide cap", 10, 60))
    labels = skill_end_labels(annotation, STAMPS, "slide cap", end_ticks=1, within_s=0.4)
    assert labels.ticks.tolist() == [60, 55] and labels.labels.tolist() == [1, 0]  # middle of ticks 50..59
    ramp = skill_end_labels(annotation, STAMPS, "slide cap", end_ticks=5, within_s=0.4)
    assert ramp.ticks[ramp.labels == 1].tolist() == [56, 57, 58, 59, 60]
    assert set(ramp.ticks[ramp.labels == 0]) <= set(range(46, 56))
    with pytest.raises(ValueError, match="exactly one"):
        skill_end_labels(annotation, STAMPS, "slide cap", end_s=0.5, end_ticks=2)


def test_matched_negatives_come_from_the_ends_of_earlier_strokes() -> None:
    # strokes of 0.8 s on the script clock, t0 = 0.4 s: they end at 0.4 + 0.8 = 1.2 s, 2.0 s and 2.8 s
    strokes = [[0.0, 0.8], [0.8, 1.6], [1.6, 2.4]]
    windows = same_phase_windows(strokes, t0_ns=400_000_000, end_ns=2_800_000_000, width_s=0.2)
    assert windows == [(1_000_000_000, 1_200_000_000), (1_800_000_000, 2_000_000_000)]
    # an end 0.3 s into the last stroke: 0.3 s into each earlier one
    assert same_phase_windows(strokes, 400_000_000, 2_300_000_000, 0.1) == [(600_000_000, 700_000_000),
                                                                            (1_400_000_000, 1_500_000_000)]
    annotation = _annotation(_instance("twist bulb", 10, 70))  # 0.4 s .. 2.8 s
    labels = skill_end_labels(annotation, STAMPS, "twist bulb", end_s=0.2, negative_windows_ns=windows)
    assert labels.ticks[labels.labels == 1].tolist() == [66, 67, 68, 69, 70]
    allowed = {26, 27, 28, 29, 30, 46, 47, 48, 49, 50}  # (1.0, 1.2] and (1.8, 2.0] s
    negatives = labels.ticks[labels.labels == 0]
    assert negatives.size == 5 and set(negatives) <= allowed


def test_window_labels_balance_negatives_from_their_windows() -> None:
    labels = window_labels(STAMPS, [(80 * TICK_NS, 84 * TICK_NS)], [(10 * TICK_NS, 30 * TICK_NS)], 5 * TICK_NS)
    assert labels.ticks[labels.labels == 1].tolist() == [81, 82, 83, 84]  # (lo, hi]
    negatives = labels.ticks[labels.labels == 0]
    assert negatives.size == 4 and set(negatives) <= set(range(11, 31))
    assert np.all(labels.instance_start_ns == 5 * TICK_NS)


def test_outcome_and_which_box_labels() -> None:
    conditional = ProgressType.CONDITIONAL
    annotation = EpisodeAnnotation("blind_cube_search", "e0", (
        _instance("reach box 1", 0, 19, kind=ProgressType.CONTINUOUS),
        _instance("inspect box 1", 20, 30, -1, conditional),
        _instance("withdraw box 1", 31, 40, kind=ProgressType.CONTINUOUS),
        _instance("reach box 2", 41, 60, kind=ProgressType.CONTINUOUS),
        _instance("inspect box 2", 61, 75, 1, conditional),
    ))
    outcome = outcome_labels(annotation, STAMPS, ("inspect box 1", "inspect box 2"))
    assert outcome.ticks.tolist() == [28, 29, 30, 73, 74, 75]
    assert outcome.labels.tolist() == [0, 0, 0, 1, 1, 1]
    inspected = which_box_labels(annotation, STAMPS, "inspect box {k}", every=5)
    assert inspected.ticks.tolist() == [20, 25, 30, 65, 70, 75] and inspected.labels.tolist() == [1] * 3 + [2] * 3
    approach = which_box_labels(annotation, STAMPS, "reach box {k}", end_s=0.2, every=2)
    assert approach.ticks.tolist() == [15, 17, 19, 56, 58, 60]  # (end - 0.2 s, end]: 5 ticks, every 2nd
    assert approach.labels.tolist() == [1] * 3 + [2] * 3


def test_a_planted_cue_is_found_and_a_label_free_feature_is_at_chance() -> None:
    rng = np.random.default_rng(0)
    groups = np.repeat(np.arange(30), 10)  # 30 episodes of 10 samples
    labels = rng.integers(0, 2, groups.size)
    noise = rng.normal(size=(groups.size, 6))
    planted = noise.copy()
    planted[:, 2] += 2.0 * (2 * labels - 1)  # 4 sigma apart: ~98%, not separable (L-BFGS stays quick)
    fit, test = groups < 20, groups >= 20
    found = probe_view("cue", "planted", planted[fit], labels[fit], groups[fit], planted[test], labels[test],
                       groups[test], cv_folds=2)
    assert found.accuracy > 0.95 and found.cv_accuracy > 0.95
    assert found.interval[0] > 0.9 and found.interval[1] <= 1.0
    assert 0.4 < found.chance < 0.6 and found.n_fit == 200 and found.n_test == 100 and found.test_episodes == 10
    assert found.labels == (0, 1) and sum(map(sum, found.confusion)) == 100
    assert found.confusion[0][0] + found.confusion[1][1] == round(100 * found.accuracy)
    blind = probe_view("cue", "noise", noise[fit], labels[fit], groups[fit], noise[test], labels[test], groups[test],
                       cv_folds=2)
    assert abs(blind.accuracy - 0.5) < 0.12 and abs(blind.cv_accuracy - 0.5) < 0.1
    assert blind.interval[0] < 0.5 < blind.interval[1]


def test_bootstrap_resamples_whole_episodes() -> None:
    correct = np.array([1, 1, 1, 1, 0, 0], bool)
    lo, hi = bootstrap_interval(correct, np.array([0, 0, 1, 1, 2, 2]), draws=4000)
    assert lo == 0.0 and hi == 1.0  # three episodes: all-wrong and all-right resamples both occur
    assert bootstrap_interval(np.ones(8, bool), np.arange(8)) == (1.0, 1.0)


def test_views_gather_the_models_window_with_its_changes() -> None:
    # one episode of 10 ticks, one stream, 2-d features: frame t has feature (t, -2t)
    ticks = np.arange(10)
    table = torch.tensor(np.stack([ticks, -2 * ticks], 1), dtype=torch.float32)
    frozen = FrozenFeatures(table, np.zeros((1, 1), np.int64), ("rgb",), [10])
    samples = CueSamples(np.array([0, 0]), np.array([9, 1]), np.array([1, 0]), np.array([0.5, 0.1]),
                         np.array([0.9, 0.1]))
    rgb = ModalityFeatures(frozen, horizon=2, stride=4, episodes=[])
    views = view_features(samples, rgb, None, ("timing", "rgb frame", "rgb window", "tactile window"))
    assert set(views) == {"timing", "rgb frame", "rgb window"}  # no tactile modality: its views are left out
    assert views["rgb frame"].tolist() == [[9, -18], [1, -2]]
    # window (t - 4, t), clamped at 0, then |change| between them
    assert views["rgb window"].tolist() == [[5, -10, 9, -18, 4, 8], [0, 0, 1, -2, 1, 2]]
    assert views["timing"].tolist() == [[0.5, 0.9], [0.1, 0.1]]


def test_a_run_on_a_tiny_checkpoint_and_export(tmp_path: Path) -> None:
    checkpoint = tiny_checkpoint(tmp_path / "model")
    episodes = open_dataset(tiny_export(tmp_path / "export", "lamp_replacement", episodes=3, ticks=100), "test")
    samples = cue_samples(CUES["twist_end"], episodes)
    assert len(samples) > 0 and set(samples.label) == {0, 1}
    assert (samples.elapsed_s >= 0).all() and (samples.episode_s >= samples.elapsed_s).all()
    report = run_cue_probes(["twist_end"], {"lamp_replacement": episodes[:2]}, {"lamp_replacement": episodes[2:]},
                            {"lamp_replacement": checkpoint}, tmp_path / "cache",
                            views=("timing", "tactile window", "rgb pixels window"))
    assert [r["view"] for r in report["rows"]] == ["timing", "tactile window", "rgb pixels window"]
    assert report["inputs"]["lamp_replacement"]["test_episodes"] == 1
    assert report["inputs"]["lamp_replacement"]["checkpoint"]["tactile_window"] == [6, 2]
    assert all(0.0 <= r["accuracy"] <= 1.0 for r in report["rows"])
    assert any((tmp_path / "cache" / "lamp_replacement" / "tactile").glob("*.npy"))  # the trainer's cache
    _, tactile, _ = frozen_modalities(checkpoint, episodes, tmp_path / "cache")
    tactile.background = True  # as the pretrained tactile encoder: pixels minus the sensor's first frame
    pixels = tactile.pixels(samples, window=False)
    e, t = samples.episode[0], samples.tick[0]
    right = episodes[e].tactile_right
    expected = pixel_features(np.asarray(right[t:t + 1]), np.asarray(right[:1]), (16, 12))[0]
    assert pixels.shape == (len(samples), 2 * 16 * 12 * 3) and np.allclose(pixels[0, 16 * 12 * 3:], expected)
    assert markdown_table(report).count("\n") == 2 + len(report["rows"]) - 1


class _Frames:
    """The one stream a conv probe reads, of one episode."""

    def __init__(self, rgb: np.ndarray) -> None:
        self.rgb = rgb
        self.episode = "planted"


def test_the_conv_probe_learns_a_planted_cue_from_scratch_and_not_noise() -> None:
    rng = np.random.default_rng(0)
    episodes, ticks = 8, 30
    labels = rng.integers(0, 2, (episodes, ticks))
    frames = rng.integers(0, 120, (episodes, ticks, 12, 16, 3)).astype(np.uint8)
    planted = frames.copy()
    planted[..., :4, :4, :] += (labels * 120).astype(np.uint8)[:, :, None, None, None]  # a bright corner at label 1
    samples = CueSamples(np.repeat(np.arange(episodes), ticks), np.tile(np.arange(ticks), episodes), labels.reshape(-1),
                         np.zeros(episodes * ticks), np.zeros(episodes * ticks))
    fit = samples.episode < 6
    encoder = EncoderConfig(kind="conv", image_size=(16, 12), channels=(8, 8), norm_groups=4)
    frozen = FrozenFeatures(torch.zeros(1, 8), np.zeros((episodes, 1), np.int64), ("rgb",), [ticks] * episodes)
    config = ConvProbeConfig(steps=60, batch_size=16, lr=3e-3)
    for source, expect in ((planted, "found"), (frames, "chance")):
        modality = ModalityFeatures(frozen, horizon=2, stride=1, episodes=[_Frames(f) for f in source],
                                    encoder_config=encoder)
        images, backgrounds = modality.images(samples, window=True)
        assert images.shape == (episodes * ticks, 1, 2, 12, 16, 3) and backgrounds is None
        assert np.array_equal(images[ticks + 5, 0, 0], source[1, 4]) and np.array_equal(images[ticks, 0, 0], source[1, 0])
        row = conv_probe("cue", "rgb window", modality, samples, fit, config)
        assert row.learner == "conv" and row.n_fit == 180 and row.n_test == 60 and row.test_episodes == 2
        if expect == "found":
            assert row.accuracy > 0.95, row
        else:
            assert abs(row.accuracy - 0.5) < 0.2, row


class _Exported:
    """What generator_facts reads of an exported synthetic episode."""

    def __init__(self, path: Path, meta: dict) -> None:
        self.path, self.meta = path, meta


def _lamp_episode(tmp_path: Path) -> tuple[RenderedEpisode, _Exported, np.ndarray]:
    """A small lamp episode as exported (its bag's synth.json and annotation) with 25 Hz tick stamps."""
    options = SynthOptions(rgb_size=(64, 48), tactile_size=(32, 24))
    rendered = RenderedEpisode("lamp_replacement", 5, 77, options)
    bag = tmp_path / "bag"
    bag.mkdir()
    (bag / "synth.json").write_text(json.dumps({"task": "lamp_replacement", "index": 5, "seed": 77,
                                                "options": options.to_dict()}))
    stamps = rendered.t0_ns + np.arange(0, int(rendered.script.duration_s * 25)) * TICK_NS
    episode = _Exported(tmp_path / "e", {"source_bag": str(bag), "annotation": rendered.annotation.to_dict()})
    episode.tick_stamps_ns = stamps
    return rendered, episode, stamps


def test_twist_done_labels_the_pause_after_the_last_stroke_against_earlier_pauses(tmp_path: Path) -> None:
    rendered, episode, stamps = _lamp_episode(tmp_path)
    labels = CUES["twist_done_matched"].labels_of(episode)
    twist = next(s for s in rendered.annotation.skills if s.skill == "twist bulb")
    facts = rendered.script.facts
    positives, negatives = stamps[labels.ticks[labels.labels == 1]], stamps[labels.ticks[labels.labels == 0]]
    assert positives.size >= 1 and negatives.size == min(positives.size, negatives.size)
    assert np.all(positives > twist.end_ns + 0.5e9)  # the twist is over and out of the tactile window
    release_ns = rendered.t0_ns + facts["final_return"][1] * 1e9
    assert np.all(positives <= release_ns + 1_000)
    assert np.all((negatives >= twist.start_ns) & (negatives <= twist.end_ns))  # between strokes


def test_twist_terminal_labels_the_last_ticks_against_the_same_phase_of_earlier_strokes(tmp_path: Path) -> None:
    rendered, episode, stamps = _lamp_episode(tmp_path)
    labels = CUES["twist_terminal_matched"].labels_of(episode)
    twist = next(s for s in rendered.annotation.skills if s.skill == "twist bulb")
    inside = np.flatnonzero((stamps >= twist.start_ns) & (stamps <= twist.end_ns))
    assert sorted(labels.ticks[labels.labels == 1].tolist()) == inside[-2:].tolist()  # the last 2 ticks
    assert (labels.labels == 0).sum() >= 1
    strokes = rendered.script.facts["twist_strokes"]
    assert len(strokes) >= 2
    # Negatives: within 0.1 s before the same phase of an earlier stroke (as far from its start as the end is
    # from the last stroke's start).
    offset = twist.end_ns - (rendered.t0_ns + strokes[-1][0] * 1e9)
    for stamp in stamps[labels.ticks[labels.labels == 0]]:
        assert any(0 <= rendered.t0_ns + start * 1e9 + offset - stamp < 0.1e9 + 1 for start, _ in strokes[:-1])


def test_generator_facts_rebuild_the_script_and_refuse_another_annotation(tmp_path: Path) -> None:
    options = SynthOptions(rgb_size=(64, 48), tactile_size=(32, 24))  # small renderers: quick to rebuild
    rendered = RenderedEpisode("lamp_replacement", 3, 77, options)
    bag = tmp_path / "bag"
    bag.mkdir()
    (bag / "synth.json").write_text(json.dumps({"task": "lamp_replacement", "index": 3, "seed": 77,
                                                "options": options.to_dict()}))
    annotation = rendered.annotation.to_dict()
    facts, t0_ns = generator_facts(_Exported(tmp_path / "e", {"source_bag": str(bag), "annotation": annotation}))
    assert t0_ns == rendered.t0_ns and len(facts["twist_strokes"]) == facts["n_twists"]
    twist = next(s for s in annotation["skills"] if s["skill"] == "twist bulb")
    assert t0_ns + round(facts["twist_strokes"][-1][1] * 1e9) == pytest.approx(twist["end_ns"], abs=1_000)
    annotation["skills"][-1]["end_ns"] += 1
    with pytest.raises(DatasetError, match="generator changed"):
        generator_facts(_Exported(tmp_path / "e", {"source_bag": str(bag), "annotation": annotation}))
    with pytest.raises(DatasetError, match="could not rebuild"):
        generator_facts(_Exported(tmp_path / "e", {"source_bag": str(tmp_path / "gone"), "annotation": annotation}))
