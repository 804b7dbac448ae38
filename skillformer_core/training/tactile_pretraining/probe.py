"""Linear probes of frozen features: how well a *linear* read-out decodes a quantity from them.

Regression: ridge regression on standardised features, the penalty chosen on a validation part of the
fitting set (20% of its groups -- sensors or episodes -- so that correlated frames of one group never
sit on both sides), refitted on all of it, scored as R^2 on the test set (0 = predicting the fit set's
mean, 1 = exact; undefined, NaN, when the test target is constant). Classification: multinomial
logistic regression (L-BFGS, L2 penalty chosen the same way), scored as accuracy on the test set,
beside the majority-class rate. Fit and test sets are disjoint by construction in the callers (other
sensors and seeds, or other episodes).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
import torch

__all__ = ["ProbeScore", "pixel_features", "ridge_r2", "logistic_predict", "majority_label", "logistic_accuracy",
           "standardise", "corpus_probes", "task_probes"]

_RIDGE_GRID = (1e-3, 1e-2, 1e-1, 1.0, 10.0, 100.0, 1000.0)
_LOGISTIC_GRID = (1e-4, 1e-3, 1e-2)


@dataclass(frozen=True)
class ProbeScore:
    """A probe's test score (R^2 or accuracy), its chance level (0 or the majority rate) and set sizes."""

    score: float
    chance: float
    n_fit: int
    n_test: int
    #: Regression only: the test target's standard deviation (mean over its columns), for scale.
    target_std: float = float("nan")


def pixel_features(frames: np.ndarray, backgrounds: np.ndarray | None = None,
                   size: tuple[int, int] = (16, 12)) -> np.ndarray:
    """The no-encoder baseline: uint8 ``frames (N, H, W, 3)`` (minus ``backgrounds``, same shape, when
    given) area-averaged to ``size`` (W, H), flattened: ``(N, size[0] * size[1] * 3)`` float32."""
    out = np.zeros((len(frames), size[1], size[0], 3), np.float32)  # (N, h, w, 3)
    for i in range(len(frames)):  # one frame at a time: no float copy of the whole batch
        image = frames[i].astype(np.float32)
        if backgrounds is not None:
            image -= backgrounds[i]
        out[i] = cv2.resize(image, size, interpolation=cv2.INTER_AREA)
    return out.reshape(len(frames), -1)


def standardise(fit: np.ndarray, test: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    mean, std = fit.mean(0, keepdims=True), fit.std(0, keepdims=True) + 1e-6
    return (fit - mean) / std, (test - mean) / std


def _ridge(x: np.ndarray, y: np.ndarray, lam: float) -> tuple[np.ndarray, np.ndarray]:
    xm, ym = x.mean(0), y.mean(0)
    xc, yc = x - xm, y - ym
    w = np.linalg.solve(xc.T @ xc + lam * len(x) * np.eye(x.shape[1]), xc.T @ yc)
    return w, ym - xm @ w


def _r2(y: np.ndarray, pred: np.ndarray, reference_mean: np.ndarray) -> float:
    ss_res = ((y - pred) ** 2).sum(0)
    ss_tot = ((y - y.mean(0)) ** 2).sum(0)
    if (ss_tot <= 1e-9 * len(y)).any():  # a constant target: R^2 says nothing
        return float("nan")
    ss_ref = ((y - reference_mean) ** 2).sum(0)
    return float(np.mean(1.0 - ss_res / ss_ref))


def _split(n: int, seed: int, groups: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """(fit, validation) indices: 80/20 of the frames, or of the groups when given."""
    rng = np.random.default_rng(seed)
    if groups is None or len(np.unique(groups)) < 3:
        order = rng.permutation(n)
        cut = max(1, int(0.8 * n))
        return order[:cut], order[cut:]
    unique = rng.permutation(np.unique(groups))
    held = np.isin(groups, unique[: max(1, len(unique) // 5)])
    return np.flatnonzero(~held), np.flatnonzero(held)


def ridge_r2(x_fit: np.ndarray, y_fit: np.ndarray, x_test: np.ndarray, y_test: np.ndarray,
             seed: int = 0, groups: np.ndarray | None = None) -> ProbeScore:
    """Test R^2 of a ridge regression (averaged over the columns of ``y``)."""
    x_fit, x_test = standardise(x_fit.astype(np.float64), x_test.astype(np.float64))
    y_fit = y_fit.reshape(len(y_fit), -1).astype(np.float64)
    y_test = y_test.reshape(len(y_test), -1).astype(np.float64)
    inner, val = _split(len(x_fit), seed, groups)

    def validation_r2(lam: float) -> float:
        w, b = _ridge(x_fit[inner], y_fit[inner], lam)
        score = _r2(y_fit[val], x_fit[val] @ w + b, y_fit[inner].mean(0))
        return -np.inf if np.isnan(score) else score

    best = max(_RIDGE_GRID, key=validation_r2)
    w, b = _ridge(x_fit, y_fit, best)
    return ProbeScore(_r2(y_test, x_test @ w + b, y_fit.mean(0)), 0.0, len(x_fit), len(x_test),
                      float(y_test.std(0).mean()) if len(y_test) else float("nan"))


def _logistic(x: np.ndarray, y: np.ndarray, classes: int, l2: float) -> torch.nn.Linear:
    torch.manual_seed(0)
    model = torch.nn.Linear(x.shape[1], classes).double()
    xt, yt = torch.from_numpy(x), torch.from_numpy(y)
    optimizer = torch.optim.LBFGS(model.parameters(), lr=1.0, max_iter=200, line_search_fn="strong_wolfe")

    def closure() -> torch.Tensor:
        optimizer.zero_grad()
        loss = torch.nn.functional.cross_entropy(model(xt), yt) + l2 * model.weight.pow(2).sum()
        loss.backward()
        return loss

    optimizer.step(closure)
    return model


@torch.no_grad()
def _accuracy(model: torch.nn.Linear, x: np.ndarray, y: np.ndarray) -> float:
    return float((model(torch.from_numpy(x)).argmax(1).numpy() == y).mean()) if len(y) else float("nan")


def logistic_predict(x_fit: np.ndarray, y_fit: np.ndarray, x_test: np.ndarray, seed: int = 0,
                     groups: np.ndarray | None = None) -> np.ndarray:
    """Labels (values of ``y_fit``) that a multinomial logistic regression fit on ``(x_fit, y_fit)``
    predicts for ``x_test``; the L2 penalty is chosen on a validation part of the fit set (its groups)."""
    x_fit, x_test = standardise(x_fit.astype(np.float64), x_test.astype(np.float64))
    labels = np.unique(y_fit)
    yf = np.searchsorted(labels, y_fit).astype(np.int64)  # label values -> class indices 0..C-1
    inner, val = _split(len(x_fit), seed, groups)
    best = max(_LOGISTIC_GRID, key=lambda l2: _accuracy(_logistic(x_fit[inner], yf[inner], len(labels), l2),
                                                        x_fit[val], yf[val]))
    model = _logistic(x_fit, yf, len(labels), best)
    with torch.no_grad():
        classes = model(torch.from_numpy(x_test)).argmax(1).numpy() if len(x_test) else np.zeros(0, np.int64)
    return labels[classes]


def majority_label(y_fit: np.ndarray) -> int:
    """The most frequent label of ``y_fit`` (the smallest of tied ones)."""
    labels, counts = np.unique(y_fit, return_counts=True)
    return int(labels[int(counts.argmax())])


def logistic_accuracy(x_fit: np.ndarray, y_fit: np.ndarray, x_test: np.ndarray, y_test: np.ndarray,
                      seed: int = 0, groups: np.ndarray | None = None) -> ProbeScore:
    """Test accuracy of a multinomial logistic regression; chance = the fit set's majority class on test."""
    predicted = logistic_predict(x_fit, y_fit, x_test, seed, groups)
    accuracy = float((predicted == y_test).mean()) if len(y_test) else float("nan")
    chance = float((y_test == majority_label(y_fit)).mean()) if len(y_test) else float("nan")
    return ProbeScore(accuracy, chance, len(x_fit), len(x_test))


# ------------------------------------------------------------------------------------- probe suites
def _regressions(fit_x: np.ndarray, test_x: np.ndarray, fit: dict, test: dict, mask_fit: np.ndarray,
                 mask_test: np.ndarray, groups: np.ndarray) -> dict[str, ProbeScore]:
    return {name: ridge_r2(fit_x[mask_fit], fit[name][mask_fit], test_x[mask_test], test[name][mask_test],
                           groups=groups[mask_fit])
            for name in ("force", "shear", "twist", "offset")}


def corpus_probes(fit_x: np.ndarray, fit_corpus, test_x: np.ndarray, test_corpus) -> dict[str, ProbeScore]:
    """Probes on two corpora (fit on one, test on the other): contact (all frames); force, shear (x and y),
    twist, offset and the indenter family on contact frames; slip vs stick and the contact-point jump
    from the feature difference of each temporal pair. Validation groups: the fit corpus's sensors."""
    labels = [{"force": c.force, "shear": c.shear, "twist": c.twist, "offset": c.offset} for c in (fit_corpus, test_corpus)]
    groups = fit_corpus.sensor
    contact_fit, contact_test = fit_corpus.contact, test_corpus.contact
    out = {"contact": logistic_accuracy(fit_x, contact_fit.astype(np.int64), test_x, contact_test.astype(np.int64),
                                        groups=groups)}
    out.update(_regressions(fit_x, test_x, labels[0], labels[1], contact_fit, contact_test, groups))
    out["family"] = logistic_accuracy(fit_x[contact_fit], fit_corpus.family[contact_fit], test_x[contact_test],
                                      test_corpus.family[contact_test], groups=groups[contact_fit])
    d_fit = fit_x[fit_corpus.pair_second] - fit_x[fit_corpus.pair_first]
    d_test = test_x[test_corpus.pair_second] - test_x[test_corpus.pair_first]
    pair_groups = groups[fit_corpus.pair_first]
    out["slip"] = logistic_accuracy(d_fit, fit_corpus.pair_slip.astype(np.int64), d_test,
                                    test_corpus.pair_slip.astype(np.int64), groups=pair_groups)
    out["slip_jump"] = ridge_r2(d_fit, fit_corpus.pair_offset_delta, d_test, test_corpus.pair_offset_delta,
                                groups=pair_groups)
    return out


def task_probes(x: np.ndarray, frames, fit_episodes: np.ndarray) -> dict[str, ProbeScore]:
    """Probes on labelled task frames, fit on the episodes ``fit_episodes`` (indices) and tested on the
    others: contact, then force, shear, twist and offset on contact frames, and the contact shape when the
    fit episodes hold more than one. Validation groups: episodes."""
    fit = np.isin(frames.episode, fit_episodes)
    test = ~fit
    labels = [{"force": frames.force[m], "shear": frames.shear[m], "twist": frames.twist[m], "offset": frames.offset[m]}
              for m in (fit, test)]
    groups = frames.episode[fit]
    out = {"contact": logistic_accuracy(x[fit], frames.contact[fit].astype(np.int64), x[test],
                                        frames.contact[test].astype(np.int64), groups=groups)}
    out.update(_regressions(x[fit], x[test], labels[0], labels[1], frames.contact[fit], frames.contact[test], groups))
    shapes = np.unique(frames.shape[fit & frames.contact])
    if len(shapes) > 1:
        fm, tm = fit & frames.contact, test & frames.contact
        out["shape"] = logistic_accuracy(x[fm], frames.shape[fm], x[tm], frames.shape[tm], groups=frames.episode[fm])
    return out
