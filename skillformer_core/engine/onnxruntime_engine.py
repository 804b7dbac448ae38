"""The ``onnxruntime`` engine: a tick's encoders and fusion as ONNX graphs run by ONNX Runtime (CPU).

The graphs (:mod:`.graphs`) are exported from the model on first use and cached keyed by the
checkpoint's hash (:mod:`.onnx_cache`). A freshly exported graph is checked against the torch model
on random inputs before it is used (an exporter that mistranslated an op would fail here, not on the
robot); a cached one is used only when its record and hash match, and a file that still fails to
load is exported again once.
"""

from __future__ import annotations

import copy
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import Tensor, nn

from ..errors import EngineError
from ..model.film import FiLMBaseline
from ..model.skillformer import SkillFormer, WindowTokens
from .graphs import EncoderGraph, FiLMFusionGraph, SkillFormerFusionGraph, stream_names
from .onnx_cache import CACHE_DIRNAME, GraphRecord, OnnxCache, checkpoint_key, model_key

__all__ = ["OnnxRuntimeEngine", "import_onnxruntime", "PARITY_TOLERANCE"]

#: Largest difference between a freshly exported graph and torch on random inputs, relative to the
#: output's scale (max(1, max |torch output|)); float32 reordering stays around 1e-6.
PARITY_TOLERANCE = 1e-4


def import_onnxruntime() -> Any:
    """The onnxruntime module, or an EngineError naming the package and the torch fallback."""
    try:
        import onnxruntime
    except ImportError as exc:
        raise EngineError(
            "engine 'onnxruntime' needs the onnxruntime package (pinned in requirements.txt: "
            f"pip install onnxruntime==1.32.0 onnx==1.23.2), or set engine: torch ({exc})"
        ) from exc
    return onnxruntime


def _numpy(t: Tensor) -> np.ndarray:
    return np.ascontiguousarray(t.detach().numpy())


class OnnxRuntimeEngine:
    """Runs a SkillFormer / FiLM model's per-tick calls through ONNX Runtime's CPU provider.

    ``model`` is the loaded model (float32, CPU; a copy is converted when it is not), ``cache`` where its
    graphs live. Use :meth:`for_checkpoint` (cache keyed by the checkpoint files) or :meth:`for_model`.
    ``num_threads``: ONNX Runtime intra-op threads (default: torch's thread count).
    ``records`` lists, per graph, whether it was exported now and why a cached one was not reused.
    """

    name = "onnxruntime"

    def __init__(self, model: nn.Module, cache: OnnxCache, num_threads: int | None = None) -> None:
        self._ort = import_onnxruntime()
        self.version = str(self._ort.__version__)
        if not isinstance(model, (SkillFormer, FiLMBaseline)):
            raise EngineError(f"engine 'onnxruntime' runs SkillFormer and FiLM models, not {type(model).__name__}; "
                              "set engine: torch")
        params = list(model.parameters())
        if any(p.dtype != torch.float32 or p.device.type != "cpu" for p in params):
            model = copy.deepcopy(model).to(device="cpu", dtype=torch.float32)
        self.model = model.eval()
        self.config = model.config
        self.cache = cache
        self.num_threads = int(num_threads or torch.get_num_threads())
        if self.num_threads < 1:
            raise EngineError(f"num_threads must be >= 1, got {num_threads}")
        self.use_tactile = model.tactile_encoder is not None
        self.needs_background = bool(model.tactile_needs_background)
        self.records: list[GraphRecord] = []
        self._sessions: dict[str, Any] = {}
        self._inputs: dict[str, list[str]] = {}
        self._rgb = self._session("rgb_encoder", *self._encoder_graph("rgb"))
        self._tactile = self._session("tactile_encoder", *self._encoder_graph("tactile")) if self.use_tactile else None

    # ------------------------------------------------------------------------------------ building
    @classmethod
    def for_checkpoint(cls, checkpoint_dir: str | Path, model: nn.Module, cache_dir: str | Path | None = None,
                       num_threads: int | None = None) -> "OnnxRuntimeEngine":
        """Graphs cached in ``<checkpoint>/onnx`` (or ``cache_dir``), keyed by the checkpoint files' hash."""
        checkpoint_dir = Path(checkpoint_dir)
        root = Path(cache_dir) if cache_dir else checkpoint_dir / CACHE_DIRNAME
        cache = OnnxCache(root, checkpoint_key(checkpoint_dir), f"checkpoint {checkpoint_dir}")
        return cls(model, cache, num_threads)

    @classmethod
    def for_model(cls, model: nn.Module, cache_dir: str | Path, num_threads: int | None = None) -> "OnnxRuntimeEngine":
        """Graphs of an in-memory model (no checkpoint files) in ``cache_dir``, keyed by its weights' hash."""
        return cls(model, OnnxCache(cache_dir, model_key(model), type(model).__name__), num_threads)

    def _options(self) -> Any:
        ort = self._ort
        options = ort.SessionOptions()
        options.intra_op_num_threads = self.num_threads
        options.inter_op_num_threads = 1
        options.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
        options.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
        options.log_severity_level = 3  # warnings about unused initializers are noise here
        # Idle pool threads sleep instead of spinning: on a 2-core machine a spinning thread takes the core
        # from the synchronizer, the drivers (or, in one process, torch's own threads) between two ticks.
        options.add_session_config_entry("session.intra_op.allow_spinning", "0")
        return options

    def _open(self, path: Path) -> Any:
        return self._ort.InferenceSession(str(path), self._options(), providers=["CPUExecutionProvider"])

    def _session(self, name: str, module: nn.Module, example: list[Tensor], inputs: list[str],
                 dynamic: dict[str, dict[int, str]] | None = None) -> Any:
        """A session of graph ``name``: the cached file when valid, else exported now and checked."""
        reason = self.cache.stale_reason(name)
        session = None
        if not reason:
            try:
                session = self._open(self.cache.onnx_path(name))
            except Exception as exc:  # noqa: BLE001 - onnxruntime raises its own exception types
                reason = f"onnxruntime could not load it ({exc})"
                self.cache.discard(name)
        exported = session is None
        if session is None:
            path = self.cache.export(name, module, example, inputs, ["output"], dynamic)
            try:
                session = self._open(path)
            except Exception as exc:  # noqa: BLE001
                raise EngineError(f"onnxruntime could not load the graph {path} just exported from "
                                  f"{self.cache.what}: {exc}; set engine: torch") from exc
            self._check(name, session, module, example, inputs)
        self.records.append(GraphRecord(name, self.cache.onnx_path(name), exported, reason if exported else ""))
        self._sessions[name] = session
        self._inputs[name] = inputs
        return session

    def _check(self, name: str, session: Any, module: nn.Module, example: list[Tensor], inputs: list[str]) -> None:
        with torch.no_grad():
            expected = module(*example).numpy()
        got = session.run(None, {n: _numpy(t) for n, t in zip(inputs, example)})[0]
        scale = max(1.0, float(np.abs(expected).max()))
        error = float(np.abs(got - expected).max()) if got.shape == expected.shape else float("inf")
        if not error <= PARITY_TOLERANCE * scale:
            self.cache.discard(name)
            raise EngineError(f"the ONNX graph {name} of {self.cache.what} differs from torch by {error:.3g} "
                              f"(shape {got.shape} vs {expected.shape}); set engine: torch")

    def _encoder_graph(self, stream: str) -> tuple[nn.Module, list[Tensor], list[str], dict[str, dict[int, str]]]:
        encoder_config = self.config.rgb_encoder if stream == "rgb" else self.config.tactile_encoder
        width, height = encoder_config.image_size
        count = 1 if stream == "rgb" else 2
        generator = torch.Generator().manual_seed(0)
        example = [torch.randint(0, 256, (count, height, width, 3), dtype=torch.uint8, generator=generator)]
        inputs = ["frames"]
        module = EncoderGraph(self.model, stream)
        if module.needs_background:
            example.append(torch.randint(0, 256, (count, height, width, 3), dtype=torch.uint8, generator=generator))
            inputs.append("background")
        dynamic = {name: {0: "frames"} for name in inputs}
        dynamic["output"] = {0: "frames"}
        return module, example, inputs, dynamic

    @staticmethod
    def fusion_name(num_skills: int, memory_slots: int | None) -> str:
        """File name of the fusion graph for S skills and K memory slots (None: no memory given)."""
        return f"fusion_s{num_skills}_" + ("nomemory" if memory_slots is None else f"k{memory_slots}")

    def prepare(self, num_skills: int, memory_slots: int | None) -> None:
        """Load (or export) the fusion graph for ``num_skills`` queries and ``memory_slots`` slots."""
        name = self.fusion_name(num_skills, memory_slots)
        if name in self._sessions:
            return
        model, config = self.model, self.config
        if isinstance(model, FiLMBaseline):
            memory_slots = None  # the baseline ignores memory
            name = self.fusion_name(num_skills, None)
            if name in self._sessions:
                return
            module: nn.Module = FiLMFusionGraph(model)
        else:
            if memory_slots is not None and model.num_slots == 0:
                memory_slots = None  # a model without memory slots never reads the memory
                name = self.fusion_name(num_skills, None)
                if name in self._sessions:
                    return
            module = SkillFormerFusionGraph(model, memory_slots)
        generator = torch.Generator().manual_seed(0)
        skills = torch.randn(num_skills, config.text_dim, generator=generator)
        example = [skills / skills.norm(dim=1, keepdim=True)]
        inputs = ["skill_embeddings"]
        horizons = {"rgb": config.rgb_horizon, "tactile_left": config.tactile_horizon,
                    "tactile_right": config.tactile_horizon}
        streams = stream_names(self.use_tactile)
        for stream in streams:
            example.append(torch.randn(1, horizons[stream], config.d_model, generator=generator))
            inputs.append(stream)
        if memory_slots is not None:
            for stream in streams:
                example.append(torch.randn(1, memory_slots, horizons[stream], config.d_model, generator=generator))
                inputs.append(f"memory_{stream}")
        self._session(name, module, example, inputs)

    # ------------------------------------------------------------------------------------ per tick
    def encode_rgb(self, frames: np.ndarray) -> Tensor:
        """uint8 ``(N, H, W, 3)`` at the encoder size -> tokens ``(N, d)``."""
        (out,) = self._rgb.run(None, {"frames": np.ascontiguousarray(frames)})
        return torch.from_numpy(out)

    def encode_tactile(self, frames: np.ndarray, background: np.ndarray | None = None) -> Tensor:
        """uint8 ``(N, h, w, 3)`` (and each frame's background, same shape) -> tokens ``(N, d)``."""
        if self._tactile is None:
            raise EngineError("encode_tactile: this model was built with use_tactile=False")
        feeds = {"frames": np.ascontiguousarray(frames)}
        if self.needs_background:
            if background is None:
                raise EngineError("this tactile encoder subtracts a background: pass each frame's no-contact frame")
            feeds["background"] = np.ascontiguousarray(background)
        (out,) = self._tactile.run(None, feeds)
        return torch.from_numpy(out)

    def fuse(self, current: WindowTokens, memory: WindowTokens | None, skill_embeddings: Tensor) -> Tensor:
        """Progress ``(S,)`` of every skill for one window ``(1, H_m, d)`` and memory ``(1, K, H_m, d)``."""
        slots = None if memory is None else int(memory.rgb.shape[1])
        if isinstance(self.model, FiLMBaseline) or (slots is not None and self.model.num_slots == 0):
            slots, memory = None, None
        name = self.fusion_name(int(skill_embeddings.shape[0]), slots)
        if name not in self._sessions:
            self.prepare(int(skill_embeddings.shape[0]), slots)
        feeds = {"skill_embeddings": _numpy(skill_embeddings)}
        for stream in stream_names(self.use_tactile):
            feeds[stream] = _numpy(getattr(current, stream))
            if memory is not None:
                feeds[f"memory_{stream}"] = _numpy(getattr(memory, stream))
        (out,) = self._sessions[name].run(None, feeds)
        return torch.from_numpy(out)
