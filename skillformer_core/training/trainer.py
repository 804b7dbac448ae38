"""Training SkillFormer (and its ablations, FiLM included) on exported episodes (paper, Sec. 3.5).

The loop, top to bottom:

- **Samples.** Each epoch draws ``samples_per_epoch`` (episode, tick, queried skill) triples with the
  alpha rule (:mod:`.sampler`); a distributed run shards them like ``DistributedSampler``.
- **Inputs.** For a batch, the current windows of every modality are
  :func:`~skillformer_core.estimator.windows.window_indices` of the tick; each distinct frame is read once from
  the memory-mapped export and encoded once (:mod:`.frames`), the windows are gathers of those tokens.
  Encoders train end to end with the fusion (their learning rate is ``encoder_lr``; frozen encoders
  have no gradients at all).
- **Loss.** MSE between the predicted progress of the queried skill and its annotated target.
- **Stage 1** (``stage1_epochs``, warm-up): the event slots are in the sequence with all-zero features
  (the same zeros an empty online memory gives), so the model learns from the current window alone.
- **Event selection** (start of stage 2, then every ``event_refresh_every`` epochs): the predictor runs
  causally over every training episode with the annotated active skill and its own event memory, and
  the detected event ticks are kept (:mod:`.events`, equal to ``run_episode(active_source="oracle")``).
- **Stage 2**: the memory of a sample at tick t is the LastK of the windows ending at the selected
  event ticks strictly before t (:func:`~skillformer_core.estimator.memory.memory_schedule`, the layout of the
  online memory), encoded by the current encoders -- without gradients unless ``memory_grad`` (the
  encoders still learn from the current windows; this halves the CPU cost of a stage-2 step).
- **Checkpoints**: every ``checkpoint_every`` steps and at every epoch end, atomically, with the
  optimizer state, RNG state and the selected events (:mod:`.run_dir`); ``resume`` continues
  bit-identically (tested). The final model goes to ``<out>/model``.

Models without event memory (``use_memory: false``, FiLM) train the same way with no memory input;
``stage1_epochs`` and ``stage2_epochs`` then only add up to the number of epochs.
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np
import torch
import yaml
from torch import Tensor, nn

from ..recordings.annotations import EpisodeAnnotation, progress_targets
from ..recordings.dataset import EpisodeData, open_dataset
from ..errors import CheckpointError, ConfigError, DatasetError, TrainingError
from ..formats import check_header
from ..estimator.memory import memory_capacity_for, memory_schedule
from ..tasks import ProgressType, TaskSpec
from .config import TrainConfig
from .batches import SkillFormerStep, WindowBatcher
from .distributed import ProcessContext
from ..estimator.batched import SelectedEvent
from .events import annotated_events, select_events
from .feature_cache import FrozenFeatures
from .optim_state import load_optimizer_state, restore_rng_state, rng_state_tensors, save_optimizer_state
from .run_dir import RunDir, atomic_write_text
from .sampler import TickSampler, TickSamples, epoch_rng, shard_indices, terminal_tick_weights

__all__ = [
    "TrainResult",
    "lr_factor",
    "build_param_groups",
    "TrainerBase",
    "SkillFormerTrainer",
    "train",
]

#: Config fields that may change between a run and its resumption (they do not affect the weights).
RESUMABLE_CHANGES = frozenset({"progress_bar", "log_every", "checkpoint_every", "keep_checkpoints", "eval",
                               "num_threads", "device"})
# Parameters that get no weight decay besides biases and norm weights: learned embeddings/tokens.
_NO_DECAY_NAMES = ("rgb_time", "tactile_time", "modality", "segment", "state_token", "first_frame")
_ENCODER_PREFIXES = ("rgb_encoder.", "tactile_encoder.", "image_encoder.")


@dataclass(frozen=True)
class TrainResult:
    """What a call to :meth:`TrainerBase.fit` did."""

    run_dir: Path
    model_dir: Path | None  # the final model (None when stopped early by max_steps)
    global_step: int
    epoch: int
    finished: bool
    last_loss: float | None
    seconds: float


def lr_factor(step: int, total_steps: int, config: TrainConfig) -> float:
    """Multiplier of the base learning rates at optimizer step ``step`` (0-based).

    Linear warm-up over ``warmup_steps`` (from 1/warmup to 1), then constant or cosine decay to
    ``min_lr_ratio`` at the last step.
    """
    warmup = config.warmup_steps
    if step < warmup:
        return (step + 1) / warmup
    if config.schedule == "constant":
        return 1.0
    span = max(1, total_steps - warmup - 1)
    progress = min(1.0, (step - warmup) / span)
    floor = config.min_lr_ratio
    return floor + (1.0 - floor) * 0.5 * (1.0 + math.cos(math.pi * progress))


def resolve_precision(precision: str, device: torch.device) -> str:
    """The training precision ``"fp32"`` / ``"bf16"`` that ``precision`` (``auto`` / fp32 / bf16) means on ``device``.

    ``auto`` picks bf16 only where it is computed natively: a CUDA device that supports it, or a CPU on
    which oneDNN has bf16 kernels (AVX512-BF16 / AMX); elsewhere bf16 is emulated and far slower.
    """
    if precision != "auto":
        return precision
    if device.type == "cuda":
        return "bf16" if torch.cuda.is_bf16_supported() else "fp32"
    try:
        native = bool(torch.ops.mkldnn._is_mkldnn_bf16_supported())
    except (AttributeError, RuntimeError):  # a torch build without oneDNN
        native = False
    return "bf16" if native else "fp32"


def build_param_groups(model: nn.Module, lr: float, encoder_lr: float, weight_decay: float) -> list[dict[str, Any]]:
    """AdamW groups: (encoders | rest) x (decay | no decay); frozen parameters are left out.

    No decay for biases, normalisation weights (1-D) and the learned embedding tables / tokens. Each
    group records its ``base_lr`` so the schedule can scale it.
    """
    groups: dict[tuple[bool, bool], list[nn.Parameter]] = {}
    for name, param in model.named_parameters():
        if not param.requires_grad:
            continue
        encoder = name.startswith(_ENCODER_PREFIXES)
        decay = param.ndim >= 2 and name.rsplit(".", 1)[-1] not in _NO_DECAY_NAMES
        groups.setdefault((encoder, decay), []).append(param)
    out = []
    for (encoder, decay), params in sorted(groups.items()):
        base = encoder_lr if encoder else lr
        out.append({"params": params, "lr": base, "base_lr": base, "weight_decay": weight_decay if decay else 0.0,
                    "group": f"{'encoder' if encoder else 'fusion'}/{'decay' if decay else 'no_decay'}"})
    if not out:
        raise ConfigError("the model has no trainable parameters")
    return out



def _check_episodes(episodes: Sequence[EpisodeData], task: TaskSpec, root: Path, split: str) -> None:
    if not episodes:
        raise DatasetError(f"{root}: no {split!r} episodes in the export")
    for ep in episodes:
        if tuple(ep.skill_names) != task.skill_names:
            raise DatasetError(
                f"{ep.path}: skill names {list(ep.skill_names)} differ from task {task.name!r}'s "
                f"{list(task.skill_names)}"
            )


def training_targets(episode: EpisodeData, task: TaskSpec, conditional: str) -> np.ndarray:
    """``episode``'s targets with conditional skills as ``conditional`` says ("terminal" or "ramp").

    Recomputed from the annotation stored with the episode at its tick stamps, with the export's
    ``ramp_frames``. The export's own setting must reproduce its stored targets exactly (else the task or
    the annotation changed since the export: :class:`DatasetError`), so only the conditional skills differ.
    """
    if conditional not in ("terminal", "ramp"):
        raise ConfigError(f"conditional targets must be 'terminal' or 'ramp', got {conditional!r}")
    try:
        annotation = EpisodeAnnotation.from_dict(episode.meta["annotation"], source=str(episode.path))
        ramp_frames = int(episode.meta["ramp_frames"])
        exported_mode = episode.meta.get("export_config", {}).get("conditional_targets", "terminal")
    except (KeyError, TypeError, ValueError) as exc:
        raise DatasetError(f"{episode.path}: episode.json lacks what recomputing targets needs ({exc})") from exc
    stamps = np.asarray(episode.tick_stamps_ns)
    as_exported = progress_targets(annotation, task, stamps, ramp_frames, conditional_ramp=exported_mode == "ramp")
    if not np.array_equal(as_exported, np.asarray(episode.targets)):
        raise DatasetError(f"{episode.path}: the stored targets differ from the ones its annotation gives "
                           f"(task {task.name!r} or the annotation changed since the export): re-export it")
    if conditional == exported_mode:
        return np.asarray(episode.targets)
    return progress_targets(annotation, task, stamps, ramp_frames, conditional_ramp=conditional == "ramp")


class TrainerBase:
    """The generic loop: epochs of sharded samples, AdamW with the schedule, checkpoints and resume.

    Subclasses provide the model, the samples of an epoch and the loss of a batch; optional hooks run
    at epoch starts (event selection) and ends (evaluation) and add state to checkpoints.
    """

    #: Written into the checkpoint metadata ("skillformer" / "rewind").
    trainer_kind = "base"

    def __init__(
        self,
        config: TrainConfig,
        *,
        skill_embeddings: Any = None,
        context: ProcessContext | None = None,
        log: Callable[[str], None] | None = None,
    ) -> None:
        from ..model.text import SkillEmbeddings, SkillTextEncoder

        self.config = config
        self.context = context or ProcessContext.from_env(config.device)
        self.device = self.context.device
        if log is None:
            from tqdm import tqdm

            # tqdm.write keeps the progress bar intact below the message.
            log = tqdm.write if self.context.is_main else (lambda _message: None)
        self._log = log
        torch.set_num_threads(config.num_threads)
        self.precision = resolve_precision(config.precision, self.device)
        if config.precision == "auto":
            self._log(f"precision auto -> {self.precision} on {self.device}")
        self.task = config.load_task()
        self.run = RunDir(config.out)
        self.episodes: list[EpisodeData] = open_dataset(config.data, "train")
        _check_episodes(self.episodes, self.task, Path(config.data), "train")
        if config.conditional_targets != "exported":
            for ep in self.episodes:
                ep.targets = training_targets(ep, self.task, config.conditional_targets)
        if skill_embeddings is None:
            skill_embeddings = SkillTextEncoder(config.model.text).embed_task(self.task)
        elif isinstance(skill_embeddings, Tensor):
            skill_embeddings = SkillEmbeddings(self.task.name, self.task.skill_names, skill_embeddings)
        self.skill_embeddings: SkillEmbeddings = skill_embeddings
        self.embedding_table = skill_embeddings.for_task(self.task).to(self.device, torch.float32)  # (S, E)
        # Model initialisation is the first consumer of the torch RNG: seeding here makes it reproducible.
        torch.manual_seed(config.seed)
        self.model: nn.Module = self.build_model().to(self.device)
        self.init_source: dict[str, Any] | None = None
        if config.init_from is not None:
            self.init_source = self._initialise_from(config.init_from)
        self.model.train()
        self.param_names = {id(p): n for n, p in self.model.named_parameters()}
        self.optimizer = torch.optim.AdamW(
            build_param_groups(self.model, config.lr, config.encoder_lr, config.weight_decay),
            lr=config.lr, weight_decay=config.weight_decay,
        )
        self.forward_module = self.build_forward_module()
        if self.context.distributed:
            from torch.nn.parallel import DistributedDataParallel

            self.forward_module = DistributedDataParallel(
                self.forward_module,
                device_ids=[self.device.index] if self.device.type == "cuda" else None,
                # Frozen / unused-in-a-stage parameters (e.g. FiLM, empty memory) must not stall the reducer.
                find_unused_parameters=True,
            )
        self.local_samples = len(shard_indices(config.samples_per_epoch, self.context.rank, self.context.world_size))
        self.steps_per_epoch = -(-self.local_samples // config.batch_size)
        self.total_steps = self.steps_per_epoch * config.epochs
        self.global_step = 0
        self.epoch = 0
        self.step_in_epoch = 0
        self.last_loss: float | None = None
        self._last_checkpoint_step = -1

    def _initialise_from(self, path: Path) -> dict[str, Any]:
        """Copy the matching tensors of checkpoint ``path`` into the model (``init_from``); what was copied."""
        from ..model.checkpoint import WEIGHTS_FILE, load_checkpoint, read_checkpoint_config

        loaded = load_checkpoint(path)
        source = loaded.model.state_dict()
        own = self.model.state_dict()
        copied = {k: v for k, v in source.items() if k in own and own[k].shape == v.shape}
        if not copied:
            raise CheckpointError(f"init_from {path}: none of its tensors fits this model")
        left = sorted(set(own) - set(copied))
        self.model.load_state_dict({**own, **{k: v.to(own[k].dtype) for k, v in copied.items()}}, strict=True)
        if left:
            self._log(f"init_from {path}: {len(copied)} tensors copied; {len(left)} keep the weights the model was built with "
                      f"(fresh, or shipped init_weights: {', '.join(left[:6])}{', ...' if len(left) > 6 else ''})")
        files = read_checkpoint_config(path)["files"]
        return {"path": str(path), "weights_sha256": files[WEIGHTS_FILE]["sha256"], "tensors": len(copied),
                "fresh": left}

    # ------------------------------------------------------------------------------ subclass API
    def build_model(self) -> nn.Module:  # pragma: no cover - abstract
        raise NotImplementedError

    def build_forward_module(self) -> nn.Module:
        """The module whose ``forward`` a step calls (what DDP wraps); default: the model."""
        return self.model

    def epoch_samples(self, epoch: int) -> Any:  # pragma: no cover - abstract
        """This rank's samples of ``epoch`` (an object with ``len`` and ``take(slice)``)."""
        raise NotImplementedError

    def loss(self, batch: Any) -> Tensor:  # pragma: no cover - abstract
        raise NotImplementedError

    def on_epoch_start(self, epoch: int) -> None:
        """Hook before the first step of ``epoch`` (also when resuming at that epoch's start)."""

    def on_epoch_end(self, epoch: int) -> dict[str, Any] | None:
        """Hook after ``epoch``'s last step: every ``eval.every_epochs`` epochs and after the last one
        (0 = never), the main process evaluates (:meth:`evaluate`) and returns the metrics to log."""
        every = self.config.eval.every_epochs
        last = epoch == self.config.epochs - 1
        if not every or not ((epoch + 1) % every == 0 or last) or not self.context.is_main:
            return None
        return self.evaluate()

    def evaluate(self) -> dict[str, Any]:
        """Overall metrics (``eval_<metric>``: mean over episodes, None where undefined) of the model on the
        configured split, scored causally as the subclass deploys it (:meth:`overall_metrics`)."""
        episodes = open_dataset(self.config.data, self.config.eval.split)
        if self.config.eval.max_episodes:
            episodes = episodes[: self.config.eval.max_episodes]
        if not episodes:
            return {"eval": "no episodes"}
        started = time.perf_counter()
        try:
            overall = self.overall_metrics(episodes)
        finally:
            self.model.train()
        metrics: dict[str, Any] = {f"eval_{name}": (None if math.isnan(s.mean) else s.mean)
                                   for name, s in overall.items()}
        metrics["eval_episodes"] = len(episodes)
        metrics["eval_seconds"] = time.perf_counter() - started
        self._log(f"eval on {len(episodes)} {self.config.eval.split} episodes: "
                  + ", ".join(f"{k[5:]}={v:.4g}" for k, v in metrics.items()
                              if isinstance(v, float) and k.startswith("eval_") and k != "eval_seconds"))
        return metrics

    def overall_metrics(self, episodes: Sequence[EpisodeData]) -> dict[str, Any]:  # pragma: no cover - abstract
        """Name -> summary (with ``.mean``) over all (episode, skill) pairs of ``episodes``."""
        raise NotImplementedError

    def extra_state(self) -> dict[str, Any]:
        """JSON-able state to checkpoint beyond weights, optimizer and RNG."""
        return {}

    def load_extra_state(self, state: dict[str, Any]) -> None:
        """Inverse of :meth:`extra_state`."""

    def checkpoint_metadata(self) -> dict[str, Any]:
        return {}

    # ------------------------------------------------------------------------------ loop
    def fit(self, resume: bool = False, max_steps: int | None = None) -> TrainResult:
        """Train to the end (or until ``max_steps`` optimizer steps in total, then checkpoint and stop)."""
        started = time.perf_counter()
        if resume:
            self.restore()
        elif self.context.is_main and self.run.latest() is not None:
            raise CheckpointError(
                f"{self.run.checkpoints} already holds checkpoints; resume with --resume, or choose another out"
            )
        if self.context.is_main:
            self.run.create()
            atomic_write_text(self.run.config_path, yaml.safe_dump(self.config.to_dict(), sort_keys=False))
        bar = self._progress_bar()
        window_losses: list[float] = []
        window_start = time.perf_counter()
        try:
            while self.epoch < self.config.epochs:
                epoch = self.epoch
                self.on_epoch_start(epoch)
                samples = self.epoch_samples(epoch)
                batch_size = self.config.batch_size
                while True:
                    i = self.step_in_epoch
                    chunk = samples.take(slice(i * batch_size, (i + 1) * batch_size))
                    factor = lr_factor(self.global_step, self.total_steps, self.config)
                    for group in self.optimizer.param_groups:
                        group["lr"] = group["base_lr"] * factor
                    loss_value = self._step(chunk)
                    self.global_step += 1
                    self.step_in_epoch += 1
                    epoch_done = self.step_in_epoch == self.steps_per_epoch
                    if epoch_done:
                        self.epoch += 1
                        self.step_in_epoch = 0
                    window_losses.append(loss_value)
                    self.last_loss = loss_value
                    if bar is not None:
                        bar.update(1)
                        bar.set_postfix(loss=f"{np.mean(window_losses):.4f}", epoch=epoch, refresh=False)
                    if self.global_step % self.config.log_every == 0 or epoch_done:
                        elapsed = time.perf_counter() - window_start
                        self._log_record({
                            "step": self.global_step, "epoch": epoch, "loss": float(np.mean(window_losses)),
                            "lr": self.config.lr * factor,
                            "steps_per_s": len(window_losses) / elapsed if elapsed > 0 else None,
                        })
                        window_losses, window_start = [], time.perf_counter()
                    stop = max_steps is not None and self.global_step >= max_steps
                    if (self.config.checkpoint_every and self.global_step % self.config.checkpoint_every == 0) \
                            or epoch_done or stop:
                        self.save_checkpoint()
                    if stop:
                        return self._result(started, finished=False)
                    if epoch_done:
                        break
                metrics = self.on_epoch_end(epoch)
                if metrics:
                    self._log_record({"step": self.global_step, "epoch": epoch, **metrics})
        finally:
            if bar is not None:
                bar.close()
        model_dir = None
        if self.context.is_main:
            latest = self.run.latest()
            if latest is None or self._last_checkpoint_step != self.global_step:
                latest = self.save_checkpoint()
            from ..model.checkpoint import save_checkpoint

            save_checkpoint(self.run.model_dir, self.model, {self.task.name: self.skill_embeddings},
                            self._metadata())
            model_dir = self.run.model_dir
            self._log(f"training finished: {self.global_step} steps; model in {model_dir}")
        self.context.barrier()
        return self._result(started, finished=True, model_dir=model_dir)

    def _step(self, chunk: Any) -> float:
        self.optimizer.zero_grad(set_to_none=True)
        with torch.autocast(device_type=self.device.type, dtype=torch.bfloat16,
                            enabled=self.precision == "bf16"):
            loss = self.loss(chunk)
        loss = loss.float()
        if not torch.isfinite(loss):
            raise TrainingError(f"step {self.global_step}: the loss is {loss.item()} (not finite); lower lr or grad_clip?")
        loss.backward()
        if self.config.grad_clip > 0:
            torch.nn.utils.clip_grad_norm_(
                [p for g in self.optimizer.param_groups for p in g["params"]], self.config.grad_clip
            )
        self.optimizer.step()
        return float(loss.detach().item())

    def _result(self, started: float, finished: bool, model_dir: Path | None = None) -> TrainResult:
        return TrainResult(self.run.root, model_dir, self.global_step, self.epoch, finished, self.last_loss,
                           time.perf_counter() - started)

    def _progress_bar(self):
        if not (self.config.progress_bar and self.context.is_main):
            return None
        from tqdm import tqdm

        return tqdm(total=self.total_steps, initial=self.global_step, desc=f"train {self.task.name}",
                    unit="step", dynamic_ncols=True)

    def _log_record(self, record: dict[str, Any]) -> None:
        if self.context.is_main:
            self.run.create()
            self.run.append_log(record)

    # ------------------------------------------------------------------------------ checkpoints
    def _metadata(self) -> dict[str, Any]:
        return {
            "task": self.task.name,
            "task_spec": self.task.to_dict(),
            "trainer": self.trainer_kind,
            "global_step": self.global_step,
            "epoch": self.epoch,
            "train_config": self.config.to_dict(),
            "tick_rate_hz": round(float(np.mean(rates)), 3) if (rates := self._tick_rates()) else None,
            "tick_rate_range_hz": [round(min(rates), 3), round(max(rates), 3)] if rates else None,
            **({"init_from": self.init_source} if self.init_source is not None else {}),
            **self.checkpoint_metadata(),
        }

    def _tick_rates(self) -> list[float]:
        """Per-episode synchronized-set rates of the training episodes (what the model's windows assume)."""
        return [float(ep.meta["tick_rate_hz"]) for ep in self.episodes if ep.meta.get("tick_rate_hz")]

    def _state(self) -> dict[str, Any]:
        return {
            "format": "skillformer.train_state",
            "version": 1,
            "global_step": self.global_step,
            "epoch": self.epoch,
            "step_in_epoch": self.step_in_epoch,
            "steps_per_epoch": self.steps_per_epoch,
            "world_size": self.context.world_size,
            "last_loss": self.last_loss,
            "config": self.config.to_dict(),
            "extra": self.extra_state(),
        }

    def save_checkpoint(self) -> Path | None:
        """Write a complete checkpoint of the current position (rank 0 only); returns its directory."""
        if not self.context.is_main:
            return None
        from safetensors.torch import save_file

        from ..model.checkpoint import save_checkpoint

        def write(tmp: Path) -> None:
            save_checkpoint(tmp / "model", self.model, {self.task.name: self.skill_embeddings}, self._metadata())
            save_optimizer_state(self.optimizer, self.param_names, tmp / "optimizer.safetensors",
                                 tmp / "optimizer.json")
            save_file(rng_state_tensors(), str(tmp / "rng.safetensors"))
            (tmp / "state.json").write_text(json.dumps(self._state(), indent=1))

        path = self.run.write_checkpoint(self.global_step, write, keep=self.config.keep_checkpoints)
        self._last_checkpoint_step = self.global_step
        return path

    def restore(self) -> None:
        """Continue from ``<out>/checkpoints/LATEST``: weights, optimizer, RNG, position, extra state."""
        from safetensors import SafetensorError
        from safetensors.torch import load_file

        from ..model.checkpoint import load_checkpoint

        latest = self.run.latest()
        if latest is None:
            raise CheckpointError(f"nothing to resume: no checkpoint in {self.run.checkpoints}")
        state_path = latest / "state.json"
        try:
            state = json.loads(state_path.read_text())
        except (OSError, json.JSONDecodeError) as exc:
            raise CheckpointError(f"Could not read {state_path}: {exc}") from exc
        check_header(state, "skillformer.train_state", 1, str(state_path), CheckpointError)
        saved, current = state["config"], self.config.to_dict()
        changed = sorted(k for k in set(saved) | set(current)
                         if k not in RESUMABLE_CHANGES and saved.get(k) != current.get(k))
        if changed:
            raise CheckpointError(
                f"{state_path}: the config differs from the one the run was started with in {changed}; "
                "resuming would not continue the same run"
            )
        for key, value in (("steps_per_epoch", self.steps_per_epoch), ("world_size", self.context.world_size)):
            if state.get(key) != value:
                raise CheckpointError(f"{state_path}: {key} was {state.get(key)}, now {value}")
        loaded = load_checkpoint(latest / "model")
        try:
            self.model.load_state_dict(loaded.model.state_dict(), strict=True)
        except RuntimeError as exc:
            raise CheckpointError(f"{latest / 'model'}: weights do not fit the configured model: {exc}") from exc
        load_optimizer_state(self.optimizer, self.param_names, latest / "optimizer.safetensors",
                             latest / "optimizer.json")
        self.global_step = int(state["global_step"])
        self.epoch = int(state["epoch"])
        self.step_in_epoch = int(state["step_in_epoch"])
        self.last_loss = state.get("last_loss")
        self.load_extra_state(state.get("extra", {}))
        self._last_checkpoint_step = self.global_step
        self._truncate_log(self.global_step)
        try:
            rng = load_file(str(latest / "rng.safetensors"))
        except (SafetensorError, OSError) as exc:
            raise CheckpointError(f"Could not read {latest / 'rng.safetensors'}: {exc}") from exc
        # Last: building the models above consumed RNG draws the uninterrupted run never made.
        restore_rng_state(rng, str(latest / "rng.safetensors"))
        self._log(f"resumed {latest.name}: epoch {self.epoch}, step {self.global_step}/{self.total_steps}")

    def _truncate_log(self, step: int) -> None:
        """Drop log lines a killed run wrote after the checkpoint it resumes from."""
        if not self.context.is_main or not self.run.log_path.is_file():
            return
        kept = []
        for line in self.run.log_path.read_text().splitlines():
            try:
                if int(json.loads(line).get("step", 0)) <= step:
                    kept.append(line)
            except (ValueError, AttributeError):
                continue
        atomic_write_text(self.run.log_path, "".join(line + "\n" for line in kept))


class SkillFormerTrainer(TrainerBase):
    """SkillFormer and its ablations (vision only, no events, h=2, no FAF, K=1) and the FiLM baseline."""

    trainer_kind = "skillformer"

    def __init__(self, config: TrainConfig, **kwargs: Any) -> None:
        if config.model_kind != "skillformer":
            raise ConfigError(f"SkillFormerTrainer needs model.kind 'skillformer', got {config.model_kind!r}")
        super().__init__(config, **kwargs)
        self.capacity = memory_capacity_for(self.model.config, self.task)
        if self.model.config.has_memory and self.task.memory_slots > self.model.config.memory_slots:
            self._log(f"note: task {self.task.name!r} has K={self.task.memory_slots} but the model has "
                      f"{self.model.config.memory_slots} event slots; training with K={self.capacity}")
        weights = None
        if config.terminal_weight != 1.0:
            terminal = [i for i, skill in enumerate(self.task.skills)
                        if skill.progress_type in (ProgressType.DISCRETE, ProgressType.CONDITIONAL)]
            weights = [terminal_tick_weights(np.asarray(ep.active), np.asarray(ep.targets), terminal,
                                             config.terminal_weight) for ep in self.episodes]
        self.sampler = TickSampler([np.asarray(ep.active) for ep in self.episodes], self.task.num_skills,
                                   config.alpha, weights=weights)
        if config.encoder_epochs and self.context.distributed:
            raise ConfigError("encoder_epochs (freezing the encoders mid-run) is not supported under DDP; "
                              "train on one process or set encoder_epochs: 0")
        self.encoders_frozen = False
        self.frozen = self._frozen_features()
        self.batcher = self._batcher()
        self.events: list[list[SelectedEvent]] | None = None
        self.events_epoch = -1
        self._schedules = self._empty_schedules()

    def build_model(self) -> nn.Module:
        from ..model import build_model

        return build_model(self.config.model)

    def build_forward_module(self) -> nn.Module:
        capacity = memory_capacity_for(self.model.config, self.task)
        return SkillFormerStep(self.model, capacity, self.config.memory_grad)

    def _batcher(self) -> WindowBatcher:
        return WindowBatcher(self.episodes, self.model.config, self.capacity, self.device,
                             bool(getattr(self.model, "tactile_needs_background", False)), self.frozen)

    def freeze_encoders(self) -> None:
        """Stop training the frame encoders and serve every frame's tokens from cached features
        (``encoder_epochs``). Idempotent; also what a resumed run past the switch does first."""
        if self.encoders_frozen:
            return
        for encoder in (self.model.rgb_encoder, self.model.tactile_encoder):
            if encoder is not None:
                encoder.requires_grad_(False)
                for param in encoder.parameters():
                    param.grad = None
        self.encoders_frozen = True
        self.frozen = self._frozen_features()
        self.batcher = self._batcher()
        self._log(f"encoders frozen after {self.config.encoder_epochs} epochs: the fusion trains from cached "
                  "features")

    def _frozen_features(self) -> dict[str, FrozenFeatures]:
        """Cached features of the frozen encoders (computed once; ``<out>/features/<modality>/``)."""
        model, cfg = self.model, self.model.config
        wanted = []
        if cfg.rgb_encoder.freeze or self.encoders_frozen:
            wanted.append(("rgb", model.rgb_encoder, cfg.rgb_encoder, ("rgb",), False))
        if cfg.use_tactile and (cfg.tactile_encoder.freeze or self.encoders_frozen):
            wanted.append(("tactile", model.tactile_encoder, cfg.tactile_encoder, ("tactile_left", "tactile_right"),
                           bool(getattr(model, "tactile_needs_background", False))))
        out: dict[str, FrozenFeatures] = {}
        for modality, encoder, enc_cfg, streams, background in wanted:
            started = time.perf_counter()

            def build(write: bool) -> FrozenFeatures:
                return FrozenFeatures.build(encoder, enc_cfg.to_dict(), self.episodes, streams,
                                            tuple(enc_cfg.image_size), self.run.features_dir / modality,
                                            self.device, write=write, background=background)

            out[modality] = build(self.context.is_main)
            self.context.barrier()
            if not self.context.is_main:
                out[modality] = build(False)  # rank 0 wrote the cache; read it
            self._log(f"frozen {enc_cfg.kind} {modality} features of {len(self.episodes)} episodes ready in "
                      f"{time.perf_counter() - started:.1f} s")
        return out

    def _episode_features(self, e: int) -> dict[str, Tensor]:
        """Stream name -> ``(T, F)`` cached features of episode ``e`` for the frozen encoders."""
        return {stream: frozen.episode(e, stream) for frozen in self.frozen.values() for stream in frozen.streams}

    # ------------------------------------------------------------------------------ events
    def _empty_schedules(self) -> list[np.ndarray]:
        return [np.full((ep.num_ticks, self.capacity), -1, dtype=np.int64) for ep in self.episodes]

    def selection_due(self, epoch: int) -> bool:
        """Events are (re)selected before the first stage-2 epoch and every R epochs after it."""
        first = self.config.stage1_epochs
        return self.capacity > 0 and epoch >= first and (epoch - first) % self.config.event_refresh_every == 0

    def _set_events(self, events: list[list[SelectedEvent]], epoch: int) -> None:
        self.events = events
        self.events_epoch = epoch
        rng = np.random.default_rng([self.config.seed, epoch, 0x5E1EC7])  # resume: the same draw
        dropout = self.config.event_dropout
        self._schedules = [
            memory_schedule([ev.tick for ev in episode_events if not (dropout and rng.random() < dropout)],
                            ep.num_ticks, self.capacity)
            for ep, episode_events in zip(self.episodes, events)
        ]

    def select_events(self) -> list[list[SelectedEvent]]:
        """Run the current predictor over every training episode (annotated active skill, or the tracker's
        under ``stage2_events: tracker``, or either per episode under ``mixed``) and return the events."""
        started = time.perf_counter()
        mode = self.config.stage2_events
        if mode == "annotated":
            events = [annotated_events(self.task, ep) for ep in self.episodes]
        else:
            features = [self._episode_features(e) for e in range(len(self.episodes))]
            sources = {"selected": ["oracle"], "tracker": ["tracker"], "mixed": ["oracle", "tracker"]}[mode]
            by_source = [select_events(self.model, self.task, self.episodes, self.embedding_table, self.capacity,
                                       features=features, active_source=source) for source in sources]
            if len(by_source) == 1:
                events = by_source[0]
            else:  # each episode's memory from one of the two, drawn per refresh (a resumed run draws the same)
                rng = np.random.default_rng([self.config.seed, self.global_step, 0x313D])
                events = [pair[int(rng.integers(2))] for pair in zip(*by_source)]
        if self.context.distributed:
            # Rank 0's selection on every rank: flatten to (episode, tick, skill, outcome, progress * 1e9).
            flat: list[int] = []
            for e, episode_events in enumerate(events):
                for ev in episode_events:
                    flat += [e, ev.tick, ev.skill_index, ev.outcome, int(round(ev.progress * 1e9))]
            flat = self.context.broadcast_ints(flat)
            events = [[] for _ in self.episodes]
            for i in range(0, len(flat), 5):
                e, tick, skill, outcome, progress = flat[i : i + 5]
                events[e].append(SelectedEvent(tick, skill, outcome, progress / 1e9))
        total = sum(len(x) for x in events)
        annotated = sum(len(ep.meta["annotation"]["skills"]) for ep in self.episodes)
        self._log(f"event selection ({self.config.stage2_events}): {total} events in {len(self.episodes)} episodes "
                  f"({annotated} annotated skill instances) in {time.perf_counter() - started:.1f} s")
        return events

    def on_epoch_start(self, epoch: int) -> None:
        if self.config.encoder_epochs and epoch >= self.config.encoder_epochs:
            self.freeze_encoders()
        if self.selection_due(epoch) and self.events_epoch != epoch:
            self._set_events(self.select_events(), epoch)
            if self.context.is_main:
                self.run.create()
                atomic_write_text(self.run.events_path, json.dumps(self._events_json(), indent=1))
                self._log_record({"step": self.global_step, "epoch": epoch,
                                  "events": sum(len(x) for x in self.events or [])})

    def _events_json(self) -> dict[str, Any]:
        return {
            "epoch": self.events_epoch,
            "episodes": {
                ep.episode: [ev.to_dict() for ev in evs] for ep, evs in zip(self.episodes, self.events or [])
            },
        }

    def extra_state(self) -> dict[str, Any]:
        return {"events": self._events_json() if self.events is not None else None}

    def load_extra_state(self, state: dict[str, Any]) -> None:
        saved = state.get("events")
        if saved is None:
            self.events, self.events_epoch = None, -1
            self._schedules = self._empty_schedules()
            return
        by_id = saved["episodes"]
        missing = [ep.episode for ep in self.episodes if ep.episode not in by_id]
        if missing:
            raise CheckpointError(f"checkpointed events do not cover the training episodes {missing[:5]}")
        events = [[SelectedEvent.from_dict(d) for d in by_id[ep.episode]] for ep in self.episodes]
        self._set_events(events, int(saved["epoch"]))

    # ------------------------------------------------------------------------------ steps
    def epoch_samples(self, epoch: int) -> TickSamples:
        samples = self.sampler.sample(self.config.samples_per_epoch, epoch_rng(self.config.seed, epoch))
        if self.config.queries_per_tick > 1:
            samples = self.sampler.with_queries(samples, self.config.queries_per_tick,
                                                epoch_rng(self.config.seed, epoch, stream=1))
        return samples.take(shard_indices(len(samples), self.context.rank, self.context.world_size))

    def loss(self, samples: TickSamples) -> Tensor:
        if samples.queries is not None:
            batch = self.batcher.build(samples, self._schedules)
            assert batch.queries is not None and batch.query_targets is not None and batch.query_weights is not None
            predicted = self.forward_module(batch, self.embedding_table[batch.queries])  # (B, q)
            errors = (predicted.float() - batch.query_targets) ** 2
            return (errors * batch.query_weights).sum(dim=1).mean()
        batch = self.batcher.build(samples, self._schedules)
        predicted = self.forward_module(batch, self.embedding_table[batch.skill])  # (B,)
        return torch.nn.functional.mse_loss(predicted, batch.target)

    def overall_metrics(self, episodes: Sequence[EpisodeData]) -> dict[str, Any]:
        """Causal online evaluation (tracker mode, as deployed)."""
        from ..evaluation.run import evaluate

        report = evaluate(self.model, episodes, self.task, skill_embeddings=self.embedding_table,
                          device=str(self.device), memory_capacity=self.capacity)
        return report.aggregate.overall

    def checkpoint_metadata(self) -> dict[str, Any]:
        return {"memory_capacity": self.capacity}


def train(config: TrainConfig, resume: bool = False, max_steps: int | None = None, **kwargs: Any) -> TrainResult:
    """Train the model ``config`` describes (SkillFormer family or ReWiND) and return what happened."""
    if config.model_kind == "rewind":
        from .rewind_trainer import RewindTrainer

        trainer: TrainerBase = RewindTrainer(config, **kwargs)
    else:
        trainer = SkillFormerTrainer(config, **kwargs)
    try:
        return trainer.fit(resume=resume, max_steps=max_steps)
    finally:
        trainer.context.shutdown()
