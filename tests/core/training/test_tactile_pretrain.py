"""Tactile pretraining: the loop learns, the probes measure, exported task frames get their true contact."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest
import torch

from skillformer_core.errors import ConfigError
from skillformer_core.recordings.export import export_bags
from skillformer_core.model import EncoderConfig
from skillformer_core.model.encoders import ConvEncoder
from skillformer_core.synth.generate import SynthOptions, generate_episode
from skillformer_core.synth.tactile_corpus import CorpusConfig, generate_corpus
from skillformer_core.training.tactile_pretraining import (
    DEFAULT_TACTILE_ENCODER,
    PretrainConfig,
    encode_corpus,
    pretrain_encoder,
)
from skillformer_core.training.tactile_pretraining.probe import (
    corpus_probes,
    logistic_accuracy,
    logistic_predict,
    majority_label,
    pixel_features,
    ridge_r2,
)
from skillformer_core.training.tactile_pretraining.task_frames import load_task_frames

CORPUS = CorpusConfig(seed=11, sensors=3, frames_per_sensor=40, families=("sphere", "ring", "cross"))
ENCODER = EncoderConfig(kind="conv", image_size=(64, 48), channels=(8, 16, 16), norm_groups=4,
                        background_subtraction=True)


@pytest.fixture(scope="module")
def corpus():
    return generate_corpus(CORPUS)


def test_the_default_is_the_cpu_models_tactile_encoder_with_faf_preprocessing() -> None:
    assert PretrainConfig().encoder == DEFAULT_TACTILE_ENCODER
    assert DEFAULT_TACTILE_ENCODER.channels == (16, 32, 64, 128) and DEFAULT_TACTILE_ENCODER.image_size == (64, 48)
    assert DEFAULT_TACTILE_ENCODER.background_subtraction


def test_a_tiny_run_reduces_its_loss_deterministically(corpus) -> None:
    config = PretrainConfig(corpus=CORPUS, encoder=ENCODER, steps=100, batch_size=16, lr=3e-3, warmup_steps=5,
                            log_every=25)
    result = pretrain_encoder(config, corpus)
    assert isinstance(result.encoder, ConvEncoder)
    assert len(result.losses) == 4 and result.losses[-1] < 0.85 * result.losses[0]
    again = pretrain_encoder(config, corpus)
    for key, value in result.encoder.state_dict().items():
        assert torch.equal(value, again.encoder.state_dict()[key]), key
    features = encode_corpus(result.encoder, corpus.frames[:5], corpus.frame_backgrounds(slice(0, 5)))
    assert features.shape == (5, 16) and np.isfinite(features).all()


def test_pretraining_refuses_raw_frames_and_another_corpus(corpus) -> None:
    with pytest.raises(ConfigError, match="background_subtraction"):
        pretrain_encoder(PretrainConfig(corpus=CORPUS, encoder=dataclasses.replace(ENCODER, background_subtraction=False),
                                        steps=1), corpus)
    with pytest.raises(ConfigError, match="corpus was generated with"):
        pretrain_encoder(PretrainConfig(corpus=dataclasses.replace(CORPUS, seed=12), encoder=ENCODER, steps=1), corpus)
    with pytest.raises(ConfigError, match="frozen"):
        PretrainConfig(encoder=dataclasses.replace(ENCODER, freeze=True))


def test_probes_score_linear_structure() -> None:
    rng = np.random.default_rng(0)
    x = rng.normal(size=(400, 8))
    y = x @ rng.normal(size=(8, 2))
    assert ridge_r2(x[:300], y[:300], x[300:], y[300:]).score > 0.99
    assert ridge_r2(x[:300], rng.normal(size=(300, 2)), x[300:], rng.normal(size=(100, 2))).score < 0.1
    labels = (x[:, 0] > 0).astype(np.int64)
    score = logistic_accuracy(x[:300], labels[:300], x[300:], labels[300:])
    assert score.score > 0.95 and 0.3 < score.chance < 0.7


def test_corpus_probes_run_on_features(corpus) -> None:
    torch.manual_seed(0)
    encoder = ConvEncoder(ENCODER)
    x = encode_corpus(encoder, corpus.frames, corpus.frame_backgrounds())
    half = generate_corpus(dataclasses.replace(CORPUS, seed=13))
    hx = encode_corpus(encoder, half.frames, half.frame_backgrounds())
    scores = corpus_probes(x, corpus, hx, half)
    assert set(scores) == {"contact", "force", "shear", "twist", "offset", "family", "slip", "slip_jump"}
    assert scores["contact"].n_test == len(half)


def test_exported_task_frames_get_the_rendered_contact(tmp_path: Path) -> None:
    options = SynthOptions(rgb_size=(64, 48), tactile_size=(128, 96), compressed_tactile=True,
                           motion_time_scale=0.4, min_repeats=2, max_repeats=2)
    generate_episode("bottle_capping", 0, 21, tmp_path / "bags", options)
    export_bags([tmp_path / "bags"], tmp_path / "export", workers=1, progress=False)
    frames = load_task_frames(tmp_path / "export", tick_stride=3, check_per_episode=6)
    # The corpus's chain (JPEG in the bag, the exporter's decode) gives the exported frames byte for byte.
    assert frames.checked == 12 and frames.reproduced == frames.checked
    assert frames.contact.any() and (~frames.contact).any()
    assert set(np.unique(frames.shape[frames.contact])) == {1}  # "cap"
    assert (frames.force[~frames.contact] == 0).all()
    # The right finger's labels are mirrored: its shear x follows the negative of the left one's (the two
    # sensors capture tens of milliseconds apart, so the values differ a little).
    left, right = frames.side == 0, frames.side == 1
    both = frames.contact[left] & frames.contact[right]
    assert np.corrcoef(frames.shear[left][both, 0], -frames.shear[right][both, 0])[0, 1] > 0.8
    assert np.corrcoef(frames.shear[left][both, 1], frames.shear[right][both, 1])[0, 1] > 0.8


def test_task_frames_rendered_in_memory_are_labelled() -> None:
    from skillformer_core.synth.world import CONTACT_SHAPES
    from skillformer_core.training.tactile_pretraining.task_frames import render_task_frames

    options = SynthOptions(rgb_size=(64, 48), tactile_size=(128, 96), compressed_tactile=True,
                           motion_time_scale=0.4, min_repeats=2, max_repeats=2)
    frames = render_task_frames("blind_cube_search", seed=3, episodes=1, frame_stride=8, options=options)
    assert frames.frames.shape[1:] == (48, 64, 3) and len(frames) == len(frames.backgrounds)
    touched = {CONTACT_SHAPES[s] for s in np.unique(frames.shape[frames.contact])}
    assert touched and touched <= {"cube", "cylinder", "pentagonal_prism"}
    diff = np.abs(frames.frames.astype(int) - frames.backgrounds.astype(int)).mean(axis=(1, 2, 3))
    assert np.median(diff[frames.contact]) > np.median(diff[~frames.contact])


def test_pixel_baseline_and_predictions() -> None:
    frames = np.full((2, 12, 16, 3), 100, np.uint8)
    frames[1, :6] = 40  # top half darker
    backgrounds = np.full_like(frames, 10)
    pixels = pixel_features(frames, backgrounds, (4, 3))
    assert pixels.shape == (2, 36) and pixels.dtype == np.float32
    assert np.allclose(pixels[0], 90.0)
    assert np.allclose(pixels[1].reshape(3, 4, 3)[0], 30.0) and np.allclose(pixels[1].reshape(3, 4, 3)[2], 90.0)
    rng = np.random.default_rng(1)
    x = rng.normal(size=(200, 3))
    labels = np.where(x[:, 1] > 0, 7, 3)  # label values need not be 0..C-1
    predicted = logistic_predict(x[:150], labels[:150], x[150:])
    assert set(predicted) <= {3, 7} and (predicted == labels[150:]).mean() > 0.95
    assert majority_label(np.array([3, 7, 7, 3, 5])) == 3
