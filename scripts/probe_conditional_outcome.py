"""Can a frame encoder read a conditional skill's outcome from the frames at its end? A learnability probe.

For every instance of a conditional skill in an exported dataset (e.g. "inspect box k" in blind cube
search: +1 the cube's imprint, -1 a distractor's), take the frames of the last ``--ticks`` ticks of the
instance and train the CPU default encoder of one modality (conv, 64x48, from scratch) plus a linear
head to predict the outcome, alone, with nothing else of SkillFormer in the way. Episodes are split by
the dataset's own train/test split, so the accuracy is on episodes the probe never saw.

If this probe reaches high accuracy in a few hundred steps, the encoder can read the outcome and the
full model's failure to is about its training (the signal is a handful of terminal ticks among
thousands); if it cannot, the frames (or the resolution) do not carry it.

    .venv/bin/python scripts/probe_conditional_outcome.py --data data/export/blind_cube_search --modality tactile
    .venv/bin/python scripts/probe_conditional_outcome.py --data data/export/blind_cube_search --offset 5
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np
import torch
from torch import nn

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from skillformer_core.dataset import open_dataset  # noqa: E402
from skillformer_core.model import EncoderConfig  # noqa: E402
from skillformer_core.model.encoders import build_encoder  # noqa: E402
from skillformer_core.tasks import ProgressType, builtin_task  # noqa: E402


def samples(episodes, task, modality: str, ticks: int, offset: int = 0,
            subtract_background: bool = False) -> tuple[np.ndarray, np.ndarray, list[str]]:
    """Frames ``(N, views, H, W, 3)`` uint8, labels ``(N,)`` in {0, 1} (1 = success) and the skill of each:
    the ``ticks`` ticks ending ``offset`` ticks after each instance's terminal tick. ``subtract_background``:
    tactile frames minus the episode's first (no-contact) frame, shifted to mid-grey (FAF-style)."""
    conditional = [i for i, s in enumerate(task.skills) if s.progress_type is ProgressType.CONDITIONAL]
    frames, labels, skills = [], [], []
    for episode in episodes:
        for index in conditional:
            inside = np.nonzero(episode.active == index)[0]
            if inside.size == 0:
                continue
            outcome = float(episode.targets[inside[-1], index])
            if outcome == 0.0:
                continue  # the instance never reached its terminal tick in the export
            last = min(int(inside[-1]) + offset, episode.num_ticks - 1)
            for tick in range(max(last - ticks + 1, 0), last + 1):
                if modality == "tactile":
                    views = np.stack([episode.tactile_left[tick], episode.tactile_right[tick]]).astype(np.int16)
                    if subtract_background:
                        background = np.stack([episode.tactile_left[0], episode.tactile_right[0]]).astype(np.int16)
                        views = views - background + 128
                    frames.append(np.clip(views, 0, 255).astype(np.uint8))
                else:
                    frames.append(episode.rgb[tick][None])
                labels.append(1 if outcome > 0 else 0)
                skills.append(task.skill_names[index])
    return np.stack(frames), np.asarray(labels), skills


class Probe(nn.Module):
    def __init__(self, views: int) -> None:
        super().__init__()
        self.encoder = build_encoder(EncoderConfig(kind="conv", image_size=(64, 48)))
        self.head = nn.Linear(views * self.encoder.feature_dim, 1)
        self.views = views

    def forward(self, frames: torch.Tensor) -> torch.Tensor:  # (B, V, 3, H, W) -> (B,) logits
        b = frames.shape[0]
        features = self.encoder(frames.flatten(0, 1)).view(b, -1)
        return self.head(features).squeeze(-1)


def to_tensor(frames: np.ndarray) -> torch.Tensor:
    return torch.from_numpy(frames).permute(0, 1, 4, 2, 3).float().div_(255.0)


def augment(frames: np.ndarray, rng: np.random.Generator, shift: int) -> np.ndarray:
    """Random horizontal / vertical flips and a shift of up to ``shift`` pixels, per sample and view."""
    out = frames.copy()
    for i in range(out.shape[0]):
        for v in range(out.shape[1]):
            image = out[i, v]
            if rng.random() < 0.5:
                image = image[:, ::-1]
            if rng.random() < 0.5:
                image = image[::-1]
            if shift:
                dy, dx = rng.integers(-shift, shift + 1, 2)
                image = np.roll(image, (int(dy), int(dx)), axis=(0, 1))
            out[i, v] = image
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=Path, required=True)
    parser.add_argument("--test-data", type=Path, default=None,
                        help="evaluate on every episode of this export instead of --data's test split")
    parser.add_argument("--task", default=None, help="task name (default: the dataset's)")
    parser.add_argument("--modality", choices=("tactile", "rgb"), default="tactile")
    parser.add_argument("--ticks", type=int, default=3, help="last ticks of each instance used as samples")
    parser.add_argument("--offset", type=int, default=0,
                        help="end the sampled ticks this many ticks after the terminal tick (default 0)")
    parser.add_argument("--subtract-background", action="store_true",
                        help="tactile: subtract each episode's first (no-contact) frame")
    parser.add_argument("--steps", type=int, default=300)
    parser.add_argument("--batch", type=int, default=32)
    parser.add_argument("--lr", type=float, default=5e-4)
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--train-episodes", type=int, default=0,
                        help="use only the first N training episodes (0: all; for a learning curve)")
    parser.add_argument("--augment", type=int, default=-1, metavar="SHIFT",
                        help="train with random flips and shifts of up to SHIFT pixels (0: flips only)")
    args = parser.parse_args(argv)
    torch.set_num_threads(args.threads)
    torch.manual_seed(args.seed)
    train_eps = open_dataset(args.data, split="train")
    if args.train_episodes:
        train_eps = train_eps[: args.train_episodes]
    test_eps = open_dataset(args.data, split="test") if args.test_data is None else open_dataset(args.test_data)
    task = builtin_task(args.task or train_eps[0].task)
    x_train, y_train, _ = samples(train_eps, task, args.modality, args.ticks, args.offset, args.subtract_background)
    x_test, y_test, test_skills = samples(test_eps, task, args.modality, args.ticks, args.offset,
                                          args.subtract_background)
    model = Probe(x_train.shape[1])
    optimiser = torch.optim.AdamW(model.parameters(), lr=args.lr, weight_decay=0.01)
    loss_fn = nn.BCEWithLogitsLoss()
    rng = np.random.default_rng(args.seed)
    started = time.perf_counter()
    for step in range(args.steps):
        batch = rng.integers(0, len(y_train), args.batch)
        x = x_train[batch] if args.augment < 0 else augment(x_train[batch], rng, args.augment)
        loss = loss_fn(model(to_tensor(x)), torch.from_numpy(y_train[batch]).float())
        optimiser.zero_grad()
        loss.backward()
        optimiser.step()
    model.eval()
    with torch.no_grad():
        def accuracy(x: np.ndarray, y: np.ndarray) -> float:
            logits = torch.cat([model(to_tensor(x[i: i + 64])) for i in range(0, len(y), 64)])
            return float(((logits > 0).numpy().astype(int) == y).mean())

        train_acc, test_acc = accuracy(x_train, y_train), accuracy(x_test, y_test)
    report = {
        "task": task.name, "modality": args.modality, "ticks_per_instance": args.ticks, "offset": args.offset,
        "subtract_background": args.subtract_background, "augment_shift": args.augment,
        "steps": args.steps,
        "train_episodes": len(train_eps), "train_samples": int(len(y_train)), "test_samples": int(len(y_test)),
        "train_success_fraction": round(float(y_train.mean()), 3),
        "test_success_fraction": round(float(y_test.mean()), 3),
        "majority_baseline_test": round(float(max(y_test.mean(), 1 - y_test.mean())), 3),
        "train_accuracy": round(train_acc, 3), "test_accuracy": round(test_acc, 3),
        "test_skills": sorted(set(test_skills)), "seconds": round(time.perf_counter() - started, 1),
    }
    print(json.dumps(report, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
