"""Progress metrics of the paper's evaluation (Sec. 4, "Evaluation pipeline"), per episode and skill.

Every skill is queried at every tick of a held-out episode, so an episode with ``T`` ticks and ``S``
skills yields ``S`` predicted curves ``p_hat (T,)`` to compare with their targets ``p (T,)``. For each
(episode, skill) pair:

* **MSE** and **MAE**: mean squared / absolute error over all ``T`` ticks (tables print MSE x 1e-3).
* **Pearson r** between ``p_hat`` and ``p`` over the ticks. It is undefined when either curve is
  constant (zero variance: e.g. a skill that was never executed has an all-zero target, or a model that
  outputs one value); the pair then gets ``NaN`` and is left out of every mean. The test is exact
  (``max == min``), computed in float64. A prediction that is *nearly* constant (population std below
  :data:`NEAR_CONSTANT_STD` = 1e-3 progress units over the episode) while its target moves is flagged
  ``near_constant`` and its Pearson r is left out too: a correlation of a curve that barely moves measures its noise, not
  the model (a model whose output is stuck at one value can show r = 0.58 from a 2e-4 wiggle).
* **Delay@0.9**: ``|t_hat - t|`` where ``t`` is the first tick with ``|p| >= 0.9`` and ``t_hat`` the first
  tick with ``|p_hat| >= 0.9``, in ticks and in seconds (ticks divided by the episode's tick rate,
  ``(T - 1) / (last stamp - first stamp)``). Absolute values, so a failed conditional skill (target -1)
  counts as crossing; the sign itself is judged by MSE.

  - The target crosses but the prediction never does: the delay is censored at the episode end,
    ``T - t`` (one more than the last tick index minus ``t``, so a never-detected event always costs more
    than one detected at the last tick), and the pair is flagged ``delay_censored``.
  - The target never crosses (the skill was not executed, or did not complete): the delay is undefined
    (``NaN``, excluded from the means). If the prediction crosses anyway, the pair is flagged
    ``false_detection``; aggregates report the *false detection rate* = false detections / pairs whose
    target never crosses.

Aggregation (:func:`aggregate`), as in the paper's tables: per skill, mean +- std over the episodes in
which the metric is defined; per task, "Overall" = mean +- std over all defined (episode, skill) pairs;
across tasks (:func:`summarize_pairs` over the union of pairs), the same. The std is the population
standard deviation (``ddof=0``); a metric defined for no pair is ``NaN +- NaN`` with count 0.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from typing import Any, Iterable, Mapping, Sequence

import numpy as np

from ..errors import ConfigError

__all__ = [
    "PHASES",
    "error_by_phase",
    "tracker_agrees",
    "switch_lags",
    "DELAY_THRESHOLD",
    "METRIC_NAMES",
    "NEAR_CONSTANT_STD",
    "SkillMetrics",
    "Summary",
    "Aggregate",
    "first_crossing",
    "pearson_r",
    "tick_rate_hz",
    "skill_metrics",
    "episode_metrics",
    "summarize",
    "summarize_pairs",
    "aggregate",
]

#: Progress level whose first crossing defines Delay@0.9.
DELAY_THRESHOLD = 0.9
#: The scalar metrics of a pair, in table order.
METRIC_NAMES = ("delay_ticks", "delay_s", "mse", "mae", "pearson_r")
#: A predicted curve whose population std over the episode is below this (progress units) is flagged
#: ``near_constant`` and gets no Pearson r.
NEAR_CONSTANT_STD = 1e-3


@dataclass(frozen=True)
class SkillMetrics:
    """Metrics of one skill's predicted curve over one episode."""

    skill: str
    num_ticks: int
    mse: float
    mae: float
    pearson_r: float  # NaN when undefined (constant target or prediction)
    target_cross_tick: int | None  # first tick with |p| >= threshold
    predicted_cross_tick: int | None  # first tick with |p_hat| >= threshold
    delay_ticks: float  # NaN when undefined (target never crosses)
    delay_s: float
    delay_censored: bool  # target crossed, prediction never did: delay = T - target_cross_tick
    false_detection: bool  # target never crossed, prediction did
    prediction_std: float = math.nan  # population std of the predicted curve over the episode
    near_constant: bool = False  # prediction_std < NEAR_CONSTANT_STD, target not constant: r left out

    @property
    def lag_ticks(self) -> int | None:
        """Signed ``t_hat - t`` (positive: detected late); ``None`` unless both curves cross."""
        if self.target_cross_tick is None or self.predicted_cross_tick is None:
            return None
        return self.predicted_cross_tick - self.target_cross_tick

    def value(self, metric: str) -> float:
        if metric not in METRIC_NAMES:
            raise ConfigError(f"unknown metric {metric!r}; known: {', '.join(METRIC_NAMES)}")
        return float(getattr(self, metric))

    def to_dict(self) -> dict[str, Any]:
        out = asdict(self)
        out["lag_ticks"] = self.lag_ticks
        # JSON has no NaN: undefined values are written as null.
        return {k: (None if isinstance(v, float) and math.isnan(v) else v) for k, v in out.items()}


@dataclass(frozen=True)
class Summary:
    """mean +- std over ``count`` defined values (NaN, NaN, 0 when none is defined)."""

    mean: float
    std: float
    count: int

    def format(self, scale: float = 1.0, digits: int = 3) -> str:
        if self.count == 0:
            return "--"
        return f"{self.mean * scale:.{digits}f} ± {self.std * scale:.{digits}f}"

    def to_dict(self) -> dict[str, Any]:
        nan = math.isnan
        return {
            "mean": None if nan(self.mean) else self.mean,
            "std": None if nan(self.std) else self.std,
            "count": self.count,
        }


@dataclass(frozen=True)
class Aggregate:
    """Per-skill and overall summaries of one task's (episode, skill) pairs."""

    skill_names: tuple[str, ...]
    per_skill: dict[str, dict[str, Summary]]
    overall: dict[str, Summary]
    false_detection_rate: dict[str, float]  # per skill, NaN when every episode executed it
    overall_false_detection_rate: float
    censored: dict[str, int] = field(default_factory=dict)  # per skill, censored delays
    overall_censored: int = 0

    def to_dict(self) -> dict[str, Any]:
        def rate(value: float) -> float | None:
            return None if math.isnan(value) else value

        return {
            "per_skill": {
                skill: {metric: s.to_dict() for metric, s in metrics.items()}
                for skill, metrics in self.per_skill.items()
            },
            "overall": {metric: s.to_dict() for metric, s in self.overall.items()},
            "false_detection_rate": {k: rate(v) for k, v in self.false_detection_rate.items()},
            "overall_false_detection_rate": rate(self.overall_false_detection_rate),
            "censored": dict(self.censored),
            "overall_censored": self.overall_censored,
        }


def _as_curve(values: np.ndarray, name: str) -> np.ndarray:
    array = np.asarray(values, dtype=np.float64)
    if array.ndim != 1:
        raise ConfigError(f"{name} must be a 1-D curve, got shape {array.shape}")
    if array.size and not np.isfinite(array).all():
        raise ConfigError(f"{name} contains NaN or infinite values")
    return array


def first_crossing(values: np.ndarray, threshold: float = DELAY_THRESHOLD) -> int | None:
    """First index with ``|values| >= threshold``, ``None`` if there is none."""
    hits = np.flatnonzero(np.abs(_as_curve(values, "values")) >= threshold)
    return int(hits[0]) if hits.size else None


def pearson_r(prediction: np.ndarray, target: np.ndarray) -> float:
    """Pearson correlation in float64; ``NaN`` when either curve is constant (or shorter than 2)."""
    x = _as_curve(prediction, "prediction")
    y = _as_curve(target, "target")
    if x.shape != y.shape:
        raise ConfigError(f"prediction shape {x.shape} != target shape {y.shape}")
    if x.size < 2 or x.max() == x.min() or y.max() == y.min():
        return math.nan
    xc = x - x.mean()
    yc = y - y.mean()
    r = float(np.dot(xc, yc) / math.sqrt(float(np.dot(xc, xc)) * float(np.dot(yc, yc))))
    return max(-1.0, min(1.0, r))  # clip the last-ulp overshoot of a perfect fit


def tick_rate_hz(tick_stamps_ns: np.ndarray) -> float:
    """Mean tick rate of an episode from its tick stamps; ``NaN`` with fewer than two ticks."""
    stamps = np.asarray(tick_stamps_ns, dtype=np.int64)
    if stamps.ndim != 1:
        raise ConfigError(f"tick stamps must be 1-D, got shape {stamps.shape}")
    if stamps.size < 2:
        return math.nan
    span_ns = int(stamps[-1]) - int(stamps[0])
    if span_ns <= 0:
        raise ConfigError(f"tick stamps must increase; first {int(stamps[0])}, last {int(stamps[-1])}")
    return (stamps.size - 1) * 1e9 / span_ns


def skill_metrics(
    prediction: np.ndarray,
    target: np.ndarray,
    skill: str,
    rate_hz: float,
    threshold: float = DELAY_THRESHOLD,
) -> SkillMetrics:
    """Metrics of one (episode, skill) pair; ``rate_hz`` converts the delay to seconds."""
    p_hat = _as_curve(prediction, f"prediction of {skill!r}")
    p = _as_curve(target, f"target of {skill!r}")
    if p_hat.shape != p.shape:
        raise ConfigError(f"skill {skill!r}: prediction shape {p_hat.shape} != target shape {p.shape}")
    if p.size == 0:
        raise ConfigError(f"skill {skill!r}: empty episode (0 ticks)")
    if not 0.0 < threshold <= 1.0:
        raise ConfigError(f"threshold must be in (0, 1], got {threshold}")
    num_ticks = int(p.size)
    error = p_hat - p
    t_target = first_crossing(p, threshold)
    t_pred = first_crossing(p_hat, threshold)
    censored = False
    if t_target is None:
        delay = math.nan
    elif t_pred is None:
        delay = float(num_ticks - t_target)
        censored = True
    else:
        delay = float(abs(t_pred - t_target))
    delay_s = delay / rate_hz if rate_hz and not math.isnan(rate_hz) else math.nan
    spread = float(p_hat.std())
    # Only where the target moves: a flat prediction of a flat target (a skill never executed) is right.
    near_constant = spread < NEAR_CONSTANT_STD and bool(p.max() != p.min())
    return SkillMetrics(
        skill=skill,
        num_ticks=num_ticks,
        mse=float(np.mean(error * error)),
        mae=float(np.mean(np.abs(error))),
        pearson_r=math.nan if near_constant else pearson_r(p_hat, p),
        target_cross_tick=t_target,
        predicted_cross_tick=t_pred,
        delay_ticks=delay,
        delay_s=delay_s,
        delay_censored=censored,
        false_detection=t_target is None and t_pred is not None,
        prediction_std=spread,
        near_constant=near_constant,
    )


def episode_metrics(
    progress: np.ndarray,
    targets: np.ndarray,
    skill_names: Sequence[str],
    tick_stamps_ns: np.ndarray | None = None,
    rate_hz: float | None = None,
    threshold: float = DELAY_THRESHOLD,
) -> dict[str, SkillMetrics]:
    """Metrics of every skill of one episode: ``progress`` and ``targets`` are ``(T, S)``.

    The tick rate comes from ``rate_hz`` or, if not given, from ``tick_stamps_ns``.
    """
    p_hat = np.asarray(progress)
    p = np.asarray(targets)
    if p_hat.ndim != 2 or p_hat.shape != p.shape:
        raise ConfigError(f"progress shape {p_hat.shape} and targets shape {p.shape} must be equal (T, S)")
    if p.shape[1] != len(skill_names):
        raise ConfigError(f"targets have {p.shape[1]} skills, skill_names has {len(skill_names)}")
    if rate_hz is None:
        rate_hz = tick_rate_hz(tick_stamps_ns) if tick_stamps_ns is not None else math.nan
    return {
        name: skill_metrics(p_hat[:, s], p[:, s], name, rate_hz, threshold)
        for s, name in enumerate(skill_names)
    }


def summarize(values: Iterable[float]) -> Summary:
    """mean +- population std of the finite values (NaN marks an undefined metric)."""
    array = np.asarray([v for v in values if v is not None], dtype=np.float64)
    array = array[~np.isnan(array)]
    if array.size == 0:
        return Summary(math.nan, math.nan, 0)
    return Summary(float(array.mean()), float(array.std()), int(array.size))


def _rate(flags: Sequence[bool]) -> float:
    return float(np.mean(flags)) if flags else math.nan


def summarize_pairs(pairs: Sequence[SkillMetrics]) -> tuple[dict[str, Summary], float, int]:
    """Summaries over a flat list of (episode, skill) pairs, the false detection rate and censored count."""
    summaries = {metric: summarize(p.value(metric) for p in pairs) for metric in METRIC_NAMES}
    not_executed = [p.false_detection for p in pairs if p.target_cross_tick is None]
    return summaries, _rate(not_executed), sum(p.delay_censored for p in pairs)


def aggregate(
    per_episode: Sequence[Mapping[str, SkillMetrics]], skill_names: Sequence[str]
) -> Aggregate:
    """Per-skill mean +- std over episodes and the task's Overall over all (episode, skill) pairs."""
    skill_names = tuple(skill_names)
    per_skill: dict[str, dict[str, Summary]] = {}
    fdr: dict[str, float] = {}
    censored: dict[str, int] = {}
    for name in skill_names:
        pairs = [episode[name] for episode in per_episode if name in episode]
        per_skill[name], fdr[name], censored[name] = summarize_pairs(pairs)
    all_pairs = [episode[name] for episode in per_episode for name in skill_names if name in episode]
    overall, overall_fdr, overall_censored = summarize_pairs(all_pairs)
    return Aggregate(
        skill_names=skill_names,
        per_skill=per_skill,
        overall=overall,
        false_detection_rate=fdr,
        overall_false_detection_rate=overall_fdr,
        censored=censored,
        overall_censored=overall_censored,
    )


#: Phases of a skill within an episode, relative to its annotated instance: before it starts, while it
#: is the annotated active skill, after it ended; a skill the episode never executes is all "unexecuted".
PHASES = ("before", "active", "after", "unexecuted")


def error_by_phase(progress: np.ndarray, targets: np.ndarray, annotated_active: np.ndarray) -> np.ndarray:
    """Summed squared error ``(S, 4)`` of each skill in each of :data:`PHASES` over one episode.

    ``progress`` / ``targets`` are ``(T, S)``, ``annotated_active (T,)`` the annotated active skill per
    tick (-1 none). A tick between the skill's first and last active tick that belongs to no other
    phase counts as "active". Summing over episodes and dividing by the total ``T * S`` gives each
    phase's share of the pooled MSE: where a model's error is (a finished skill not held at its
    outcome, a late end, a premature rise) rather than how large it is.
    """
    p_hat = np.asarray(progress, dtype=np.float64)
    p = np.asarray(targets, dtype=np.float64)
    active = np.asarray(annotated_active)
    if p_hat.ndim != 2 or p_hat.shape != p.shape:
        raise ConfigError(f"progress shape {p_hat.shape} and targets shape {p.shape} must be equal (T, S)")
    if active.shape != (p.shape[0],):
        raise ConfigError(f"annotated_active shape {active.shape} must be ({p.shape[0]},)")
    squared = (p_hat - p) ** 2
    out = np.zeros((p.shape[1], len(PHASES)), dtype=np.float64)
    ticks = np.arange(p.shape[0])
    for s in range(p.shape[1]):
        on = np.nonzero(active == s)[0]
        if on.size == 0:
            out[s, 3] = squared[:, s].sum()
            continue
        first, last = on[0], on[-1]
        out[s, 0] = squared[ticks < first, s].sum()
        out[s, 1] = squared[(ticks >= first) & (ticks <= last), s].sum()
        out[s, 2] = squared[ticks > last, s].sum()
    return out


def tracker_agrees(active: np.ndarray, annotated_active: np.ndarray) -> np.ndarray:
    """Per tick, whether an estimator's active skill agrees with the annotation: what agreement scores.

    ``active`` and ``annotated_active`` are ``(T,)`` skill indices (-1 none). While a skill is executed,
    only that skill agrees. On a tick where none is executed (before the first instance, in a gap
    between two, after the last) both "none" and the *next* skill to be executed agree: a tracker has
    no "not yet started" state -- it holds the task's first skill from the first tick and, after an
    event, the successor before it starts -- while the annotated protocol shows none. So a tracker that
    switches exactly at every annotated end, and the annotation itself, both score 1.0.
    """
    estimated = np.asarray(active)
    annotated = np.asarray(annotated_active)
    if estimated.ndim != 1 or estimated.shape != annotated.shape:
        raise ConfigError(f"active shape {estimated.shape} and annotated_active shape {annotated.shape} must "
                          "be equal (T,)")
    upcoming = np.full(annotated.shape, -1, dtype=np.int64)
    following = -1
    for t in range(annotated.shape[0] - 1, -1, -1):
        if annotated[t] >= 0:
            following = int(annotated[t])
        upcoming[t] = following
    idle = annotated < 0
    return (estimated == annotated) | (idle & (estimated == upcoming))


def switch_lags(event_ticks: Sequence[Sequence[int]], annotated_active: np.ndarray) -> list[list[int | None]]:
    """Per skill and annotated instance, how many ticks after the instance's last annotated tick the
    estimator's event for that skill came (``None``: no event for it): what agreement loses at each boundary.

    ``event_ticks[s]`` are the ticks of skill ``s``'s events in order (a revision of an outcome is not a
    second event of the skill: leave it out), ``annotated_active`` the ``(T,)`` annotated skill indices (-1
    none). An instance is a maximal run of ``s`` in the annotation; the ``k``-th instance takes the ``k``-th
    event. An event on the instance's last tick scores 0: the tracker holds the successor from the next tick,
    as the annotation does; negative is early.
    """
    annotated = np.asarray(annotated_active)
    if annotated.ndim != 1:
        raise ConfigError(f"annotated_active must be (T,), got shape {annotated.shape}")
    out: list[list[int | None]] = []
    for s, ticks in enumerate(event_ticks):
        on = (annotated == s).astype(np.int8)
        ends = np.nonzero(np.diff(np.concatenate([on, [0]])) == -1)[0]  # last tick of each run
        out.append([int(ticks[k]) - int(end) if k < len(ticks) else None for k, end in enumerate(ends)])
    return out
