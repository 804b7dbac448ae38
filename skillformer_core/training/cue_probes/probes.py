"""The probe learners and their scores: a logistic probe of a view's fixed features, and a conv probe
that trains the modality's encoder architecture from scratch with a linear head.

Scores: held-out accuracy with a 95% episode-level bootstrap interval, beside chance (the fit set's
majority label, as a rate on the scored set); optionally the same from grouped k-fold cross-validation
over the training episodes (more episodes, tighter intervals).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch
from torch import nn

from ...errors import ConfigError
from ...model.encoders import build_encoder
from ...model.inputs import frames_to_tensor
from ..tactile_pretraining.probe import logistic_predict, majority_label
from .cues import CueSamples
from .views import ModalityFeatures, with_change

__all__ = [
    "bootstrap_interval",
    "ProbeRow",
    "probe_view",
    "CONV_VIEWS",
    "ConvProbeConfig",
    "ConvProbe",
    "conv_probe",
]


def bootstrap_interval(correct: np.ndarray, groups: np.ndarray, draws: int = 2000, level: float = 0.95,
                       seed: int = 0) -> tuple[float, float]:
    """Percentile interval of the accuracy ``mean(correct)`` when whole groups (episodes) are resampled."""
    if correct.size == 0:
        return float("nan"), float("nan")
    unique, index = np.unique(groups, return_inverse=True)
    hits = np.bincount(index, weights=correct.astype(np.float64), minlength=unique.size)  # (G,)
    sizes = np.bincount(index, minlength=unique.size).astype(np.float64)
    counts = np.random.default_rng(seed).multinomial(unique.size, np.full(unique.size, 1.0 / unique.size),
                                                     size=draws)  # (draws, G): how often each group is drawn
    accuracy = (counts @ hits) / np.maximum(counts @ sizes, 1.0)
    tail = (1.0 - level) / 2.0
    return float(np.quantile(accuracy, tail)), float(np.quantile(accuracy, 1.0 - tail))


@dataclass(frozen=True)
class ProbeRow:
    """A view's probe of a cue: accuracy on held-out episodes with its interval, chance, set sizes; and
    (when asked for) the same from cross-validation over the training episodes."""

    cue: str
    view: str
    accuracy: float
    interval: tuple[float, float]
    chance: float
    n_fit: int
    n_test: int
    test_episodes: int
    cv_accuracy: float = float("nan")
    cv_interval: tuple[float, float] = (float("nan"), float("nan"))
    cv_chance: float = float("nan")
    #: "logistic" (a linear probe of fixed features) or "conv" (the encoder trained from scratch).
    learner: str = "logistic"
    #: Held-out confusion counts: ``confusion[i][j]`` samples of label ``labels[i]`` predicted ``labels[j]``.
    labels: tuple[int, ...] = ()
    confusion: tuple[tuple[int, ...], ...] = ()

    def to_dict(self) -> dict[str, Any]:
        def r(x: float) -> float | None:
            return None if math.isnan(x) else round(float(x), 4)

        return {"cue": self.cue, "view": self.view, "learner": self.learner, "accuracy": r(self.accuracy),
                "interval": [r(x) for x in self.interval], "chance": r(self.chance), "n_fit": self.n_fit,
                "n_test": self.n_test, "test_episodes": self.test_episodes, "cv_accuracy": r(self.cv_accuracy),
                "cv_interval": [r(x) for x in self.cv_interval], "cv_chance": r(self.cv_chance),
                "labels": list(self.labels), "confusion": [list(c) for c in self.confusion]}


def _held_out(predicted: np.ndarray, y_test: np.ndarray, test_groups: np.ndarray, y_fit: np.ndarray,
              seed: int) -> dict[str, Any]:
    """The held-out fields of a :class:`ProbeRow` from predictions of the test samples."""
    correct = predicted == y_test
    labels = np.union1d(y_fit, y_test)
    confusion = np.zeros((labels.size, labels.size), np.int64)
    np.add.at(confusion, (np.searchsorted(labels, y_test), np.searchsorted(labels, predicted)), 1)
    nan = float("nan")
    return dict(accuracy=float(correct.mean()) if correct.size else nan,
                interval=bootstrap_interval(correct, test_groups, seed=seed),
                chance=float((y_test == majority_label(y_fit)).mean()) if y_test.size else nan,
                n_fit=int(y_fit.size), n_test=int(y_test.size), test_episodes=int(np.unique(test_groups).size),
                labels=tuple(int(v) for v in labels), confusion=tuple(tuple(int(c) for c in row) for row in confusion))


def _fold_of(groups: np.ndarray, folds: int, seed: int) -> np.ndarray:
    unique = np.random.default_rng(seed).permutation(np.unique(groups))
    fold_of_group = {int(g): i % folds for i, g in enumerate(unique)}
    return np.array([fold_of_group[int(g)] for g in groups], np.int64)


def probe_view(cue: str, view: str, x_fit: np.ndarray, y_fit: np.ndarray, fit_groups: np.ndarray,
               x_test: np.ndarray, y_test: np.ndarray, test_groups: np.ndarray, cv_folds: int = 0,
               seed: int = 0) -> ProbeRow:
    """Logistic probe of ``view``: fit on the fit set, scored on the test set; with ``cv_folds >= 2`` also
    out-of-fold over the fit set's groups (episodes)."""
    predicted = logistic_predict(x_fit, y_fit, x_test, seed, groups=fit_groups)
    row = dict(cue=cue, view=view, **_held_out(predicted, y_test, test_groups, y_fit, seed))
    if cv_folds >= 2:
        fold = _fold_of(fit_groups, cv_folds, seed)
        out_of_fold = np.zeros(y_fit.size, bool)
        chance_hits = np.zeros(y_fit.size, bool)
        for f in range(cv_folds):
            held = fold == f
            if not held.any() or held.all():
                continue
            guess = logistic_predict(x_fit[~held], y_fit[~held], x_fit[held], seed, groups=fit_groups[~held])
            out_of_fold[held] = guess == y_fit[held]
            chance_hits[held] = y_fit[held] == majority_label(y_fit[~held])
        row.update(cv_accuracy=float(out_of_fold.mean()),
                   cv_interval=bootstrap_interval(out_of_fold, fit_groups, seed=seed),
                   cv_chance=float(chance_hits.mean()))
    return ProbeRow(**row)


#: Views the conv probe can take (one modality at a time; it learns its own features).
CONV_VIEWS = ("rgb frame", "rgb window", "tactile frame", "tactile window")


@dataclass(frozen=True)
class ConvProbeConfig:
    """Training of the conv probe: the model's encoder architecture from scratch plus a linear head."""

    #: AdamW steps, each on ``batch_size`` samples drawn with replacement from the fit set.
    steps: int = 300
    batch_size: int = 32
    lr: float = 5e-4
    weight_decay: float = 0.01

    def __post_init__(self) -> None:
        for name in ("steps", "batch_size"):
            if getattr(self, name) < 1:
                raise ConfigError(f"ConvProbeConfig.{name} must be >= 1, got {getattr(self, name)}")
        if not self.lr > 0:
            raise ConfigError(f"ConvProbeConfig.lr must be > 0, got {self.lr}")


class ConvProbe(nn.Module):
    """A frame encoder applied to every frame of each stream's window, the features with their changes
    (:func:`with_change`, as the fixed-feature views), then a linear head to ``classes`` logits."""

    def __init__(self, encoder_config: Any, streams: int, horizon: int, classes: int) -> None:
        super().__init__()
        self.encoder = build_encoder(encoder_config)
        self.head = nn.Linear(streams * (2 * horizon - 1) * self.encoder.feature_dim, classes)

    def forward(self, frames: torch.Tensor, background: torch.Tensor | None = None) -> torch.Tensor:
        """``frames (B, S, H, 3, h, w)``, ``background (B, S, 3, h, w)`` (when the encoder subtracts one)
        -> ``(B, classes)``."""
        b, s, h = frames.shape[:3]
        flat = frames.flatten(0, 2)  # (B * S * H, 3, h, w)
        if background is not None:
            behind = background[:, :, None].expand(b, s, h, *background.shape[2:]).flatten(0, 2)
            features = self.encoder(flat, background=behind)
        else:
            features = self.encoder(flat)  # (B * S * H, F)
        return self.head(with_change(features.view(b * s, h, -1)).view(b, -1))


def _frames_tensor(images: np.ndarray) -> torch.Tensor:
    """uint8 ``(B, ..., h, w, 3)`` -> float ``(B, ..., 3, h, w)`` in [0, 1], as :func:`frames_to_tensor`."""
    lead = images.shape[:-3]
    flat = frames_to_tensor(images.reshape(-1, *images.shape[-3:]), torch.device("cpu"))  # (M, 3, h, w)
    return flat.reshape(*lead, *flat.shape[1:])


def conv_probe(cue: str, view: str, modality: ModalityFeatures, samples: CueSamples, fit: np.ndarray,
               config: ConvProbeConfig = ConvProbeConfig(), seed: int = 0) -> ProbeRow:
    """Train the modality's encoder architecture from scratch with a linear head on the ``fit`` samples'
    frames (the tick's, or its window's when ``view`` ends in "window"), score it on the others."""
    window = view.endswith("window")
    images, backgrounds = modality.images(samples, window)
    labels = np.unique(samples.label[fit])
    y = torch.from_numpy(np.searchsorted(labels, samples.label).astype(np.int64))
    encoder_config = dataclasses.replace(modality.encoder_config, init_weights=None, init_weights_sha256=None,
                                         freeze=False)
    torch.manual_seed(seed)
    model = ConvProbe(encoder_config, images.shape[1], images.shape[2], len(labels))
    optimiser = torch.optim.AdamW(model.parameters(), lr=config.lr, weight_decay=config.weight_decay)
    rng = np.random.default_rng(seed)
    fit_rows, test_rows = np.flatnonzero(fit), np.flatnonzero(~fit)

    def logits(rows: np.ndarray) -> torch.Tensor:
        background = None if backgrounds is None else _frames_tensor(backgrounds[rows])
        return model(_frames_tensor(images[rows]), background)

    model.train()
    for _ in range(config.steps):
        rows = rng.choice(fit_rows, config.batch_size)
        loss = nn.functional.cross_entropy(logits(rows), y[rows])
        optimiser.zero_grad()
        loss.backward()
        optimiser.step()
    model.eval()
    with torch.no_grad():
        chunks = [logits(test_rows[i:i + 64]).argmax(1).numpy() for i in range(0, test_rows.size, 64)]
    predicted = labels[np.concatenate(chunks)] if chunks else np.zeros(0, np.int64)
    held_out = _held_out(predicted, samples.label[test_rows], samples.episode[test_rows], samples.label[fit], seed)
    return ProbeRow(cue=cue, view=view, learner="conv", **held_out)
