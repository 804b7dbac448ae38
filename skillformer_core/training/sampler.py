"""Which (episode, tick, queried skill) triples a training epoch visits (paper, Sec. 3.5).

An *epoch* here is a fixed number of sampled ticks (``samples_per_epoch``), not a pass over every tick:
the episodes are long (25 Hz for 10-25 s) and neighbouring ticks are nearly identical, so a fixed
budget of independently drawn ticks gives the same coverage at a cost that does not grow with the
recording length. Ticks are drawn uniformly over all training ticks (so longer episodes are visited
proportionally more often), unless per-tick sampling weights are given: :func:`terminal_tick_weights`
makes the terminal ticks of discrete and conditional skills (where their target leaves 0, one to a few
ticks per instance) ``terminal_weight`` times as likely as any other tick (``TrainConfig.terminal_weight``;
1, uniform, is the paper's); :func:`threshold_tick_weights` does the same for the ticks where a continuous
skill's target has reached its event threshold (``TrainConfig.continuous_terminal_weight``), and
:func:`post_terminal_tick_weights` for the ticks right after a discrete or conditional skill has ended
(``TrainConfig.post_terminal_weight``).

Skill query rule: with probability ``alpha`` the annotated active skill at the tick is queried (when
no skill is active at that tick, a skill is drawn uniformly from the whole vocabulary); otherwise a
skill drawn uniformly from the *inactive* skills of the task. Pairing the same observation with other
skill queries is what forces the model to read the query (paper: "progress for the queried skill").

Determinism and resumption: an epoch's draws come from a generator seeded by ``(seed, epoch)`` only,
so the draws of any epoch can be regenerated after a restart from the epoch number alone, and every
rank of a distributed run draws the same list before taking its shard.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from ..errors import ConfigError

__all__ = ["TickSamples", "TickSampler", "epoch_rng", "post_terminal_tick_weights", "shard_indices",
           "terminal_tick_weights", "threshold_tick_weights"]


def epoch_rng(seed: int, epoch: int, stream: int = 0) -> np.random.Generator:
    """Generator for ``epoch``'s draws, a pure function of ``(seed, epoch, stream)``.

    ``stream`` separates independent uses within one epoch (tick sampling, augmentation choices) so
    that adding a use never shifts the draws of another.
    """
    return np.random.default_rng(np.random.SeedSequence([int(seed), int(epoch), int(stream)]))


@dataclass(frozen=True)
class TickSamples:
    """A list of training samples: parallel arrays of equal length ``N``.

    With several queries per tick (:meth:`TickSampler.with_queries`), ``queries (N, q)`` are the skills
    each tick is trained on and ``query_weights (N, q)`` (rows summing to 1) weight their squared errors.
    """

    episode: np.ndarray  # (N,) index into the sampler's episode list
    tick: np.ndarray  # (N,) tick within that episode
    skill: np.ndarray  # (N,) queried skill index
    queried_active: np.ndarray  # (N,) bool: the query is the annotated active skill
    queries: np.ndarray | None = None  # (N, q) int64 skills queried at the tick
    query_weights: np.ndarray | None = None  # (N, q) float32 loss weight of each query

    def __len__(self) -> int:
        return int(self.episode.shape[0])

    def take(self, index: np.ndarray | slice) -> "TickSamples":
        multi = {} if self.queries is None or self.query_weights is None else {
            "queries": self.queries[index], "query_weights": self.query_weights[index]}
        return TickSamples(self.episode[index], self.tick[index], self.skill[index], self.queried_active[index],
                           **multi)


def shard_indices(num: int, rank: int, world_size: int) -> np.ndarray:
    """Indices of rank ``rank``'s shard of ``num`` items, as torch's ``DistributedSampler`` (no shuffle).

    The list is padded by wrapping around to a multiple of ``world_size`` so that every rank gets the
    same number of items (and therefore runs the same number of optimizer steps), then strided.
    """
    if world_size < 1 or not 0 <= rank < world_size:
        raise ConfigError(f"rank {rank} is not in [0, world_size={world_size})")
    if num < 1:
        raise ConfigError(f"cannot shard {num} items")
    per_rank = -(-num // world_size)  # ceil
    padded = np.arange(per_rank * world_size, dtype=np.int64) % num
    return padded[rank::world_size]


def _check_weight(weight: object) -> float:
    if not (isinstance(weight, (int, float)) and not isinstance(weight, bool) and math.isfinite(weight)
            and weight > 0):
        raise ConfigError(f"terminal weight must be a finite number > 0, got {weight!r}")
    return float(weight)


def _active_rows(active: np.ndarray, targets: np.ndarray,
                 skills: Sequence[int]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``active`` and ``targets`` as arrays, checked, and the ticks whose active skill is one of ``skills``."""
    active = np.asarray(active, dtype=np.int64)
    targets = np.asarray(targets)
    if targets.ndim != 2 or targets.shape[0] != active.shape[0]:
        raise ConfigError(f"targets must be (T={active.shape[0]}, S), got shape {targets.shape}")
    return active, targets, np.nonzero(np.isin(active, np.asarray(list(skills), dtype=np.int64)))[0]


def threshold_tick_weights(active: np.ndarray, targets: np.ndarray, skills: Sequence[int],
                           thresholds: Sequence[float], weight: float) -> np.ndarray:
    """Sampling weight ``(T,)`` float64 of each tick of one episode: ``weight`` where the active skill is
    one of ``skills`` (the task's continuous skills) and its target is at or above its event threshold
    (``thresholds`` per skill of the task), 1 elsewhere: the ticks where the paper's rule must fire."""
    weight = _check_weight(weight)
    active, targets, rows = _active_rows(active, targets, skills)
    levels = np.asarray(thresholds, dtype=np.float64)
    if levels.shape != (targets.shape[1],):
        raise ConfigError(f"thresholds must be one per skill ({targets.shape[1]}), got shape {levels.shape}")
    out = np.ones(active.shape[0], dtype=np.float64)
    out[rows[targets[rows, active[rows]] >= levels[active[rows]]]] = weight
    return out


def terminal_tick_weights(active: np.ndarray, targets: np.ndarray, terminal_skills: Sequence[int],
                          weight: float) -> np.ndarray:
    """Sampling weight ``(T,)`` float64 of each tick of one episode: ``weight`` where the active skill is
    one of ``terminal_skills`` (the task's discrete and conditional skills) and its target is nonzero
    (its terminal ramp, or a conditional skill's outcome tick), 1 elsewhere.

    ``active (T,)`` is the annotated active skill per tick (-1 none), ``targets (T, S)`` the progress
    targets. The terminal ticks are where a discrete / conditional skill's event is decided, and there
    are only one to a few per instance among hundreds of ticks.
    """
    weight = _check_weight(weight)
    active, targets, rows = _active_rows(active, targets, terminal_skills)
    out = np.ones(active.shape[0], dtype=np.float64)
    out[rows[targets[rows, active[rows]] != 0]] = weight
    return out


def post_terminal_tick_weights(active: np.ndarray, terminal_skills: Sequence[int], weight: float,
                               ticks: int) -> np.ndarray:
    """Sampling weight ``(T,)`` float64 of each tick of one episode: ``weight`` on the ``ticks`` ticks that
    follow the last tick of each instance of one of ``terminal_skills`` (the task's discrete and
    conditional skills; an instance is a run of consecutive ticks with that active skill), 1 elsewhere.

    Those are the ticks right after such a skill ended, where its target holds the outcome and the
    present may look as it did while the skill was under way: only the memory of its event tells them
    apart. The window stops at the episode's end; windows of two instances may overlap (weight once).
    """
    weight = _check_weight(weight)
    if isinstance(ticks, bool) or not isinstance(ticks, (int, np.integer)) or ticks < 1:
        raise ConfigError(f"post-terminal ticks must be an integer >= 1, got {ticks!r}")
    active = np.asarray(active, dtype=np.int64)
    out = np.ones(active.shape[0], dtype=np.float64)
    if active.size < 2:
        return out
    skills = np.asarray(list(terminal_skills), dtype=np.int64)
    ends = np.nonzero(np.isin(active[:-1], skills) & (active[1:] != active[:-1]))[0]
    for end in ends:
        out[end + 1:end + 1 + int(ticks)] = weight
    return out


class TickSampler:
    """Draws training samples over episodes given by their per-tick active-skill arrays.

    ``active[e]`` is episode ``e``'s annotated active skill per tick, ``(T_e,)`` int64, -1 for none;
    ``num_skills`` is the task's vocabulary size. ``weights[e]`` (optional, ``(T_e,)``, >= 0, not all
    zero) are per-tick sampling weights; without them every tick is equally likely.
    """

    def __init__(self, active: Sequence[np.ndarray], num_skills: int, alpha: float,
                 weights: Sequence[np.ndarray] | None = None) -> None:
        if not active:
            raise ConfigError("the sampler needs at least one training episode")
        if isinstance(num_skills, bool) or not isinstance(num_skills, int) or num_skills < 1:
            raise ConfigError(f"num_skills must be an integer >= 1, got {num_skills!r}")
        if not 0.0 <= alpha <= 1.0:
            raise ConfigError(f"alpha must be in [0, 1], got {alpha}")
        lengths = np.array([len(a) for a in active], dtype=np.int64)
        if (lengths < 1).any():
            raise ConfigError(f"episode {int(np.argmin(lengths))} has no ticks")
        for e, a in enumerate(active):
            if a.size and (int(a.min()) < -1 or int(a.max()) >= num_skills):
                raise ConfigError(
                    f"episode {e}: active skill indices must be in [-1, {num_skills}), "
                    f"got range [{int(a.min())}, {int(a.max())}]"
                )
        self.num_skills = num_skills
        self.alpha = float(alpha)
        self.lengths = lengths
        # Tick offsets of each episode in the concatenation of all ticks (for uniform tick draws).
        self._starts = np.concatenate([[0], np.cumsum(lengths)[:-1]]).astype(np.int64)
        self._active = np.concatenate([np.asarray(a, dtype=np.int64) for a in active])  # (sum T,)
        self._cumulative: np.ndarray | None = None
        if weights is not None:
            if len(weights) != len(active):
                raise ConfigError(f"{len(weights)} weight arrays for {len(active)} episodes")
            for e, (w, a) in enumerate(zip(weights, active)):
                w = np.asarray(w)
                if w.shape != (len(a),):
                    raise ConfigError(f"episode {e}: weights must have shape ({len(a)},), got {w.shape}")
                if not np.isfinite(w).all() or (w < 0).any():
                    raise ConfigError(f"episode {e}: weights must be finite and >= 0")
            flat_weights = np.concatenate([np.asarray(w, dtype=np.float64) for w in weights])
            if not flat_weights.sum() > 0:
                raise ConfigError("the sampling weights are all zero")
            self._cumulative = np.cumsum(flat_weights)

    @property
    def total_ticks(self) -> int:
        return int(self.lengths.sum())

    def sample(self, num: int, rng: np.random.Generator) -> TickSamples:
        """``num`` independent draws of (episode, tick, skill) following the alpha rule."""
        if num < 1:
            raise ConfigError(f"number of samples must be >= 1, got {num}")
        if self._cumulative is None:
            flat = rng.integers(0, self.total_ticks, size=num)  # (N,) uniform over all ticks
        else:  # (N,) ticks drawn in proportion to their weights (inverse CDF)
            u = rng.random(num) * self._cumulative[-1]
            flat = np.minimum(np.searchsorted(self._cumulative, u, side="right"), self.total_ticks - 1)
        episode = np.searchsorted(self._starts, flat, side="right") - 1
        tick = flat - self._starts[episode]
        active = self._active[flat]  # (N,)
        query_active = rng.random(num) < self.alpha
        any_skill = rng.integers(0, self.num_skills, size=num)
        if self.num_skills > 1:
            # A uniform draw over the S-1 skills other than `active`: draw from [0, S-1) and step over it.
            other = rng.integers(0, self.num_skills - 1, size=num)
            inactive = other + (other >= active).astype(np.int64)
        else:
            # With a one-skill vocabulary there is no inactive skill: the active one is all there is.
            inactive = np.zeros(num, dtype=np.int64)
        has_active = active >= 0
        skill = np.where(has_active, np.where(query_active, active, inactive), any_skill)
        return TickSamples(
            episode=episode.astype(np.int64),
            tick=tick.astype(np.int64),
            skill=skill.astype(np.int64),
            queried_active=has_active & (skill == active),
        )

    def with_queries(self, samples: TickSamples, queries: int, rng: np.random.Generator) -> TickSamples:
        """``samples`` with ``queries`` skill queries per tick whose weighted loss is the alpha rule's expected loss.

        Ticks with an active skill: the active skill (weight ``alpha``) and ``q - 1`` distinct inactive
        skills drawn uniformly (weight ``(1 - alpha) / (q - 1)`` each); ticks without one: ``q`` distinct
        skills drawn uniformly (weight ``1 / q``), ``q = min(queries, S)``. In expectation over the draw the
        weighted squared error equals that of one query drawn by the alpha rule (:meth:`sample`), and with
        ``queries >= S`` it is that expectation exactly. ``rng`` should be a stream of its own, so that the
        tick draws do not depend on ``queries``.
        """
        if isinstance(queries, bool) or not isinstance(queries, int) or queries < 1:
            raise ConfigError(f"queries per tick must be an integer >= 1, got {queries!r}")
        num, skills = len(samples), self.num_skills
        q = min(queries, skills)
        if q == 1:  # one query per tick: the alpha rule's own draw (not always the active skill)
            return TickSamples(samples.episode, samples.tick, samples.skill, samples.queried_active,
                               queries=samples.skill[:, None].astype(np.int64),
                               query_weights=np.ones((num, 1), dtype=np.float32))
        active = self._active[self._starts[samples.episode] + samples.tick]  # (N,)
        has_active = active >= 0
        # A uniformly random order of the skills per tick, the active one moved to the front.
        keys = rng.random((num, skills))
        keys[np.arange(num)[has_active], active[has_active]] = -1.0
        order = np.argsort(keys, axis=1, kind="stable")[:, :q].astype(np.int64)  # (N, q)
        weights = np.full((num, q), 1.0 / q, dtype=np.float64)
        weights[has_active, 0] = self.alpha
        weights[has_active, 1:] = (1.0 - self.alpha) / (q - 1)
        return TickSamples(samples.episode, samples.tick, samples.skill, samples.queried_active,
                           queries=order, query_weights=weights.astype(np.float32))
