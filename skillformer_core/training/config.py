"""Training configuration: validated dataclasses loaded from YAML with ``base:`` inheritance.

A training YAML names the task, the exported data, the run directory, the model (a ``ModelConfig``
dict of the model package, or ``kind: rewind`` for the ReWiND baseline) and the optimisation
settings. Ablations are a few lines on top of the full model's file::

    # config/train/cpu_lamp_replacement_h2.yaml
    base: cpu_lamp_replacement.yaml         # next to this file, else in config/train/
    model: {tactile_horizon: 2, tactile_stride: 4}

A relative ``base`` is looked up next to the file that names it, then among the shipped configs in
``config/train/``, so a copy of a shipped config elsewhere still finds its ``_base_cpu.yaml``.
:func:`init_config_dict` (``skillformer-train --init-config``) writes a config for a new task and data
folder that needs no base at all. ``base`` files are deep-merged: mappings merge key by key (recursively), every other value (lists
included) is replaced by the overriding file's. Unknown keys are errors naming the key and the file
that holds it; values are validated by the dataclasses below, whose errors name the field and value.
Every such error is a :class:`ConfigError`.

Path defaults: ``data`` is ``data/export/<task name>`` and ``out`` is ``artifacts/runs/<config stem>``
(the stem of the file given on the command line, not of its base), both relative to the working
directory the trainer runs in (the repository root by convention).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

import yaml

from ..errors import ConfigError
from ..tasks import TaskSpec
from ..tasks import resolve_task as _resolve_task

__all__ = [
    "SCHEDULES",
    "CONDITIONAL_TARGETS",
    "PRECISIONS",
    "MODEL_KINDS",
    "EvalConfig",
    "RewindTrainConfig",
    "TrainConfig",
    "TRAIN_CONFIGS_DIR",
    "load_train_config",
    "resolve_config_path",
    "resolve_base",
    "load_config_dict",
    "init_config_dict",
    "DEFAULT_INIT_TEMPLATE",
    "deep_merge",
    "train_config_from_dict",
]

#: Learning-rate schedules after the linear warm-up: constant, or cosine decay to ``min_lr_ratio * lr``.
SCHEDULES = ("constant", "cosine")
#: Directory holding the shipped training configs.
TRAIN_CONFIGS_DIR = Path(__file__).resolve().parents[2] / "config" / "train"
#: Training precision: float32, or bfloat16 autocast of the forward pass.
PRECISIONS = ("auto", "fp32", "bf16")
STAGE2_EVENTS = ("selected", "tracker", "mixed", "annotated")
CONDITIONAL_TARGETS = ("exported", "terminal", "ramp")

#: ``model.kind``: SkillFormer (and its ablations, including FiLM via ``fusion: film``) or ReWiND.
MODEL_KINDS = ("skillformer", "rewind")


def _is_int(value: Any) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def _is_number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


def _check_int(owner: str, name: str, value: Any, minimum: int) -> None:
    if not _is_int(value) or value < minimum:
        raise ConfigError(f"{owner}.{name} must be an integer >= {minimum}, got {value!r}")


def _check_number(owner: str, name: str, value: Any, low: float, high: float = math.inf,
                  low_open: bool = False) -> None:
    ok = _is_number(value) and (value > low if low_open else value >= low) and value <= high
    if not ok:
        interval = f"{'(' if low_open else '['}{low}, {high}]"
        raise ConfigError(f"{owner}.{name} must be a number in {interval}, got {value!r}")


@dataclass(frozen=True)
class EvalConfig:
    """Optional held-out evaluation during training (causal online run, as deployed)."""

    #: Evaluate every this many epochs (and after the last); 0 = never.
    every_epochs: int = 0
    #: Split of the export to evaluate on.
    split: str = "test"
    #: Evaluate at most this many episodes of the split (the first ones in index order); 0 = all.
    max_episodes: int = 0

    def __post_init__(self) -> None:
        _check_int("eval", "every_epochs", self.every_epochs, 0)
        if self.split not in ("train", "test"):
            raise ConfigError(f"eval.split must be 'train' or 'test', got {self.split!r}")
        _check_int("eval", "max_episodes", self.max_episodes, 0)


@dataclass(frozen=True)
class RewindTrainConfig:
    """Clip sampling and augmentation of the ReWiND baseline (used only with ``model.kind: rewind``)."""

    #: Frames per clip (ReWiND: up to 16), in training and as the causal context at evaluation.
    clip_frames: int = 16
    #: Ticks between the frames of a clip (training and ``rewind_predict_episode``): 16 frames 4 ticks
    #: apart span 2.4 s at 25 Hz, about one skill.
    frame_stride: int = 4
    #: Probability that a clip is paired with a mismatched instruction and zero progress (ReWiND: 0.2).
    mismatch_prob: float = 0.2
    #: Probability that a *matched* clip gets a rewound (reversed) segment appended (ReWiND: 0.8); with
    #: the defaults 20% of clips are negatives, 64% rewound, 16% plain.
    rewind_prob: float = 0.8
    #: Frames per batch when the frozen per-frame features are precomputed.
    feature_batch: int = 64

    def __post_init__(self) -> None:
        _check_int("rewind", "clip_frames", self.clip_frames, 2)
        _check_number("rewind", "rewind_prob", self.rewind_prob, 0.0, 1.0)
        _check_number("rewind", "mismatch_prob", self.mismatch_prob, 0.0, 1.0)
        _check_int("rewind", "frame_stride", self.frame_stride, 1)
        _check_int("rewind", "feature_batch", self.feature_batch, 1)


@dataclass(frozen=True)
class TrainConfig:
    """Everything one training run needs; see the field comments for units and the paper's values."""

    #: Name of a built-in task (``config/tasks/<name>.yaml``) or a path to a task YAML.
    task: str
    #: ``model.kind``: "skillformer" or "rewind".
    model_kind: str
    #: The model's config: a ``ModelConfig`` (skillformer) or the ReWiND model's config (rewind).
    model: Any
    #: Export root (``index.json`` + one directory per episode).
    data: Path
    #: Run directory: checkpoints, training state, logs, feature caches.
    out: Path
    #: Samples per optimizer step per process (paper: 45).
    batch_size: int = 32
    #: Warm-up epochs without event memory (event slots present but zero).
    stage1_epochs: int = 4
    #: Epochs with event memory after the first event selection (models without memory keep training
    #: the same way; no events are selected for them).
    stage2_epochs: int = 6
    #: Sampled ticks per epoch (an epoch is a fixed sample budget, see :mod:`.sampler`).
    samples_per_epoch: int = 2048
    #: AdamW base learning rate (paper: 1e-4), for the fusion/projection/heads.
    lr: float = 1e-4
    #: Learning rate of the trainable frame encoders (paper: 1e-5 for the pretrained ones).
    encoder_lr: float = 1e-5
    weight_decay: float = 0.01
    #: Max global gradient norm; 0 disables clipping.
    grad_clip: float = 1.0
    #: Schedule after warm-up: "constant" or "cosine" (to ``min_lr_ratio * lr`` at the last step).
    schedule: str = "constant"
    #: Linear warm-up steps from 0 to the base rates.
    warmup_steps: int = 0
    #: Cosine floor as a fraction of the base rates.
    min_lr_ratio: float = 0.0
    #: Probability of querying the annotated active skill (paper: 0.8).
    alpha: float = 0.8
    #: Skill queries trained per sampled tick. 1 (the paper): one query drawn by the alpha rule, the
    #: active skill with probability alpha, else a uniformly drawn inactive one. q > 1: the active skill
    #: weighted alpha plus q - 1 distinct inactive skills drawn uniformly, weighted (1 - alpha) / (q - 1)
    #: each (q drawn skills at 1 / q where no skill is active) -- in expectation the same loss as the
    #: paper's rule (exactly its expectation once q >= the task's skill count), with less variance: the
    #: finished and future skills, which one query visits on ~(1 - alpha) / (S - 1) of the ticks, are
    #: supervised on many more. Costs q fusion passes per tick; the frame encoders still run once.
    queries_per_tick: int = 1
    #: Sampling weight of the terminal ticks of discrete and conditional skills (where their target leaves
    #: 0: the discrete ramp, the conditional outcome tick) relative to every other tick. 1 (the paper):
    #: ticks drawn uniformly. A conditional skill's outcome is supervised on one tick per instance, ~1% of
    #: the ticks of a blind search, so its outcome is rarely seen in training; > 1 shows it more often
    #: (the loss is then weighted toward those ticks by the same factor).
    terminal_weight: float = 1.0
    #: Sampling weight of the ticks where a continuous skill's target is at or above its event threshold
    #: (0.95: the last ~5% of the skill, one to three ticks per instance) relative to every other tick.
    #: 1 (the paper): uniform. The paper's event rule needs a continuous skill's prediction to reach its
    #: threshold before the skill ends; where the skill's last ticks look alike (a reach slowing to a
    #: stop), the squared error pulls the prediction there toward their mean target, below the
    #: threshold, so the event never fires and the memory never holds the skill. > 1 weights those
    #: ticks more (the loss then by the same factor).
    continuous_terminal_weight: float = 1.0
    #: Sampling weight of the ``post_terminal_ticks`` ticks that follow the end of each discrete or
    #: conditional skill instance (its target held at its outcome, the skill no longer active) relative to
    #: every other tick. 1 (the paper): uniform. After such a skill ends, the present often looks as it did
    #: while the skill was still under way (lamp: the pause after the last twist stroke is the pause between
    #: strokes), so only the retained window of its event says it is done; these are the ticks where the
    #: model learns to hold the outcome from the memory, a few dozen per episode. > 1 draws them more often
    #: (the loss then weighted toward them by the same factor). Where they meet the ticks of the other two
    #: weights, the weights multiply.
    post_terminal_weight: float = 1.0
    #: How many ticks after a discrete / conditional skill's end ``post_terminal_weight`` covers.
    post_terminal_ticks: int = 25
    #: Stage 2: sampling weight of *hard negatives*, relative to every other tick: the ticks where the
    #: annotated active skill is discrete or conditional, its target is still 0, and the current model
    #: (with the memories stage 2 trains it with) already predicts ``|progress| >= hard_negative_level``
    #: for it; found anew every ``event_refresh_every`` epochs from that many epochs into stage 2, with
    #: the events. 1 (the paper): off. ``terminal_weight`` draws a discrete skill's terminal ticks more
    #: often; the ticks that look like them but are not its end (lamp: the end of an earlier twist stroke)
    #: keep their uniform weight, so the squared error settles at a false alarm there (0.3-0.5 on lamp's
    #: earlier strokes). These are the ticks where it does; multiplies with the other weights.
    hard_negative_weight: float = 1.0
    #: The prediction at or beyond which a zero-target tick counts as a hard negative.
    hard_negative_level: float = 0.2
    #: Where the stage-2 memory comes from. "selected" (the paper): the windows the current predictor
    #: itself retains with the annotated active skill (the paper's protocol), re-selected every R epochs.
    #: "tracker": the same, with the active skill followed by the skill tracker from these events, as the
    #: deployed node does (a late event delays every later skill, and the memory holds what it holds
    #: live). "mixed": each episode's memory from one of the two, drawn anew at every refresh, so the
    #: model reads both the memories of the paper's protocol and those it builds as deployed.
    #: "annotated": the windows the event rule would retain
    #: on the annotated targets (teacher forcing; the model learns to read memory even while its own
    #: events are still unreliable; at inference the memory is the model's own events either way).
    stage2_events: str = "selected"
    #: The training targets of conditional skills. "exported": the export's targets as they are (its
    #: ``conditional_targets``; by default the paper's three-valued targets, the outcome on the terminal
    #: tick only). "terminal" / "ramp": recomputed from each episode's annotation at its tick stamps, with
    #: the export's ``ramp_frames``: "ramp" supervises a conditional skill like a discrete one, a ramp to
    #: its outcome over its last ticks, so its event can fire before the skill ends (its window still holds
    #: the cue) instead of ticks after. Only training sees these targets; evaluation scores the exported ones.
    conditional_targets: str = "exported"
    #: The length in ticks of the ramp that training's discrete targets (and conditional ones under
    #: ``conditional_targets: ramp``) climb to their outcome over, up to the skill's end. None: the export's
    #: ``ramp_frames`` (5 by default). The event rule fires on the ramp's first tick at or above the
    #: skill's threshold (0.25), so a ramp of n ticks puts a perfect predictor's event about
    #: ``ceil((1 - 0.25) * n) - 1`` ticks before the end (5: 3 ticks early, 2: 1 tick), and with it the
    #: window the memory keeps. Only training sees these targets; evaluation scores the exported ones.
    ramp_frames: int | None = None
    #: A checkpoint directory whose weights initialise the model before training (every tensor whose name
    #: and shape match; the rest keep their fresh initialisation, and the log names them). With frozen
    #: encoders this trains a new fusion on the encoders of an earlier run from cached features. None = a
    #: fresh model.
    init_from: Path | None = None
    #: Train the frame encoders in the first ``encoder_epochs`` epochs only (0 = in every epoch). After
    #: them the encoders are frozen at their trained weights, every training frame's features are computed
    #: once (cached in ``<out>/features/``), and the remaining epochs train the projections, the fusion and
    #: the head from the cached features: a step then costs the fusion alone, so many more steps fit in the
    #: same wall time. The paper's two stages, alpha sampling, self-selected events and the refresh every
    #: R epochs run unchanged across the switch.
    encoder_epochs: int = 0
    #: R: re-select events every R stage-2 epochs (paper: "every R epochs").
    event_refresh_every: int = 2
    #: Encode the stage-2 memory windows with gradients (True) or without (False: cheaper on CPU; the
    #: encoders still learn from the current windows, and memory tokens are the current encoders' output).
    memory_grad: bool = False
    #: Stage 2: the share of the selected events left out of the memory at each refresh (drawn anew at
    #: every refresh, seeded). 0 (the paper): every selected event is in memory. The online model misses
    #: some events that its own selection on the training episodes finds (a held-out episode is harder),
    #: and with a missed event the memory holds an older window than any training tick showed it; leaving
    #: some out in training shows it those memories too.
    event_dropout: float = 0.0
    #: Stage 2, selected memories (``stage2_events`` selected / tracker / mixed): a selected event more
    #: than this many ticks before the annotated event of the skill instance it fired in (the tick the
    #: event rule finds on that instance's annotated targets) is replaced by the annotated one, at every
    #: refresh. A discrete skill repeated in strokes (twist the bulb) can fire on an earlier stroke; the
    #: window it retains then looks like the true end but is followed by target 0, and the model learns to
    #: hedge on every such window, the true ones included. Training only: at inference the memory is the
    #: model's own events. None (the paper): every selected event as selected.
    event_max_lead: int | None = None
    #: Stage 2, selected memories: event thresholds for the training-time selection only, per skill name
    #: (the others keep the task's). {} (the paper): the task's thresholds, as at inference. A discrete
    #: skill repeated in strokes (twist the bulb) can cross the paper's 0.25 on an earlier stroke's end;
    #: a stricter threshold keeps those windows out of the memories the model trains with (and a late
    #: selection is replaced by nothing worse than the true end's window). Inference always uses the
    #: task's thresholds; the checkpoint stores the task unchanged.
    selection_thresholds: dict[str, float] = field(default_factory=dict)
    seed: int = 0
    #: torch intra-op threads. 1 on the shared 2-core machines (see config/train/README.md "Threads").
    num_threads: int = 1
    #: "auto" (CUDA when available), "cpu" or "cuda".
    device: str = "auto"
    #: "fp32", or "bf16": the training forward under bfloat16 autocast (weights, optimizer state and
    #: the loss stay float32), or "auto": bf16 where the device computes it natively (a CUDA GPU with
    #: bf16, a CPU with AVX512-BF16 / AMX, per oneDNN), fp32 elsewhere. On a CPU with native bf16 the conv
    #: encoders train ~1.7x faster in bf16; on one without, bf16 is emulated and was measured ~16x
    #: *slower* than fp32 (benchmarks/bench_train.py --variant precision=fp32). Inference is unaffected.
    precision: str = "fp32"
    #: Write a checkpoint every this many optimizer steps (also at every epoch end); 0 = epoch ends only.
    checkpoint_every: int = 0
    #: Number of step checkpoints kept in ``<out>/checkpoints`` (older ones are deleted).
    keep_checkpoints: int = 2
    #: Log the running loss every this many steps.
    log_every: int = 10
    #: Show a tqdm progress bar.
    progress_bar: bool = True
    eval: EvalConfig = field(default_factory=EvalConfig)
    rewind: RewindTrainConfig = field(default_factory=RewindTrainConfig)
    #: The YAML file this config came from (informative; None when built from a dict).
    source: str | None = None

    def __post_init__(self) -> None:
        owner = "TrainConfig"
        if not isinstance(self.task, str) or not self.task:
            raise ConfigError(f"{owner}.task must be a task name or path, got {self.task!r}")
        if self.model_kind not in MODEL_KINDS:
            raise ConfigError(f"{owner}.model.kind must be one of {', '.join(MODEL_KINDS)}, got {self.model_kind!r}")
        _check_int(owner, "batch_size", self.batch_size, 1)
        _check_int(owner, "stage1_epochs", self.stage1_epochs, 0)
        _check_int(owner, "stage2_epochs", self.stage2_epochs, 0)
        if self.epochs < 1:
            raise ConfigError(f"{owner}: stage1_epochs + stage2_epochs must be >= 1, got {self.epochs}")
        _check_int(owner, "samples_per_epoch", self.samples_per_epoch, 1)
        if self.samples_per_epoch < self.batch_size:
            raise ConfigError(
                f"{owner}.samples_per_epoch={self.samples_per_epoch} must be >= batch_size={self.batch_size}"
            )
        _check_number(owner, "lr", self.lr, 0.0, 1.0, low_open=True)
        _check_number(owner, "encoder_lr", self.encoder_lr, 0.0, 1.0)
        _check_number(owner, "weight_decay", self.weight_decay, 0.0, 10.0)
        _check_number(owner, "grad_clip", self.grad_clip, 0.0)
        if self.schedule not in SCHEDULES:
            raise ConfigError(f"{owner}.schedule must be one of {', '.join(SCHEDULES)}, got {self.schedule!r}")
        _check_int(owner, "warmup_steps", self.warmup_steps, 0)
        _check_number(owner, "min_lr_ratio", self.min_lr_ratio, 0.0, 1.0)
        _check_number(owner, "alpha", self.alpha, 0.0, 1.0)
        _check_int(owner, "queries_per_tick", self.queries_per_tick, 1)
        _check_number(owner, "terminal_weight", self.terminal_weight, 0.0, 1000.0, low_open=True)
        _check_number(owner, "continuous_terminal_weight", self.continuous_terminal_weight, 0.0, 1000.0,
                      low_open=True)
        _check_number(owner, "post_terminal_weight", self.post_terminal_weight, 0.0, 1000.0, low_open=True)
        _check_int(owner, "post_terminal_ticks", self.post_terminal_ticks, 1)
        _check_number(owner, "hard_negative_weight", self.hard_negative_weight, 0.0, 1000.0, low_open=True)
        _check_number(owner, "hard_negative_level", self.hard_negative_level, 0.0, 1.0, low_open=True)
        _check_number(owner, "event_dropout", self.event_dropout, 0.0, 0.9)
        if self.event_max_lead is not None:
            _check_int(owner, "event_max_lead", self.event_max_lead, 0)
        if not isinstance(self.selection_thresholds, Mapping):
            raise ConfigError(f"{owner}.selection_thresholds must be a mapping of skill name to threshold, "
                              f"got {self.selection_thresholds!r}")
        for name, tau in self.selection_thresholds.items():
            if not isinstance(name, str) or not name:
                raise ConfigError(f"{owner}.selection_thresholds: a skill name must be a non-empty string, got {name!r}")
            _check_number(owner, f"selection_thresholds[{name!r}]", tau, 0.0, 1.0, low_open=True)
        object.__setattr__(self, "selection_thresholds", {str(k): float(v) for k, v in self.selection_thresholds.items()})
        if self.conditional_targets not in CONDITIONAL_TARGETS:
            raise ConfigError(f"{owner}.conditional_targets must be one of {', '.join(CONDITIONAL_TARGETS)}, "
                              f"got {self.conditional_targets!r}")
        if self.ramp_frames is not None:
            _check_int(owner, "ramp_frames", self.ramp_frames, 1)
        if self.stage2_events not in STAGE2_EVENTS:
            raise ConfigError(f"{owner}.stage2_events must be one of {', '.join(STAGE2_EVENTS)}, "
                              f"got {self.stage2_events!r}")
        _check_int(owner, "event_refresh_every", self.event_refresh_every, 1)
        _check_int(owner, "encoder_epochs", self.encoder_epochs, 0)
        if self.encoder_epochs >= self.epochs:
            raise ConfigError(f"{owner}.encoder_epochs={self.encoder_epochs} must be below the {self.epochs} epochs "
                              "(0 trains the encoders in every epoch)")
        if not isinstance(self.memory_grad, bool):
            raise ConfigError(f"{owner}.memory_grad must be a bool, got {self.memory_grad!r}")
        _check_int(owner, "seed", self.seed, 0)
        _check_int(owner, "num_threads", self.num_threads, 1)
        if self.device not in ("auto", "cpu", "cuda"):
            raise ConfigError(f"{owner}.device must be auto, cpu or cuda, got {self.device!r}")
        if self.precision not in PRECISIONS:
            raise ConfigError(f"{owner}.precision must be one of {', '.join(PRECISIONS)}, got {self.precision!r}")
        _check_int(owner, "checkpoint_every", self.checkpoint_every, 0)
        _check_int(owner, "keep_checkpoints", self.keep_checkpoints, 1)
        _check_int(owner, "log_every", self.log_every, 1)
        if not isinstance(self.progress_bar, bool):
            raise ConfigError(f"{owner}.progress_bar must be a bool, got {self.progress_bar!r}")
        if self.init_from is not None:
            if not isinstance(self.init_from, (str, Path)) or not str(self.init_from):
                raise ConfigError(f"{owner}.init_from must be a checkpoint directory or null, got {self.init_from!r}")
            object.__setattr__(self, "init_from", Path(self.init_from))
        object.__setattr__(self, "data", Path(self.data))
        object.__setattr__(self, "out", Path(self.out))

    @property
    def epochs(self) -> int:
        return self.stage1_epochs + self.stage2_epochs

    def load_task(self) -> TaskSpec:
        """The task: a built-in name, or a YAML path (absolute, or relative to the working directory)."""
        return resolve_task(self.task)

    def to_dict(self) -> dict[str, Any]:
        """Plain-data form (YAML/JSON); ``train_config_from_dict`` of it gives an equal config."""
        out: dict[str, Any] = {}
        for f in dataclasses.fields(self):
            if f.name in ("model_kind", "source"):
                continue
            value = getattr(self, f.name)
            if f.name == "model":
                value = {"kind": self.model_kind, **value.to_dict()}
            elif isinstance(value, Path):
                value = str(value)
            elif dataclasses.is_dataclass(value):
                value = dataclasses.asdict(value)
            out[f.name] = value
        return out


def resolve_task(task: str) -> TaskSpec:
    """The config's task: a built-in name or a task YAML path (:func:`skillformer_core.tasks.resolve_task`)."""
    return _resolve_task(task)


# ---------------------------------------------------------------------------------------------------
# YAML loading with inheritance

_TOP_KEYS = {f.name for f in dataclasses.fields(TrainConfig)} - {"model_kind", "source"} | {"base"}
_SECTIONS: dict[str, type] = {"eval": EvalConfig, "rewind": RewindTrainConfig}


def deep_merge(base: Mapping[str, Any], override: Mapping[str, Any]) -> dict[str, Any]:
    """``base`` updated by ``override``: mappings merge recursively, anything else is replaced."""
    out = dict(base)
    for key, value in override.items():
        if isinstance(value, Mapping) and isinstance(out.get(key), Mapping):
            out[key] = deep_merge(out[key], value)
        else:
            out[key] = value
    return out


def _check_keys(data: Mapping[str, Any], source: Path) -> None:
    """Unknown top-level and section keys of one file, named with that file."""
    unknown = sorted(set(data) - _TOP_KEYS)
    if unknown:
        raise ConfigError(
            f"{source}: unknown key(s) {', '.join(map(repr, unknown))}; allowed: {', '.join(sorted(_TOP_KEYS))}"
        )
    for section, cls in _SECTIONS.items():
        if section not in data:
            continue
        value = data[section]
        if not isinstance(value, Mapping):
            raise ConfigError(f"{source}: {section} must be a mapping, got {type(value).__name__}")
        allowed = {f.name for f in dataclasses.fields(cls)}
        bad = sorted(set(value) - allowed)
        if bad:
            raise ConfigError(
                f"{source}: unknown key(s) {', '.join(f'{section}.{k}' for k in bad)}; "
                f"allowed in {section}: {', '.join(sorted(allowed))}"
            )
    if "model" in data and not isinstance(data["model"], Mapping):
        raise ConfigError(f"{source}: model must be a mapping, got {type(data['model']).__name__}")


def load_config_dict(path: str | Path, _chain: tuple[Path, ...] = ()) -> dict[str, Any]:
    """The merged plain dict of ``path`` and its ``base`` chain (keys checked per file); ConfigError for an
    unreadable file, an unknown key or a ``base`` cycle."""
    path = Path(path)
    resolved = path.resolve()
    if resolved in _chain:
        cycle = " -> ".join(str(p) for p in (*_chain, resolved))
        raise ConfigError(f"{path}: base inheritance cycle: {cycle}")
    try:
        data = yaml.safe_load(path.read_text())
    except OSError as exc:
        raise ConfigError(f"Could not read training config {path}: {exc}") from exc
    except yaml.YAMLError as exc:
        raise ConfigError(f"Could not parse training config {path}: {exc}") from exc
    if data is None:
        data = {}
    if not isinstance(data, Mapping):
        raise ConfigError(f"{path}: a training config must be a mapping, got {type(data).__name__}")
    _check_keys(data, path)
    data = dict(data)
    base = data.pop("base", None)
    if base is None:
        return data
    if not isinstance(base, str) or not base:
        raise ConfigError(f"{path}: base must be a file name, got {base!r}")
    return deep_merge(load_config_dict(resolve_base(path, base), (*_chain, resolved)), data)


def resolve_base(including: Path, base: str) -> Path:
    """Where ``base:`` of the file ``including`` points: absolute as given; relative next to ``including``,
    else among the shipped configs (``config/train/``); ConfigError naming both places when in neither."""
    candidate = Path(base)
    if candidate.is_absolute():
        return candidate
    for folder in (including.parent, TRAIN_CONFIGS_DIR):
        if (folder / candidate).is_file():
            return folder / candidate
    raise ConfigError(f"{including}: base {base!r} is neither next to it ({including.parent / candidate}) nor a "
                      f"shipped config ({TRAIN_CONFIGS_DIR / candidate})")


def _parse_model(raw: Mapping[str, Any], source: str) -> tuple[str, Any]:
    values = dict(raw)
    kind = values.pop("kind", "skillformer")
    if kind == "skillformer":
        from ..model.config import ModelConfig

        try:
            return kind, ModelConfig.from_dict(values)
        except (ConfigError, TypeError) as exc:
            raise ConfigError(f"{source}: model: {exc}") from exc
    if kind == "rewind":
        from ..model.rewind import RewindConfig

        try:
            return kind, RewindConfig.from_dict(values)
        except (ConfigError, TypeError) as exc:
            raise ConfigError(f"{source}: model: {exc}") from exc
    raise ConfigError(f"{source}: model.kind must be one of {', '.join(MODEL_KINDS)}, got {kind!r}")


def train_config_from_dict(data: Mapping[str, Any], source: str = "<dict>", stem: str | None = None) -> TrainConfig:
    """Build a :class:`TrainConfig` from a merged plain dict; a ConfigError names ``source``."""
    if not isinstance(data, Mapping):
        raise ConfigError(f"{source}: a training config must be a mapping, got {type(data).__name__}")
    unknown = sorted(set(data) - (_TOP_KEYS - {"base"}))
    if unknown:
        raise ConfigError(f"{source}: unknown key(s) {', '.join(map(repr, unknown))}")
    values = dict(data)
    if "task" not in values:
        raise ConfigError(f"{source}: missing required key 'task'")
    if "model" not in values:
        raise ConfigError(f"{source}: missing required key 'model'")
    if not isinstance(values["model"], Mapping):
        raise ConfigError(f"{source}: model must be a mapping, got {type(values['model']).__name__}")
    values["model_kind"], values["model"] = _parse_model(values["model"], source)
    for section, cls in _SECTIONS.items():
        if section in values:
            raw = values[section]
            if not isinstance(raw, Mapping):
                raise ConfigError(f"{source}: {section} must be a mapping, got {type(raw).__name__}")
            allowed = {f.name for f in dataclasses.fields(cls)}
            bad = sorted(set(raw) - allowed)
            if bad:
                raise ConfigError(f"{source}: unknown key(s) {', '.join(f'{section}.{k}' for k in bad)}")
            try:
                values[section] = cls(**raw)
            except ConfigError as exc:
                raise ConfigError(f"{source}: {exc}") from exc
    task_name = str(values["task"])
    if values.get("data") is None:
        # The task's own name, so that a task given as a path still finds data/export/<name>.
        try:
            task_name = resolve_task(task_name).name
        except ConfigError as exc:
            raise ConfigError(f"{source}: {exc}") from exc
        values["data"] = Path("data/export") / task_name
    if values.get("out") is None:
        if stem is None:
            raise ConfigError(f"{source}: 'out' is required when the config does not come from a file")
        values["out"] = Path("artifacts/runs") / stem
    for key in ("data", "out"):
        if not isinstance(values[key], (str, Path)):
            raise ConfigError(f"{source}: {key} must be a path string, got {values[key]!r}")
    values["source"] = None if source == "<dict>" else source
    try:
        return TrainConfig(**values)
    except ConfigError as exc:
        raise ConfigError(f"{source}: {exc}") from exc


def resolve_config_path(name: str | Path) -> Path:
    """``name`` as a file, or a shipped config named by its stem (``cpu_lamp_replacement``); ConfigError
    listing the shipped configs when it is neither."""
    path = Path(name)
    if path.exists() or path.suffix in (".yaml", ".yml") or len(path.parts) > 1:
        return path
    shipped = TRAIN_CONFIGS_DIR / f"{name}.yaml"
    if shipped.is_file():
        return shipped
    available = sorted(p.stem for p in TRAIN_CONFIGS_DIR.glob("*.yaml") if not p.name.startswith("_"))
    raise ConfigError(f"no training config {str(name)!r}: not a file, and not one of {', '.join(available)}")


#: What ``skillformer-train --init-config`` starts from: the CPU default model and optimisation.
DEFAULT_INIT_TEMPLATE = "_base_cpu_single_run"


def init_config_dict(task: str, data: str | Path, out: str | Path, template: str | Path = DEFAULT_INIT_TEMPLATE,
                     overrides: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """A self-contained training config (no ``base``) for ``task`` on the export ``data``, run into ``out``.

    ``template`` is a training YAML or the stem of a shipped one (default: the CPU default model,
    ``config/train/_base_cpu_single_run.yaml``, the shipped recipe in one run); its whole ``base`` chain is merged in, its own task, data and out are
    replaced, and ``overrides`` are deep-merged last. The task is resolved (a built-in name or a task YAML
    path, relative to the working directory like ``data`` and ``out``) and the model gets at least the
    task's ``memory_slots`` event slots. The result is validated as :func:`load_train_config` would
    (ConfigError; TaskError for the task).
    """
    from ..tasks import resolve_task as resolve

    spec = resolve(task)
    template_path = resolve_config_path(template)
    values = load_config_dict(template_path)
    if overrides:
        _check_keys(overrides, Path("<overrides>"))
        values = deep_merge(values, overrides)
    values = {"task": str(task), "data": str(data), "out": str(out),
              **{k: v for k, v in values.items() if k not in ("task", "data", "out")}}
    model = dict(values.get("model") or {})
    slots = model.get("memory_slots")
    # A model with event memory gets room for the task's K (one without memory, an ablation, stays so).
    if model.get("kind", "skillformer") == "skillformer" and isinstance(slots, int) and 0 < slots < spec.memory_slots:
        model["memory_slots"] = spec.memory_slots
        values["model"] = model
    train_config_from_dict(values, source=f"init-config from {template_path}")  # refuse what would not train
    return values


def load_train_config(path: str | Path, overrides: Mapping[str, Any] | None = None) -> TrainConfig:
    """Load ``path`` (with its ``base`` chain), apply ``overrides`` (deep-merged last) and validate.

    ``path`` may also be the stem of a shipped config (``cpu_lamp_replacement``). Anything invalid is a
    ConfigError naming the file, key or field.
    """
    path = resolve_config_path(path)
    data = load_config_dict(path)
    if overrides:
        _check_keys(overrides, Path("<overrides>"))
        data = deep_merge(data, overrides)
    return train_config_from_dict(data, source=str(path), stem=path.stem)
