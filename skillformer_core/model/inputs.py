"""The model's input contract: how uint8 camera and GelSight frames become encoder input.

Frames not at the encoder's input size are resized with :func:`prepare_frames` (the exporter's and the
online estimator's resize). Training, the online estimator's torch engine and the ReWiND baseline
convert frames with :func:`frames_to_tensor`; the ONNX graphs take uint8 frames and do the same
conversion inside the graph.
"""

from __future__ import annotations

import numpy as np
import torch
from torch import Tensor

from ..images import resize

__all__ = ["frames_to_tensor", "prepare_frames"]


def prepare_frames(frames: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """``frames (N, H, W, 3)`` uint8 at ``size = (W, H)``, resized as the online estimator does when needed."""
    if frames.shape[2] == size[0] and frames.shape[1] == size[1]:
        return frames
    return np.stack([resize(np.ascontiguousarray(f), size) for f in frames])  # (N, H', W', 3)


def frames_to_tensor(frames: np.ndarray, device: torch.device, dtype: torch.dtype = torch.float32) -> Tensor:
    """uint8 ``(N, H, W, 3)`` -> float ``(N, 3, H, W)`` in [0, 1] (channels-last strides, no copy of layout)."""
    frames = np.ascontiguousarray(frames)
    if not frames.flags.writeable:  # a memmap slice: torch wants memory it may write (it never does here)
        frames = frames.copy()
    batch = torch.from_numpy(frames).to(device)
    return batch.permute(0, 3, 1, 2).to(dtype).div_(255.0)  # (N, 3, H, W)
