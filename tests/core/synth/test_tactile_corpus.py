"""The generic contact corpus: deterministic, labelled as the image shows it, task rendering untouched."""

from __future__ import annotations

import dataclasses
import hashlib

import numpy as np
import pytest

from skillformer_core.errors import ConfigError
from skillformer_core.images import image_from_compressed, image_to_compressed, resize
from skillformer_core.synth.gelsight import GelSightRenderer, imprint_profile
from skillformer_core.synth.tactile_corpus import (
    INDENTER_FAMILIES,
    CorpusConfig,
    CorpusRenderer,
    IndenterContact,
    TactileCorpus,
    export_chain,
    generate_corpus,
    indenter_profile,
)
from skillformer_core.synth.world import CONTACT_SHAPES, ContactState

SMALL = CorpusConfig(seed=3, sensors=2, frames_per_sensor=24, pair_fraction=0.5, raw_fraction=0.5)


@pytest.fixture(scope="module")
def corpus() -> TactileCorpus:
    return generate_corpus(SMALL)


def _digest(c: TactileCorpus) -> str:
    h = hashlib.sha256()
    for name in TactileCorpus._ARRAYS:
        h.update(np.ascontiguousarray(getattr(c, name)).tobytes())
    return h.hexdigest()


def test_same_seed_same_corpus_other_seed_other_corpus(corpus: TactileCorpus) -> None:
    assert _digest(generate_corpus(SMALL)) == _digest(corpus)
    other = generate_corpus(dataclasses.replace(SMALL, seed=4))
    assert not np.array_equal(other.frames, corpus.frames)


def test_more_sensors_keep_the_first_sensors_frames(corpus: TactileCorpus) -> None:
    bigger = generate_corpus(dataclasses.replace(SMALL, sensors=3))
    n = len(corpus)
    assert np.array_equal(bigger.frames[:n], corpus.frames) and np.array_equal(bigger.force[:n], corpus.force)
    assert np.array_equal(bigger.backgrounds[:2], corpus.backgrounds)


def test_shapes_and_labels(corpus: TactileCorpus) -> None:
    n = SMALL.num_frames
    assert corpus.frames.shape == (n, 48, 64, 3) and corpus.frames.dtype == np.uint8
    assert corpus.backgrounds.shape == (2, 48, 64, 3)
    assert np.array_equal(corpus.sensor, np.repeat([0, 1], 24))
    none = ~corpus.contact
    assert none.any() and corpus.contact.any()
    assert (corpus.family[none] == -1).all() and (corpus.force[none] == 0).all() and (corpus.shear[none] == 0).all()
    assert ((corpus.family[corpus.contact] >= 0) & (corpus.family[corpus.contact] < len(INDENTER_FAMILIES))).all()
    assert (corpus.force[corpus.contact] >= 0.05).all() and (corpus.force[corpus.contact] <= 1.3).all()
    # A contact frame differs from its sensor's background; a no-contact frame only by noise.
    diff = np.abs(corpus.frames.astype(int) - corpus.frame_backgrounds().astype(int)).mean(axis=(1, 2, 3))
    assert diff[none].max() < 3.0 and np.median(diff[corpus.contact]) > diff[none].max()


def test_pairs_are_slip_or_stick_on_one_sensor(corpus: TactileCorpus) -> None:
    assert len(corpus.pair_first) > 2
    assert np.array_equal(corpus.pair_second, corpus.pair_first + 1)
    assert np.array_equal(corpus.sensor[corpus.pair_first], corpus.sensor[corpus.pair_second])
    assert np.array_equal(corpus.family[corpus.pair_first], corpus.family[corpus.pair_second])
    jump = np.linalg.norm(corpus.pair_offset_delta, axis=1)
    assert (jump[corpus.pair_slip] >= 1.0 - 1e-4).all() and (jump[~corpus.pair_slip] == 0).all()


def test_labels_are_what_the_image_shows_on_a_right_finger() -> None:
    profile = indenter_profile("square", np.random.default_rng(0))
    state = IndenterContact(shape="square", profile=profile, force=0.8, shear_px=(2.0, 1.0), twist_rad=0.1,
                            offset_px=(30.0, -5.0), angle_rad=0.2)
    right = CorpusRenderer(side="right", rng=np.random.default_rng(1))
    shown = right.oriented(state)
    assert shown.offset_px == (-30.0, -5.0) and shown.shear_px == (-2.0, 1.0) and shown.twist_rad == -0.1
    assert isinstance(shown, IndenterContact) and shown.profile is profile
    # Offset +30 px as the left finger means it; the right finger sees it mirrored, on its left half.
    frame = right.render(state, 0).astype(float) - right.background().astype(float)
    energy = np.abs(frame).sum(axis=(0, 2))
    assert energy[: len(energy) // 2].sum() > energy[len(energy) // 2:].sum()


def test_task_shapes_render_as_before() -> None:
    """The corpus renderer only adds a profile hook: a task contact renders byte for byte as the task renderer."""
    state = ContactState(shape="cap", force=0.7, shear_px=(1.0, -0.5), twist_rad=0.05, offset_px=(3.0, 2.0))
    for side in ("left", "right"):
        a = GelSightRenderer(side=side, rng=np.random.default_rng(9), jpeg_quality=None).render(state, 5)
        b = CorpusRenderer(side=side, rng=np.random.default_rng(9), jpeg_quality=None).render(state, 5)
        assert np.array_equal(a, b)


@pytest.mark.parametrize("family", INDENTER_FAMILIES)
def test_indenter_profiles(family: str) -> None:
    rng = np.random.default_rng(2)
    first, second = indenter_profile(family, rng), indenter_profile(family, rng)
    assert first.shape == imprint_profile("cube").shape and first.dtype == np.float32
    assert first.min() >= 0.0 and first.max() == pytest.approx(1.0)
    assert not np.array_equal(first, second)  # random variants
    for shape in CONTACT_SHAPES:  # never a task object's imprint
        assert np.abs(first - imprint_profile(shape)).max() > 0.1


def test_indenter_contact_is_validated() -> None:
    profile = indenter_profile("ring", np.random.default_rng(0))
    with pytest.raises(ConfigError, match="IndenterContact.shape"):
        IndenterContact(shape="cube", profile=profile, force=0.5)
    with pytest.raises(ConfigError, match="profile"):
        IndenterContact(shape="ring", profile=np.zeros((4, 4), np.float32), force=0.5)
    with pytest.raises(ConfigError, match="force"):
        IndenterContact(shape="ring", profile=profile, force=-1.0)
    with pytest.raises(ConfigError, match="unknown indenter"):
        indenter_profile("bulb", np.random.default_rng(0))


def test_export_chain_is_the_exporters() -> None:
    frame = GelSightRenderer(rng=np.random.default_rng(3), jpeg_quality=None).render(
        ContactState(shape="bulb", force=0.9), 1)
    blob = image_to_compressed(frame, "jpeg", 90)
    assert np.array_equal(export_chain(frame, (64, 48), True), image_from_compressed(blob, "jpeg", size=(64, 48)))
    assert np.array_equal(export_chain(frame, (64, 48), False), resize(frame, (64, 48)))


def test_save_load_round_trip(tmp_path, corpus: TactileCorpus) -> None:
    path = corpus.save(tmp_path / "c.npz")
    again = TactileCorpus.load(path, expected=SMALL)
    assert again.config == SMALL and _digest(again) == _digest(corpus)
    with pytest.raises(ConfigError, match="expected"):
        TactileCorpus.load(path, expected=dataclasses.replace(SMALL, seed=9))


@pytest.mark.parametrize("changes, message", [
    ({"sensors": 0}, "sensors"),
    ({"size": (8, 6)}, "size"),
    ({"pair_fraction": 1.5}, "pair_fraction"),
    ({"families": ("sphere", "bulb")}, "families"),
    ({"families": ()}, "families"),
    ({"jpeg_quality": 101}, "jpeg_quality"),
])
def test_config_is_validated(changes: dict, message: str) -> None:
    with pytest.raises(ConfigError, match=message):
        CorpusConfig(**changes)
