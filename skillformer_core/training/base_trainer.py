"""The training loop every trainer shares: epochs of sharded samples, AdamW with the learning-rate
schedule, periodic evaluation, atomic checkpoints and bit-identical resume.

A subclass (:class:`~.trainer.SkillFormerTrainer`, :class:`~.rewind_trainer.RewindTrainer`) supplies the
model, the samples of an epoch and the loss of a batch.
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

from ..errors import CheckpointError, TrainingError
from ..formats import check_header
from ..recordings.dataset import EpisodeData, open_dataset
from .config import TrainConfig
from .distributed import ProcessContext
from .optim_state import load_optimizer_state, restore_rng_state, rng_state_tensors, save_optimizer_state
from .optimization import build_param_groups, lr_factor, resolve_precision
from .run_dir import RunDir, atomic_write_text
from .sampler import shard_indices
from .train_data import check_episodes, training_targets

__all__ = ["RESUMABLE_CHANGES", "TrainResult", "TrainerBase"]

#: Config fields that may change between a run and its resumption (they do not affect the weights).
RESUMABLE_CHANGES = frozenset({"progress_bar", "log_every", "checkpoint_every", "keep_checkpoints", "eval",
                               "num_threads", "device"})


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
        check_episodes(self.episodes, self.task, Path(config.data), "train")
        if config.conditional_targets != "exported" or config.ramp_frames is not None:
            for ep in self.episodes:
                ep.targets = training_targets(ep, self.task, config.conditional_targets, config.ramp_frames)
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

