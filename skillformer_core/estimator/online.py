"""The online estimator: one synchronized tick in, progress of every skill and skill events out.

This is the loop of the paper's Sec. 3.2-3.4 run causally, one tick at a time, exactly as the robot
sees it. Offline evaluation (:func:`run_episode`, ``skillformer-bag eval``), training's event
selection and the live ROS node all call it, so they produce the same numbers for the same frames.

Per tick (:meth:`OnlineEstimator.step`):

1. Frames (RGB uint8 ``(H, W, 3)``) not already at the encoder input size are resized with
   :func:`skillformer_core.images.resize`, the function the exporter uses, so live frames equal the
   exported ones. A :class:`~skillformer_core.estimator.perturbations.Perturbation` may then alter them
   (evaluation only).
2. Each new frame is encoded exactly once (``encode_rgb`` on 1 frame, ``encode_tactile`` on the two
   tactile frames batched) under ``torch.inference_mode`` and its token written to a per-modality ring
   buffer holding ``history_length(H_m, d_m)`` ticks (the *token cache*: a window is a gather, never a
   re-encoding). The encodings and the fusion below are the calls of an inference engine
   (:mod:`skillformer_core.engine`: the model's own torch modules, or its ONNX graphs in ONNX Runtime).
   A live caller whose frames arrive one by one may encode each as it arrives
   (:meth:`OnlineEstimator.encode_ahead`); the tick then reuses that token, so only the frame that
   completed the set is encoded after it exists.
3. The current window of each modality is :func:`~skillformer_core.estimator.windows.window_indices` over the
   buffered history (the first frame repeats at the episode start).
4. One batched ``fuse`` queries all ``S`` skills at once: the ``(1, ...)`` window and memory tokens are
   shared by the ``(S, E)`` skill embeddings (the model broadcasts batch 1).
5. Event rule, on the active skill ``a`` only: if ``|p_a| >= tau_a`` the window ending at this tick is
   appended to the event memory *after* this tick's outputs are computed (usable from the next tick:
   detection at ``t`` uses ``M_t``), and the tracker moves along the skill graph with outcome
   ``sign(p_a)`` for conditional skills (+1 for the others).

The active skill comes from the :class:`~skillformer_core.estimator.tracker.SkillTracker` (``active_source =
"tracker"``, the deployed behaviour; a planner may override it with :meth:`OnlineEstimator.set_active`)
or from the annotations (``"oracle"``: the caller passes the annotated active index each tick, as in
training's event selection). In oracle mode an event fires at most once per contiguous run of the same
annotated skill: the first crossing frame is the event, the following frames of that run are not.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any, Callable, Literal, Sequence

import numpy as np
import torch
from torch import Tensor

from ..engine import TickEngine, TorchEngine
from ..errors import ConfigError, ModelError
from ..images import as_rgb_uint8, resize
from .memory import EventMemory, event_tagger, is_event, memory_capacity_for
from ..model import WindowTokens
from .perturbations import Perturbation
from ..tasks import ProgressType, TaskSpec
from .tracker import ActiveSource, EventTrigger, SkillTracker
from .windows import history_length, window_indices

__all__ = [
    "EventRecord",
    "TickResult",
    "EpisodeRun",
    "OnlineEstimator",
    "MEMBERS",
    "AHEAD_PER_STREAM",
    "AHEAD_TICKS",
    "PRECISIONS",
    "precision_dtypes",
    "run_episode",
]

_IDENTITY = Perturbation()

#: Stream names of a tick's three members, in the order of :meth:`OnlineEstimator.step`'s frames.
MEMBERS: tuple[str, str, str] = ("rgb", "tactile_left", "tactile_right")

#: Frames encoded ahead and kept per stream until a tick uses them or newer ones push them out.
AHEAD_PER_STREAM = 4


@dataclass(frozen=True)
class EventRecord:
    """A detected skill event and the window it retains."""

    skill: str
    skill_index: int
    outcome: int  # +1 success, -1 failure (conditional skills only)
    progress: float  # the active skill's progress that triggered the event
    threshold: float  # tau of that skill
    tick: int  # detection tick
    stamp_ns: int  # stamp of the detection tick
    source: ActiveSource  # who said the skill was active
    next_skill: str | None  # where the tracker goes ("None": task finished)
    retained_tick: int  # tick whose window is retained (= tick, unless event jitter is applied)
    window_start_ns: int | None  # oldest member stamp of the retained window (None: insertion deferred)
    window_end_ns: int | None  # newest member stamp (the retained tick's stamp)
    memory_slot: int | None  # slot after insertion, 0 = oldest (None: K = 0 or insertion deferred)
    memory_size: int  # memory size after insertion (now, or at detection when deferred)
    #: "threshold": the paper's rule; "successor": a successor showed the skill had ended (then
    #: ``progress`` is still the ended skill's own, below ``threshold``; see SkillTracker.successor_evidence);
    #: "plateau": the skill's own progress stalled high up (SkillTracker.plateau); "revision": a conditional
    #: skill's outcome revised by its own later progress (SkillTracker.revision; its window replaces the
    #: one the first event retained)
    trigger: EventTrigger = "threshold"

    def to_dict(self) -> dict[str, Any]:
        return {
            "skill": self.skill,
            "skill_index": self.skill_index,
            "outcome": self.outcome,
            "progress": self.progress,
            "threshold": self.threshold,
            "tick": self.tick,
            "stamp_ns": self.stamp_ns,
            "source": self.source,
            "next_skill": self.next_skill,
            "retained_tick": self.retained_tick,
            "window_start_ns": self.window_start_ns,
            "window_end_ns": self.window_end_ns,
            "memory_slot": self.memory_slot,
            "memory_size": self.memory_size,
            "trigger": self.trigger,
        }


@dataclass(frozen=True)
class TickResult:
    """Output of one :meth:`OnlineEstimator.step`."""

    tick: int  # ticks since the episode started (0-based)
    stamp_ns: int  # newest of the three member stamps
    progress: np.ndarray  # (S,) float32, task.skill_names order
    active_skill_index: int  # the active skill this tick was judged against (-1: none), before the event
    active_source: ActiveSource
    event: EventRecord | None
    memory_size: int  # windows in the memory used for this tick (M_t)
    latency_ms: float  # preprocessing + encoding the new frames + the batched fusion
    encoded_ahead: int = 0  # of the three member frames, how many were encoded ahead (encode_ahead)


@dataclass(frozen=True)
class EpisodeRun:
    """All ticks of one episode run through the estimator."""

    episode: str
    progress: np.ndarray  # (T, S) float32
    active: np.ndarray  # (T,) int64, -1 none (the estimator's belief, before each tick's event)
    memory_size: np.ndarray  # (T,) int64
    latency_ms: np.ndarray  # (T,) float64
    tick_stamps_ns: np.ndarray  # (T,) int64
    events: tuple[EventRecord, ...] = field(default_factory=tuple)

    @property
    def num_ticks(self) -> int:
        return int(self.progress.shape[0])


class _TokenRing:
    """Tokens ``(L, d)`` and member stamps ``(L,)`` of the last ``L`` ticks of one stream."""

    def __init__(self, length: int, dim: int, device: torch.device, dtype: torch.dtype) -> None:
        self.length = length
        self.tokens = torch.zeros((length, dim), device=device, dtype=dtype)
        self.stamps = np.zeros(length, dtype=np.int64)

    def write(self, tick: int, token: Tensor, stamp_ns: int) -> None:
        self.tokens[tick % self.length] = token
        self.stamps[tick % self.length] = stamp_ns

    def gather(self, indices: np.ndarray) -> tuple[Tensor, np.ndarray]:
        positions = indices % self.length  # ring slots of the window members, (H,)
        index = torch.as_tensor(positions, device=self.tokens.device)
        return self.tokens.index_select(0, index).unsqueeze(0), self.stamps[positions]  # (1, H, d), (H,)


#: Named inference precisions -> (fusion dtype, encoder dtype). "mixed": bf16 fusion transformer with
#: fp32 conv encoders -- on CPUs with AVX512-BF16 the fusion's matmuls are ~1.8x faster in bf16 while
#: small convolutions are slower in bf16 than in fp32 (benchmarks/bench_online.py measures all three).
PRECISIONS: dict[str, tuple[torch.dtype, torch.dtype]] = {
    "fp32": (torch.float32, torch.float32),
    "bf16": (torch.bfloat16, torch.bfloat16),
    "mixed": (torch.bfloat16, torch.float32),
}


def precision_dtypes(name: str) -> tuple[torch.dtype, torch.dtype]:
    """(fusion dtype, encoder dtype) of a named precision; ConfigError naming the choices otherwise."""
    if name not in PRECISIONS:
        raise ConfigError(f"precision must be one of {', '.join(PRECISIONS)}, got {name!r}")
    return PRECISIONS[name]


class OnlineEstimator:
    """Causal per-tick progress estimation with a token cache, event memory and skill tracking.

    ``skill_embeddings`` is ``(S, E)`` in ``task.skill_names`` order (from the checkpoint).
    ``memory_capacity`` defaults to ``min(task.memory_slots, model memory_slots)`` (0 for a model
    without memory). The model is
    put in eval mode and moved to ``device`` (in place, as ``nn.Module.to`` does); ``dtype`` converts it
    too, ``None`` keeps its parameter precision; ``encoder_dtype`` then runs the frame encoders in
    another precision than the fusion (see :data:`PRECISIONS`).

    ``engine`` computes the encodings and the fusion (:mod:`skillformer_core.engine`); ``None`` runs the
    model's own modules (the "torch" engine). An engine other than torch runs on the CPU in float32, so
    ``device``, ``dtype`` and ``encoder_dtype`` must then leave the model there.

    Settings that do not fit the model or task raise ConfigError; ``skill_embeddings`` of another shape
    ModelError.
    """

    def __init__(
        self,
        model: torch.nn.Module,
        task: TaskSpec,
        skill_embeddings: Tensor,
        device: str | torch.device = "cpu",
        memory_capacity: int | None = None,
        active_source: Literal["tracker", "oracle"] = "tracker",
        dtype: torch.dtype | None = None,
        encoder_dtype: torch.dtype | None = None,
        engine: TickEngine | None = None,
    ) -> None:
        config = getattr(model, "config", None)
        if config is None:
            raise ConfigError(f"model {type(model).__name__} has no .config (a ModelConfig is required)")
        if active_source not in ("tracker", "oracle"):
            raise ConfigError(f"active_source must be 'tracker' or 'oracle', got {active_source!r}")
        if not isinstance(skill_embeddings, Tensor) or skill_embeddings.dim() != 2:
            raise ModelError(f"skill_embeddings must be an (S, E) tensor, got {type(skill_embeddings).__name__}"
                             f"{tuple(getattr(skill_embeddings, 'shape', ()))}")
        if skill_embeddings.shape[0] != task.num_skills:
            raise ModelError(
                f"skill_embeddings has {skill_embeddings.shape[0]} rows but task {task.name!r} has "
                f"{task.num_skills} skills"
            )
        uses_memory = bool(getattr(config, "has_memory", getattr(config, "use_memory", False)))
        if memory_capacity is None:
            memory_capacity = memory_capacity_for(config, task)  # as training does
        if isinstance(memory_capacity, bool) or not isinstance(memory_capacity, int) or memory_capacity < 0:
            raise ConfigError(f"memory_capacity must be an integer >= 0, got {memory_capacity!r}")
        if memory_capacity > 0 and not uses_memory:
            raise ConfigError(f"memory_capacity={memory_capacity} but the model has no event memory")
        if memory_capacity > config.memory_slots:
            raise ConfigError(
                f"memory_capacity={memory_capacity} exceeds the model's memory_slots={config.memory_slots}"
            )
        if engine is not None and engine.name != "torch":
            wanted = [(name, value) for name, value in (("dtype", dtype), ("encoder_dtype", encoder_dtype))
                      if value not in (None, torch.float32)]
            if torch.device(device).type != "cpu" or wanted:
                raise ConfigError(f"engine {engine.name!r} runs on the CPU in float32; got device {str(device)!r}"
                                  + "".join(f", {name} {value}" for name, value in wanted) + "; use engine torch")
            dtype = torch.float32
        if dtype is None:
            # Keep the model's precision: converting in place would change a caller's (e.g. a trainer's) model.
            dtype = next((p.dtype for p in model.parameters() if p.is_floating_point()), torch.float32)
        self._device = torch.device(device)
        self._dtype = dtype
        self.model = model.to(device=self._device, dtype=dtype).eval()
        if encoder_dtype is not None and encoder_dtype != dtype:
            if not callable(getattr(model, "set_encoder_dtype", None)):
                raise ConfigError(f"{type(model).__name__} cannot run its encoders in another precision")
            model.set_encoder_dtype(encoder_dtype)
        self._encoder_dtype = encoder_dtype or dtype
        self.engine: TickEngine = engine if engine is not None else TorchEngine(model, self._device,
                                                                                self._encoder_dtype)
        self.config = config
        self.task = task
        self.skill_embeddings = skill_embeddings.detach().to(device=self._device, dtype=dtype)
        self.active_source: Literal["tracker", "oracle"] = active_source
        self.use_tactile = bool(config.use_tactile)
        self.rgb_size: tuple[int, int] = tuple(config.rgb_encoder.image_size)  # (W, H)
        self.tactile_size: tuple[int, int] = tuple(config.tactile_encoder.image_size)  # (W, H)
        self._needs_background = bool(getattr(model, "tactile_needs_background", False))
        self.thresholds = np.asarray(task.thresholds(), dtype=np.float64)  # (S,)
        self._conditional = np.array([s.progress_type is ProgressType.CONDITIONAL for s in task.skills])
        self.memory = EventMemory(memory_capacity, tagger=event_tagger(model, self.skill_embeddings))
        self.engine.prepare(task.num_skills, memory_capacity or None)  # e.g. load the fusion graph for S, K
        self.tracker = SkillTracker(task)
        self._perturbation: Perturbation = _IDENTITY
        self._rings: dict[str, _TokenRing] = {}
        self._strides: dict[str, int] = {}
        self.reset()

    # ----------------------------------------------------------------------------------------- state

    @property
    def tick(self) -> int:
        """Ticks processed since the last reset (the index the next tick will get)."""
        return self._tick

    @property
    def perturbation(self) -> Perturbation:
        return self._perturbation

    @property
    def skill_names(self) -> tuple[str, ...]:
        return self.task.skill_names

    def reset(self, start_skill: str | None = None, perturbation: Perturbation | None = None) -> None:
        """Start a new episode: clear tokens and memory, tracker at ``start_skill`` (default task start;
        TaskError for a skill the task does not have).

        ``perturbation`` applies to the episode this reset starts (evaluation only); ``None`` = clean.
        """
        self._perturbation = _IDENTITY if perturbation is None else perturbation
        self._tick = 0
        self._last_stamp_ns: int | None = None
        self._pending: list[tuple[int, EventRecord]] = []  # (due tick, event) for delayed jitter insertion
        self._oracle_run: tuple[int, bool] | None = None  # (annotated skill, fired) of the current run
        self._held_record: EventRecord | None = None  # an event retained, its announcement held (confirm_level)
        self.memory.clear()
        self.tracker.reset(start_skill)
        back = max(0, -self._perturbation.event_offset)  # older history that jitter < 0 reads
        self._strides = {
            "rgb": self._perturbation.stride(self.config.rgb_stride),
            "tactile": self._perturbation.stride(self.config.tactile_stride),
        }
        self._lengths = {
            "rgb": history_length(self.config.rgb_horizon, self._strides["rgb"]) + back,
            "tactile": history_length(self.config.tactile_horizon, self._strides["tactile"]) + back,
        }
        self._rings = {}  # allocated at the first tick, when d is known
        self._background: np.ndarray | None = None  # per-sensor no-contact frames (encoders that subtract one)
        self._background_rows: tuple[np.ndarray, np.ndarray] | None = None  # (1, h, w, 3) each: left, right
        self._blank_memory: WindowTokens | None = None  # what the fusion sees under memory blackout
        # Frames encoded before their tick (encode_ahead): per stream, (the frame as given, its token (d,)).
        # Cleared here: a token depends on the episode's background and perturbation.
        self._ahead: dict[str, list[tuple[np.ndarray, Tensor]]] = {name: [] for name in MEMBERS}

    def set_active(self, skill_name: str | None) -> None:
        """The planner's word on the active skill (tracker mode); tracking resumes after the next event.
        TaskError for a skill the task does not have."""
        self.tracker.set_active(skill_name)

    # ----------------------------------------------------------------------------------------- step

    def _prepare(self, image: np.ndarray, size: tuple[int, int], where: str) -> np.ndarray:
        image = as_rgb_uint8(image, where)
        if (image.shape[1], image.shape[0]) != size:
            image = resize(image, size)
        return image

    def _encode(self, rgb: np.ndarray, left: np.ndarray, right: np.ndarray,
                ahead: Sequence[Tensor | None] = (None, None, None)) -> tuple[Tensor, Tensor | None]:
        """Tokens of the tick's frames; a member whose token was encoded ahead (``ahead``) is not encoded."""
        rgb_token = ahead[0] if ahead[0] is not None else self.engine.encode_rgb(rgb[None])[0]  # (d,)
        if not self.use_tactile:
            return rgb_token, None
        if self._needs_background and self._background is None:
            # FAF subtracts each sensor's no-contact frame; the episode's first frames are it (the
            # gripper starts open), as the FAF encoder itself and training's encoding default to. A
            # perturbation applies to the whole stream, this first frame included.
            self._background = np.stack([left, right])  # (2, h, w, 3): left, right (np.stack copies)
            self._background_rows = (self._background[0:1], self._background[1:2])
        if ahead[1] is not None and ahead[2] is not None:
            return rgb_token, torch.stack([ahead[1], ahead[2]])  # (2, d)
        if ahead[1] is None and ahead[2] is None:
            pair = np.stack([left, right])  # (2, h, w, 3): both sensors in one call
            return rgb_token, self.engine.encode_tactile(pair, self._background)  # (2, d)
        side = 1 if ahead[1] is None else 2  # the one sensor still to encode
        token = self._encode_tactile_many((left if side == 1 else right)[None], side - 1)[0]
        pair_tokens = [ahead[1], token] if side == 2 else [token, ahead[2]]
        return rgb_token, torch.stack(pair_tokens)  # type: ignore[arg-type]

    def _encode_tactile_many(self, frames: np.ndarray, sensor: int) -> Tensor:
        """One sensor's frames ``(N, h, w, 3)`` (0 left, 1 right) -> tokens ``(N, d)``, against its background."""
        background = None
        if self._needs_background:
            assert self._background_rows is not None
            background = self._background_rows[sensor]
            if frames.shape[0] > 1:  # each frame with its background, as the engines take them
                background = np.ascontiguousarray(np.broadcast_to(background, frames.shape))
        return self.engine.encode_tactile(frames, background)

    def encode_ahead(self, stream: str, frame: np.ndarray) -> bool:
        """Encode one member frame of a set that is not complete yet; a :meth:`step` given this very
        array (the same object, unchanged) for ``stream`` uses the token instead of encoding it again.

        For live input whose frames arrive one by one: all members but the one that completes a set
        are then encoded before the set exists. The token equals the tick's own encoding to float
        rounding (the engine runs one frame instead of the tactile pair); the last
        :data:`AHEAD_PER_STREAM` frames per stream are kept, and a reset forgets them.

        Returns False, encoding nothing, where the token could differ from the tick's own: a
        perturbation is set (evaluation; :meth:`encode_ahead_ticks` takes whole ticks), or a
        background-subtracting tactile encoder has no background yet (the episode's first tick sets
        it). ConfigError for a ``stream`` not in :data:`MEMBERS`; ImageError for a frame that is not an
        RGB image.
        """
        if stream not in MEMBERS:
            raise ConfigError(f"encode_ahead: stream must be one of {list(MEMBERS)}, got {stream!r}")
        if self._perturbation is not _IDENTITY:
            return False
        if stream != "rgb" and not self._tactile_ready():
            return False
        size = self.rgb_size if stream == "rgb" else self.tactile_size
        image = self._prepare(frame, size, f"tick {self._tick} {stream} (ahead)")
        with torch.inference_mode():
            if stream == "rgb":
                token = self.engine.encode_rgb(image[None])[0]
            else:
                token = self._encode_tactile_many(image[None], MEMBERS.index(stream) - 1)[0]
        self._keep_ahead(stream, [frame], token[None])
        return True

    def encode_ahead_ticks(self, rgb: Sequence[np.ndarray], tactile_left: Sequence[np.ndarray],
                           tactile_right: Sequence[np.ndarray]) -> bool:
        """Encode the frames of several coming ticks, one engine call per stream (offline evaluation,
        where a recording's frames are all there); each tick's :meth:`step`, given these very arrays,
        uses the tokens. The episode's perturbation is applied tick by tick first, as :meth:`step`
        applies it. The stream keeps the last ``max(AHEAD_PER_STREAM, N)`` frames encoded ahead.

        Returns False, encoding nothing, before a background-subtracting encoder has its background
        (the episode's first tick). ModelError for sequences of different lengths; ImageError for a
        frame that is not an RGB image.
        """
        count = len(rgb)
        if len(tactile_left) != count or len(tactile_right) != count:
            raise ModelError(f"encode_ahead_ticks: {count} rgb, {len(tactile_left)} tactile_left and "
                             f"{len(tactile_right)} tactile_right frames")
        if count == 0 or (self.use_tactile and not self._tactile_ready()):
            return False
        ticks = []
        for k, frames in enumerate(zip(rgb, tactile_left, tactile_right)):
            where = f"tick {self._tick + k}"
            prepared = [self._prepare(frame, size, f"{where} {name} (ahead)")
                        for frame, size, name in zip(frames, (self.rgb_size, self.tactile_size, self.tactile_size),
                                                     MEMBERS)]
            ticks.append(self._perturbation.frames(*prepared))
        with torch.inference_mode():
            self._keep_ahead("rgb", rgb, self.engine.encode_rgb(np.stack([t[0] for t in ticks])))
            if self.use_tactile:
                for sensor, (name, given) in enumerate(zip(MEMBERS[1:], (tactile_left, tactile_right))):
                    tokens = self._encode_tactile_many(np.stack([t[1 + sensor] for t in ticks]), sensor)
                    self._keep_ahead(name, given, tokens)
        return True

    def _tactile_ready(self) -> bool:
        """Whether a tactile frame can be encoded outside its tick (it has the background it needs)."""
        return self.use_tactile and not (self._needs_background and self._background is None)

    def _keep_ahead(self, stream: str, frames: Sequence[np.ndarray], tokens: Tensor) -> None:
        kept = self._ahead[stream]
        kept.extend(zip(frames, tokens))
        del kept[:-max(AHEAD_PER_STREAM, len(frames))]

    def _take_ahead(self, stream: str, frame: np.ndarray) -> Tensor | None:
        """The token encoded ahead for this very ``frame`` (older ones of the stream are forgotten: their
        sets are gone; this one stays for a held set's repeated tick)."""
        kept = self._ahead[stream]
        for index, (given, token) in enumerate(kept):
            if given is frame:
                del kept[:index]
                return token
        return None

    def _allocate(self, dim: int) -> None:
        self._rings = {"rgb": _TokenRing(self._lengths["rgb"], dim, self._device, self._dtype)}
        if self.use_tactile:
            for name in ("tactile_left", "tactile_right"):
                self._rings[name] = _TokenRing(self._lengths["tactile"], dim, self._device, self._dtype)

    def _window(self, end_tick: int) -> tuple[WindowTokens, int]:
        """Window tokens ``(1, H_m, d)`` ending at ``end_tick`` and the stamp of its oldest member."""
        oldest: list[int] = []
        rgb_idx = self._perturbation.window(
            window_indices(end_tick, self.config.rgb_horizon, self._strides["rgb"])
        )
        rgb, rgb_stamps = self._rings["rgb"].gather(rgb_idx)
        oldest.append(int(rgb_stamps.min()))
        tactile: dict[str, Tensor | None] = {"tactile_left": None, "tactile_right": None}
        if self.use_tactile:
            tac_idx = self._perturbation.window(
                window_indices(end_tick, self.config.tactile_horizon, self._strides["tactile"])
            )
            for name in tactile:
                tactile[name], stamps = self._rings[name].gather(tac_idx)
                oldest.append(int(stamps.min()))
        return WindowTokens(rgb=rgb, **tactile), min(oldest)

    def _retain(self, event: EventRecord, end_tick: int) -> EventRecord:
        """Insert the window ending at ``end_tick`` for ``event``; the record completed with slot/span."""
        window, start_ns = self._window(end_tick)
        end_ns = int(self._rings["rgb"].stamps[end_tick % self._rings["rgb"].length])
        for name in ("tactile_left", "tactile_right"):
            if name in self._rings:
                end_ns = max(end_ns, int(self._rings[name].stamps[end_tick % self._rings[name].length]))
        slot = self.memory.add(
            window, tick=end_tick, stamp_ns=end_ns, skill_index=event.skill_index,
            outcome=event.outcome, progress=event.progress,
        )
        return _replace(event, retained_tick=end_tick, window_start_ns=start_ns, window_end_ns=end_ns,
                        memory_slot=slot, memory_size=len(self.memory))

    def _active(self, oracle_active: int | None) -> tuple[int, ActiveSource]:
        if self.active_source == "tracker":
            index = self.tracker.active_index
            return (-1 if index is None else index), self.tracker.source
        if oracle_active is None:
            raise ModelError(f"tick {self._tick}: active_source='oracle' needs oracle_active (-1 for none)")
        index = int(oracle_active)
        if not -1 <= index < self.task.num_skills:
            raise ModelError(f"tick {self._tick}: oracle_active {index} is outside -1..{self.task.num_skills - 1}")
        return index, "oracle"

    def step(
        self,
        rgb: np.ndarray,
        tactile_left: np.ndarray,
        tactile_right: np.ndarray,
        stamps_ns: Sequence[int],
        oracle_active: int | None = None,
    ) -> TickResult:
        """Process one synchronized tick (member stamps rgb, left, right) and return its outputs.

        ImageError for a frame that is not an RGB image; ModelError for stamps that are not three or go
        back in time and for an invalid ``oracle_active`` (both before any state changes), and for
        non-finite progress.
        """
        if len(stamps_ns) != 3:
            raise ModelError(f"tick {self._tick}: stamps_ns must hold 3 stamps (rgb, left, right), got {stamps_ns!r}")
        stamps = tuple(int(s) for s in stamps_ns)
        stamp_ns = max(stamps)
        if self._last_stamp_ns is not None and stamp_ns < self._last_stamp_ns:
            raise ModelError(
                f"tick {self._tick}: stamp {stamp_ns} is older than the previous tick's {self._last_stamp_ns}; "
                "reset the estimator when the input restarts"
            )
        tick = self._tick
        active, source = self._active(oracle_active)  # validated before any state changes
        started = time.perf_counter()
        ahead = [self._take_ahead(name, frame) for name, frame in zip(MEMBERS, (rgb, tactile_left, tactile_right))]
        rgb = self._prepare(rgb, self.rgb_size, f"tick {tick} rgb")
        left = self._prepare(tactile_left, self.tactile_size, f"tick {tick} tactile_left")
        right = self._prepare(tactile_right, self.tactile_size, f"tick {tick} tactile_right")
        rgb, left, right = self._perturbation.frames(rgb, left, right)
        num_skills = self.task.num_skills
        with torch.inference_mode():
            rgb_token, tactile_tokens = self._encode(rgb, left, right, ahead)
            if not self._rings:
                self._allocate(int(rgb_token.shape[-1]))
            self._rings["rgb"].write(tick, rgb_token, stamps[0])
            if tactile_tokens is not None:
                self._rings["tactile_left"].write(tick, tactile_tokens[0], stamps[1])
                self._rings["tactile_right"].write(tick, tactile_tokens[1], stamps[2])
            current, _ = self._window(tick)
            memory = self.memory.tokens(like=current)
            if memory is not None and self._perturbation.hides_memory:
                if self._blank_memory is None:
                    self._blank_memory = EventMemory(self.memory.capacity).tokens(like=current)  # all slots empty
                memory = self._blank_memory
            # One forward for all S skill queries: the (1, ...) window and memory are shared by the S
            # query rows (the model broadcasts batch 1, without copying the tokens S times).
            progress_t = self.engine.fuse(current, memory, self.skill_embeddings)  # (S,)
            progress = progress_t.detach().to(device="cpu", dtype=torch.float32).numpy().reshape(num_skills)
        latency_ms = (time.perf_counter() - started) * 1e3
        if not np.isfinite(progress).all():
            raise ModelError(f"tick {tick}: the model produced non-finite progress {progress.tolist()}")

        memory_size = len(self.memory)
        event, kind = self._detect(tick, stamp_ns, progress, active, source)
        if event is not None and (event.trigger == "revision" or kind == "replace"):
            self._forget_window(event.skill_index)
        # Deferred (jitter > 0) insertions due now, then this tick's own event: all after the outputs.
        due = [e for d, e in self._pending if d == tick]
        self._pending = [(d, e) for d, e in self._pending if d != tick]
        for pending in due:
            self._retain(pending, tick)
        if event is not None and kind == "confirm" and self._held_record is not None:
            # Announced now; its window entered the memory when the event was held.
            held = self._held_record
            event = _replace(event, retained_tick=held.retained_tick, window_start_ns=held.window_start_ns,
                             window_end_ns=held.window_end_ns, memory_slot=held.memory_slot,
                             memory_size=held.memory_size)
        elif event is not None:
            offset = self._perturbation.event_offset
            if offset > 0:
                event = _replace(event, retained_tick=tick + offset)
                self._pending.append((tick + offset, event))
            else:
                event = self._retain(event, max(0, tick + offset))
        if kind == "hold":
            self._held_record, event = event, None  # the tracker stays in the skill until it is confirmed
        elif event is not None:
            self._held_record = None
        self._tick += 1
        self._last_stamp_ns = stamp_ns
        return TickResult(
            tick=tick, stamp_ns=stamp_ns, progress=progress.astype(np.float32, copy=False),
            active_skill_index=active, active_source=source, event=event,
            memory_size=memory_size, latency_ms=latency_ms,
            encoded_ahead=sum(token is not None for token in ahead),
        )

    def _forget_window(self, skill_index: int) -> None:
        """Drop the window the revised event of ``skill_index`` retained (still pending, or the newest)."""
        pending = [i for i, (_, e) in enumerate(self._pending) if e.skill_index == skill_index]
        if pending:
            del self._pending[pending[-1]]
        else:
            self.memory.discard_newest(skill_index)

    def _detect(
        self, tick: int, stamp_ns: int, progress: np.ndarray, active: int, source: ActiveSource
    ) -> tuple[EventRecord | None, str]:
        """This tick's event, if any, and what to do with it: "event" (retain its window and announce it),
        "hold" (retain its window, announce it once confirmed: ``TaskSpec.confirm_level``), "confirm" (a
        held event announced; its window is already in memory) or "replace" (a held event confirmed with
        the other outcome: its window replaced by this tick's)."""
        if self.active_source == "oracle":
            if self._oracle_run is None or self._oracle_run[0] != active:
                self._oracle_run = (active, False)
            if self._oracle_run[1]:
                return None, "event"  # this annotated run already produced its event
        if self.active_source == "tracker" and (held := self.tracker.held) is not None:
            skill, held_outcome = held
            value = float(progress[skill])
            outcome = self.tracker.confirmation(value)
            if outcome is None:
                return None, "event"
            return (self._record(tick, stamp_ns, source, skill, outcome, value, "threshold",
                                 self.tracker.on_event(skill, outcome)),
                    "confirm" if outcome == held_outcome else "replace")
        if self.active_source == "tracker" and (revised := self.tracker.revision(progress)) is not None:
            return self._revised(tick, stamp_ns, progress, source, *revised), "event"
        if active < 0:
            return None, "event"
        value = float(progress[active])
        threshold = float(self.thresholds[active])
        trigger: EventTrigger = "threshold"
        allowed = self.active_source != "tracker" or self.tracker.threshold_allowed(value)
        if allowed and is_event(value, threshold):
            outcome = -1 if (self._conditional[active] and value < 0) else 1
            if self.active_source == "tracker" and self.tracker.holds(active):
                self.tracker.hold(active, outcome)
                return self._record(tick, stamp_ns, source, active, outcome, value, trigger, None), "hold"
        elif self.active_source == "tracker" and (found := self.tracker.successor_evidence(progress)) is not None:
            outcome, trigger = found[0], "successor"  # a missed event, recovered (off unless the task sets it)
        elif self.active_source == "tracker" and self.tracker.plateau(value):
            outcome, trigger = 1, "plateau"  # a stalled continuous skill (off unless the task sets it)
        else:
            return None, "event"
        if self.active_source == "tracker":
            next_index = self.tracker.on_event(active, outcome)
        else:
            self._oracle_run = (active, True)
            successor = self.task.skills[active].successor(outcome)
            next_index = None if successor is None else self.task.index(successor)
        return self._record(tick, stamp_ns, source, active, outcome, value, trigger, next_index), "event"

    def _record(self, tick: int, stamp_ns: int, source: ActiveSource, skill: int, outcome: int, value: float,
                trigger: EventTrigger, next_index: int | None) -> EventRecord:
        """The event of ``skill`` on ``tick``, before its window is retained."""
        return EventRecord(
            skill=self.task.skill_names[skill], skill_index=skill, outcome=outcome, progress=value,
            threshold=float(self.thresholds[skill]), tick=tick, stamp_ns=stamp_ns, source=source,
            next_skill=None if next_index is None else self.task.skill_names[next_index], retained_tick=tick,
            window_start_ns=None, window_end_ns=None, memory_slot=None, memory_size=len(self.memory),
            trigger=trigger,
        )

    def _revised(self, tick: int, stamp_ns: int, progress: np.ndarray, source: ActiveSource, skill: int,
                 outcome: int) -> EventRecord:
        """The event of a conditional skill whose outcome the tracker revised (SkillTracker.revision)."""
        next_index = self.tracker.on_revision()
        return self._record(tick, stamp_ns, source, skill, outcome, float(progress[skill]), "revision", next_index)


def _replace(event: EventRecord, **changes: Any) -> EventRecord:
    values = event.__dict__.copy()
    values.update(changes)
    return EventRecord(**values)


#: Offline, the frames of this many coming ticks are encoded in one engine call per stream.
AHEAD_TICKS = 32


def run_episode(
    estimator: OnlineEstimator,
    episode: Any,
    perturbation: Perturbation | None = None,
    start_skill: str | None = None,
    on_tick: Callable[[TickResult], None] | None = None,
    ahead_ticks: int = AHEAD_TICKS,
) -> EpisodeRun:
    """Run every tick of an exported episode (:class:`skillformer_core.recordings.dataset.EpisodeData`) causally.

    The estimator is reset first. In oracle mode the episode's annotated ``active`` array is the active
    skill. ``on_tick`` sees each :class:`TickResult` (progress bars, live plots).

    The frames of the next ``ahead_ticks`` ticks are encoded in one batched call per stream
    (:meth:`OnlineEstimator.encode_ahead_ticks`; a frame's token does not depend on the ticks before it,
    only the fusion and the events do), so the per-tick work is the fusion; the tokens equal the
    tick-by-tick ones to float rounding, and ``latency_ms`` of each tick includes its share of the batch.
    ``ahead_ticks`` 1 encodes tick by tick.
    """
    if isinstance(ahead_ticks, bool) or not isinstance(ahead_ticks, int) or ahead_ticks < 1:
        raise ConfigError(f"ahead_ticks must be an integer >= 1, got {ahead_ticks!r}")
    estimator.reset(start_skill=start_skill, perturbation=perturbation)
    num_ticks = int(episode.num_ticks)
    num_skills = estimator.task.num_skills
    progress = np.zeros((num_ticks, num_skills), dtype=np.float32)
    active = np.full(num_ticks, -1, dtype=np.int64)
    memory_size = np.zeros(num_ticks, dtype=np.int64)
    latency = np.zeros(num_ticks, dtype=np.float64)
    stamps = np.asarray(episode.stamps_ns, dtype=np.int64)  # (T, 3)
    oracle = np.asarray(episode.active, dtype=np.int64) if estimator.active_source == "oracle" else None
    events: list[EventRecord] = []
    streams = (episode.rgb, episode.tactile_left, episode.tactile_right)
    members: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []  # the coming ticks' frames, encoded ahead
    share_ms = 0.0
    for t in range(num_ticks):
        if not members:
            # Tick 0 alone: a background-subtracting encoder takes its background from the first tick.
            end = min(num_ticks, t + (1 if t == 0 else ahead_ticks))
            members = [(streams[0][k], streams[1][k], streams[2][k]) for k in range(t, end)]
            started = time.perf_counter()
            if len(members) > 1:
                estimator.encode_ahead_ticks(*([m[i] for m in members] for i in range(3)))
            share_ms = (time.perf_counter() - started) * 1e3 / len(members)
        rgb, left, right = members.pop(0)
        result = estimator.step(
            rgb, left, right, (int(stamps[t, 0]), int(stamps[t, 1]), int(stamps[t, 2])),
            oracle_active=None if oracle is None else int(oracle[t]),
        )
        progress[t] = result.progress
        active[t] = result.active_skill_index
        memory_size[t] = result.memory_size
        latency[t] = result.latency_ms + share_ms
        if result.event is not None:
            events.append(result.event)
        if on_tick is not None:
            on_tick(result)
    name = str(getattr(episode, "episode", getattr(episode, "name", "episode")))
    return EpisodeRun(
        episode=name, progress=progress, active=active, memory_size=memory_size, latency_ms=latency,
        tick_stamps_ns=stamps.max(axis=1) if num_ticks else np.zeros(0, dtype=np.int64),
        events=tuple(events),
    )
