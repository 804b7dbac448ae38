"""Test-time perturbations of the paper's robustness study (Fig. robustness, appendix "Robustness").

Each perturbation is a small frozen dataclass that changes one thing and leaves everything else as it
is. They are applied at evaluation time only, by :class:`~skillformer_core.estimator.online.OnlineEstimator`
through four hooks, so the perturbed run goes through exactly the same window / memory / event code
as a clean one:

=================  ==========================================================================
hook               used by
=================  ==========================================================================
``frames``         brightness, hue, blur (wrist RGB only), h-flip, h-flip + swap, tactile blackout:
                   applied to each synced tick's frames after resizing to the encoder input, before
                   encoding. A retained event window holds the tokens of perturbed frames, so
                   tactile blackout removes touch from current *and* retained observations.
``stride``         sampling speed: the spacing between sampled frames is multiplied (windows keep
                   their number of frames; see :func:`skillformer_core.estimator.windows.effective_stride`).
``window``         frame reversal: the members of every window are presented newest to oldest.
``hides_memory``   event-memory blackout: the fusion sees every memory slot as empty (all-zero
                   features, the model's "no event" input), while events are still detected, the
                   tracker still advances and memory is still filled.
``event_offset``   event jitter: the window retained for an event at tick ``t`` is the one ending at
                   ``t + offset``. A negative offset reads older token history (clamped at the
                   episode start); a positive one delays the insertion to tick ``t + offset`` (usable
                   from the tick after), and is dropped if the episode ends first.
=================  ==========================================================================

Levels follow the paper: brightness x0.75 / x0.5; hue shifts 18..108 degrees (the paper gives the
range; the grid 18/36/72/108 is ours); Gaussian blur kernels 3..15 px (3/7/11/15; pixels of the frame
the encoder sees, i.e. the exported size); speed x0.5 / x2; event jitter -5 / +5 ticks. The appearance
perturbations act on the wrist camera only, as in the paper's "scene" framing; pass
``include_tactile=True`` to perturb the tactile images too.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, ClassVar, Final

import cv2
import numpy as np

from ..errors import ConfigError
from .windows import effective_stride

__all__ = [
    "Perturbation",
    "Brightness",
    "HueShift",
    "GaussianBlur",
    "SamplingSpeed",
    "FrameReversal",
    "HorizontalFlip",
    "FlipSwap",
    "TactileBlackout",
    "MemoryBlackout",
    "EventJitter",
    "PERTURBATIONS",
    "PAPER_LEVELS",
    "parse_perturbation",
    "paper_suite",
]

Frames = tuple[np.ndarray, np.ndarray, np.ndarray]


@dataclass(frozen=True)
class Perturbation:
    """The identity perturbation; subclasses override the hook they change."""

    name: ClassVar[str] = "clean"

    @property
    def label(self) -> str:
        """``name`` or ``name:level``, the form :func:`parse_perturbation` reads back."""
        level = self.level
        return self.name if level is None else f"{self.name}:{level:g}"

    @property
    def level(self) -> float | None:
        return None

    def frames(self, rgb: np.ndarray, tactile_left: np.ndarray, tactile_right: np.ndarray) -> Frames:
        """Perturbed copies (or the inputs themselves when unchanged) of one tick's RGB frames."""
        return rgb, tactile_left, tactile_right

    def stride(self, stride: int) -> int:
        """The stride used for a modality whose configured stride is ``stride``."""
        return stride

    def window(self, indices: np.ndarray) -> np.ndarray:
        """Order of a window's member indices ``(H,)`` as presented to the model."""
        return indices

    @property
    def hides_memory(self) -> bool:
        return False

    @property
    def event_offset(self) -> int:
        return 0


def _check_level(cls_name: str, field_name: str, value: object, ok: bool, expected: str) -> None:
    if isinstance(value, bool) or not ok:
        raise ConfigError(f"{cls_name}.{field_name} must be {expected}, got {value!r}")


@dataclass(frozen=True)
class Brightness(Perturbation):
    """Scale pixel intensities by ``factor`` (paper: 0.75 and 0.5, i.e. darkening)."""

    factor: float
    include_tactile: bool = False
    name: ClassVar[str] = "brightness"

    def __post_init__(self) -> None:
        _check_level("Brightness", "factor", self.factor,
                     isinstance(self.factor, (int, float)) and 0.0 <= self.factor <= 4.0, "in [0, 4]")

    @property
    def level(self) -> float:
        return float(self.factor)

    def _apply(self, image: np.ndarray) -> np.ndarray:
        return np.clip(np.rint(image.astype(np.float32) * self.factor), 0, 255).astype(np.uint8)

    def frames(self, rgb: np.ndarray, tactile_left: np.ndarray, tactile_right: np.ndarray) -> Frames:
        if self.include_tactile:
            return self._apply(rgb), self._apply(tactile_left), self._apply(tactile_right)
        return self._apply(rgb), tactile_left, tactile_right


@dataclass(frozen=True)
class HueShift(Perturbation):
    """Rotate the hue by ``degrees`` (paper: 18 to 108), saturation and value unchanged.

    OpenCV's 8-bit HSV stores hue in 2-degree units (0..179), so shifts are exact for even degrees.
    """

    degrees: float
    include_tactile: bool = False
    name: ClassVar[str] = "hue"

    def __post_init__(self) -> None:
        _check_level("HueShift", "degrees", self.degrees,
                     isinstance(self.degrees, (int, float)) and -360.0 <= self.degrees <= 360.0,
                     "in [-360, 360]")

    @property
    def level(self) -> float:
        return float(self.degrees)

    def _apply(self, image: np.ndarray) -> np.ndarray:
        hsv = cv2.cvtColor(image, cv2.COLOR_RGB2HSV)  # (H, W, 3), hue in [0, 180)
        shift = int(round(self.degrees / 2.0))
        hsv[..., 0] = ((hsv[..., 0].astype(np.int16) + shift) % 180).astype(np.uint8)
        return cv2.cvtColor(hsv, cv2.COLOR_HSV2RGB)

    def frames(self, rgb: np.ndarray, tactile_left: np.ndarray, tactile_right: np.ndarray) -> Frames:
        if self.include_tactile:
            return self._apply(rgb), self._apply(tactile_left), self._apply(tactile_right)
        return self._apply(rgb), tactile_left, tactile_right


@dataclass(frozen=True)
class GaussianBlur(Perturbation):
    """Gaussian blur with an odd square kernel of ``kernel_px`` (sigma from the kernel size, as cv2)."""

    kernel_px: int
    include_tactile: bool = False
    name: ClassVar[str] = "blur"

    def __post_init__(self) -> None:
        _check_level("GaussianBlur", "kernel_px", self.kernel_px,
                     isinstance(self.kernel_px, int) and self.kernel_px >= 1 and self.kernel_px % 2 == 1,
                     "an odd integer >= 1")

    @property
    def level(self) -> float:
        return float(self.kernel_px)

    def _apply(self, image: np.ndarray) -> np.ndarray:
        k = self.kernel_px
        return cv2.GaussianBlur(image, (k, k), 0)

    def frames(self, rgb: np.ndarray, tactile_left: np.ndarray, tactile_right: np.ndarray) -> Frames:
        if self.include_tactile:
            return self._apply(rgb), self._apply(tactile_left), self._apply(tactile_right)
        return self._apply(rgb), tactile_left, tactile_right


@dataclass(frozen=True)
class SamplingSpeed(Perturbation):
    """Multiply the spacing between sampled frames by ``factor`` (paper: 0.5 and 2), same window length."""

    factor: float
    name: ClassVar[str] = "speed"

    def __post_init__(self) -> None:
        _check_level("SamplingSpeed", "factor", self.factor,
                     isinstance(self.factor, (int, float)) and 0.0 < self.factor <= 16.0, "in (0, 16]")

    @property
    def level(self) -> float:
        return float(self.factor)

    def stride(self, stride: int) -> int:
        return effective_stride(stride, self.factor)


@dataclass(frozen=True)
class FrameReversal(Perturbation):
    """Present each window's frames newest to oldest (same frames, opposite order)."""

    name: ClassVar[str] = "reverse"

    def window(self, indices: np.ndarray) -> np.ndarray:
        return indices[::-1].copy()


def _hflip(image: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray(image[:, ::-1])  # (H, W, 3) mirrored left-right


@dataclass(frozen=True)
class HorizontalFlip(Perturbation):
    """Mirror the wrist image and both tactile images; each tactile stream keeps its input slot."""

    name: ClassVar[str] = "hflip"

    def frames(self, rgb: np.ndarray, tactile_left: np.ndarray, tactile_right: np.ndarray) -> Frames:
        return _hflip(rgb), _hflip(tactile_left), _hflip(tactile_right)


@dataclass(frozen=True)
class FlipSwap(Perturbation):
    """Mirror all images and exchange the tactile streams (the mirrored left finger is the right one)."""

    name: ClassVar[str] = "hflip_swap"

    def frames(self, rgb: np.ndarray, tactile_left: np.ndarray, tactile_right: np.ndarray) -> Frames:
        return _hflip(rgb), _hflip(tactile_right), _hflip(tactile_left)


@dataclass(frozen=True)
class TactileBlackout(Perturbation):
    """Replace both tactile images by black frames (current and, through memory, retained windows)."""

    name: ClassVar[str] = "tactile_blackout"

    def frames(self, rgb: np.ndarray, tactile_left: np.ndarray, tactile_right: np.ndarray) -> Frames:
        return rgb, np.zeros_like(tactile_left), np.zeros_like(tactile_right)


@dataclass(frozen=True)
class MemoryBlackout(Perturbation):
    """Show the fusion an empty event memory; detection, tracking and retention run as usual."""

    name: ClassVar[str] = "memory_blackout"

    @property
    def hides_memory(self) -> bool:
        return True


@dataclass(frozen=True)
class EventJitter(Perturbation):
    """Retain the window ending ``offset_ticks`` after (or before, if negative) each detected event."""

    offset_ticks: int
    name: ClassVar[str] = "event_jitter"

    def __post_init__(self) -> None:
        _check_level("EventJitter", "offset_ticks", self.offset_ticks,
                     isinstance(self.offset_ticks, int) and -1000 <= self.offset_ticks <= 1000,
                     "an integer in [-1000, 1000]")

    @property
    def level(self) -> float:
        return float(self.offset_ticks)

    @property
    def event_offset(self) -> int:
        return self.offset_ticks


def _int_level(text_level: float, name: str) -> int:
    if text_level != int(text_level):
        raise ConfigError(f"perturbation {name!r} needs an integer level, got {text_level:g}")
    return int(text_level)


#: name -> (factory from a level, None for level-free perturbations)
PERTURBATIONS: Final[dict[str, Callable[[float | None], Perturbation]]] = {
    "clean": lambda level: Perturbation(),
    "brightness": lambda level: Brightness(float(level)),  # type: ignore[arg-type]
    "hue": lambda level: HueShift(float(level)),  # type: ignore[arg-type]
    "blur": lambda level: GaussianBlur(_int_level(level, "blur")),  # type: ignore[arg-type]
    "speed": lambda level: SamplingSpeed(float(level)),  # type: ignore[arg-type]
    "reverse": lambda level: FrameReversal(),
    "hflip": lambda level: HorizontalFlip(),
    "hflip_swap": lambda level: FlipSwap(),
    "tactile_blackout": lambda level: TactileBlackout(),
    "memory_blackout": lambda level: MemoryBlackout(),
    "event_jitter": lambda level: EventJitter(_int_level(level, "event_jitter")),  # type: ignore[arg-type]
}

#: The paper's levels for each perturbation (empty: the perturbation has no level).
PAPER_LEVELS: Final[dict[str, tuple[float, ...]]] = {
    "brightness": (0.75, 0.5),
    "hue": (18.0, 36.0, 72.0, 108.0),
    "blur": (3.0, 7.0, 11.0, 15.0),
    "speed": (0.5, 2.0),
    "reverse": (),
    "hflip": (),
    "hflip_swap": (),
    "tactile_blackout": (),
    "memory_blackout": (),
    "event_jitter": (-5.0, 5.0),
}


def parse_perturbation(text: str) -> Perturbation:
    """``"blur:7"``, ``"speed:0.5"``, ``"hflip"`` ... -> the perturbation (``"clean"``: identity);
    ConfigError for an unknown name or a missing, unexpected or out-of-range level."""
    name, sep, raw_level = text.strip().partition(":")
    if name not in PERTURBATIONS:
        raise ConfigError(f"unknown perturbation {name!r}; known: {', '.join(PERTURBATIONS)}")
    takes_level = bool(PAPER_LEVELS.get(name))
    if not sep:
        if takes_level:
            raise ConfigError(
                f"perturbation {name!r} needs a level, e.g. {name}:{PAPER_LEVELS[name][0]:g}"
            )
        return PERTURBATIONS[name](None)
    if not takes_level:
        raise ConfigError(f"perturbation {name!r} takes no level, got {raw_level!r}")
    try:
        level = float(raw_level)
    except ValueError:
        raise ConfigError(f"perturbation {name!r}: level {raw_level!r} is not a number") from None
    return PERTURBATIONS[name](level)


def paper_suite() -> list[Perturbation]:
    """Every perturbation at every paper level, in the figure's order."""
    suite: list[Perturbation] = []
    for name, levels in PAPER_LEVELS.items():
        if levels:
            suite.extend(PERTURBATIONS[name](level) for level in levels)
        else:
            suite.append(PERTURBATIONS[name](None))
    return suite
