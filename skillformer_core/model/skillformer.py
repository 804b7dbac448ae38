"""SkillFormer: skill-conditioned fusion of RGB, dual tactile and event-memory tokens (paper, Sec. 3).

Read top to bottom: the token containers, the shared visuotactile front end (encoders + projections +
learned embeddings), then the fusion model.

Shapes (d = ``d_model``, E = ``text_dim``, H_rgb / H_tac = horizons, K = event slots, B = batch):

    encode_rgb:      (N, 3, H, W) in [0, 1] -> (N, d)      CLS/pooled feature -> P_rgb
    encode_tactile:  (N, 3, h, w) in [0, 1] -> (N, d)      shared by both sensors; P_tac has a LayerNorm
    current window:  WindowTokens(rgb (B, H_rgb, d), tactile_left (B, H_tac, d), tactile_right (B, H_tac, d))
    memory:          WindowTokens(rgb (B, K, H_rgb, d), tactile_* (B, K, H_tac, d)), slots oldest first
    fuse:            -> (B,) progress in [-1, 1]

Each observation token is ``feature + eta_time[j] + eta_modality[m] + eta_segment[s]`` (Eq. 2), where j
is the position in its window (oldest .. newest), m in {rgb, tactile_left, tactile_right} and s = 0 for
the current window or k = 1..K for event slot k in chronological order. The sequence
``[q_k; current tokens; memory tokens; z_out]`` goes through a bidirectional transformer; the state
token's output is layer-normalised (Eq. 3) and a head + tanh gives the progress of the queried skill.
With ``ModelConfig.context_attention = "skill_independent"`` (beyond the paper) the current and memory
tokens attend only to each other, so their layers are the same for every queried skill.

Empty event slots (fewer than K events so far, or warm-up training) keep their slot in the sequence
with all-zero features but their embeddings, as in the paper ("event slots present but zeroed").
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from ..errors import ModelError
from .config import ModelConfig
from .encoders import FrameEncoder, build_encoder

__all__ = [
    "MODALITY_RGB",
    "MODALITY_TACTILE_LEFT",
    "MODALITY_TACTILE_RIGHT",
    "WindowTokens",
    "WindowFrames",
    "VisuotactileBase",
    "SkillFormer",
    "build_model",
    "context_attention_mask",
    "skill_independent_transformer",
]

# Rows of the modality embedding table.
MODALITY_RGB, MODALITY_TACTILE_LEFT, MODALITY_TACTILE_RIGHT = 0, 1, 2



def state_token_transformer(encoder: nn.TransformerEncoder, query: Tensor, context: Tensor) -> Tensor:
    """The last token's output of ``encoder`` over ``[query; context]``, computing only what it needs.

    Equal (to float rounding) to ``encoder(torch.cat([query, context.expand(B, -1, -1)], 1))[:, -1]`` for
    a stack of pre-LN, no-mask ``nn.TransformerEncoderLayer`` in eval mode, with two exact savings that
    matter when all S skills of a task are queried against one window every tick:

    - first layer: the context tokens (current window, memory, state token) are the same for every
      query, so their LayerNorm and Q/K/V projections are computed once (``context`` batch 1) rather
      than S times; only the query token's are per skill;
    - last layer: only the state token's output is read, so its query, attention row, out-projection
      and feed-forward are computed for that one token (keys and values still come from all tokens).

    ``query (B, 1, d)``, ``context (1|B, L-1, d)`` whose last row is the state token -> ``(B, d)``.
    """
    batch, d = query.shape[0], query.shape[-1]
    layers = list(encoder.layers)
    x: Tensor | None = None  # (B, L, d) once the tokens differ per query
    for index, layer in enumerate(layers):
        if not layer.norm_first or layer.self_attn.in_proj_weight is None:
            raise ModelError("state_token_transformer needs pre-LN layers with a packed in-projection")
        attn = layer.self_attn
        heads = attn.num_heads
        last = index == len(layers) - 1
        weight, bias = attn.in_proj_weight, attn.in_proj_bias
        if x is None:  # first layer: project the shared context once
            qkv = torch.cat([F.linear(layer.norm1(query), weight, bias),
                             F.linear(layer.norm1(context), weight, bias).expand(batch, -1, -1)], dim=1)
            residual = torch.cat([query, context.expand(batch, -1, -1)], dim=1)
        else:
            qkv = F.linear(layer.norm1(x), weight, bias)
            residual = x
        q, k, v = qkv.split(d, dim=-1)
        if last:
            q, residual = q[:, -1:], residual[:, -1:]

        def split_heads(t: Tensor) -> Tensor:  # (B, n, d) -> (B, heads, n, d / heads)
            return t.unflatten(-1, (heads, d // heads)).transpose(1, 2)

        mixed = F.scaled_dot_product_attention(split_heads(q), split_heads(k), split_heads(v))
        x = residual + attn.out_proj(mixed.transpose(1, 2).flatten(-2))
        x = x + layer.linear2(layer.activation(layer.linear1(layer.norm2(x))))
    assert x is not None and x.shape == (batch, 1, d)
    return x[:, 0]


def _attend(layer: nn.TransformerEncoderLayer, queries: Tensor, keys: Tensor, values: Tensor) -> Tensor:
    """Multi-head attention of ``queries (B, n, d)`` over ``keys`` / ``values (B, m, d)`` (projected, not
    yet split), with ``layer``'s out-projection: ``(B, n, d)``. Plain matmul / softmax, so the ONNX
    exporter translates it as it is. In training mode the attention weights get the layer's attention
    dropout, as ``nn.MultiheadAttention`` gives them (in eval mode nothing is added to the graph)."""
    heads = layer.self_attn.num_heads
    d = queries.shape[-1]

    def split_heads(t: Tensor) -> Tensor:  # (B, n, d) -> (B, heads, n, d / heads)
        return t.unflatten(-1, (heads, d // heads)).transpose(1, 2)

    scores = torch.matmul(split_heads(queries), split_heads(keys).transpose(-1, -2)) * (d // heads) ** -0.5
    weights = torch.softmax(scores, dim=-1)
    if layer.training and layer.self_attn.dropout > 0.0:
        weights = F.dropout(weights, layer.self_attn.dropout, training=True)
    mixed = torch.matmul(weights, split_heads(values))  # (B, heads, n, d / heads)
    return layer.self_attn.out_proj(mixed.transpose(1, 2).flatten(-2))


def _per_query(context_rows: Tensor, batch: int) -> Tensor:
    """``(Bc, M, d)`` context rows for ``batch`` query rows grouped by context (Bc divides batch: query
    rows ``b * q .. b * q + q - 1`` read context ``b``); batch 1 is broadcast without a copy."""
    if context_rows.shape[0] == batch:
        return context_rows
    if context_rows.shape[0] == 1:
        return context_rows.expand(batch, -1, -1)
    return context_rows.repeat_interleave(batch // context_rows.shape[0], dim=0)


def skill_independent_transformer(encoder: nn.TransformerEncoder, query: Tensor, context: Tensor,
                                  state: Tensor) -> Tensor:
    """The state token's output of ``encoder`` over ``[query; context; state]`` with
    ``ModelConfig.context_attention = "skill_independent"``: the context tokens attend only to each other,
    the query and the state token to every token (:func:`context_attention_mask`).

    The context's layers then do not depend on the query, so they are computed once per context for all
    its queries and each query adds its two tokens' rows; in the last layer only the state token's row,
    and the context's keys and values alone. Equal (to float rounding) to
    ``encoder(tokens, mask=context_attention_mask(...))[:, -1]`` for pre-LN layers, in eval mode and, with
    the layers' dropout (other draws than the whole sequence's), in training: a training step with
    several queries per window computes each window's context once.

    ``query (B, 1, d)``, ``context (Bc, M, d)`` with Bc = 1 (shared by all queries) or dividing B (the
    queries grouped by context), ``state (1, 1, d)`` -> ``(B, d)``.
    """
    batch, d = query.shape[0], query.shape[-1]
    if batch % context.shape[0]:
        raise ModelError(f"skill_independent_transformer: context batch {context.shape[0]} does not divide the "
                         f"{batch} queries")
    layers = list(encoder.layers)
    x = torch.cat([query, state.expand(batch, -1, -1)], dim=1)  # (B, 2, d): the per-query rows
    c = context  # (Bc, M, d)
    for index, layer in enumerate(layers):
        if not layer.norm_first or layer.self_attn.in_proj_weight is None:
            raise ModelError("skill_independent_transformer needs pre-LN layers with a packed in-projection")
        weight, bias = layer.self_attn.in_proj_weight, layer.self_attn.in_proj_bias
        last = index == len(layers) - 1
        q_x, k_x, v_x = F.linear(layer.norm1(x), weight, bias).split(d, dim=-1)  # (B, 2, d) each
        if last:  # the context's queries are not needed: project its keys and values only
            k_c, v_c = F.linear(layer.norm1(c), weight[d:], bias[d:]).split(d, dim=-1)  # (Bc, M, d) each
        else:
            q_c, k_c, v_c = F.linear(layer.norm1(c), weight, bias).split(d, dim=-1)  # (Bc, M, d) each
        keys = torch.cat([k_x, _per_query(k_c, batch)], dim=1)  # (B, 2 + M, d)
        values = torch.cat([v_x, _per_query(v_c, batch)], dim=1)
        if last:  # only the state token's output is read
            x = x[:, -1:] + layer.dropout1(_attend(layer, q_x[:, -1:], keys, values))  # (B, 1, d)
        else:
            x = x + layer.dropout1(_attend(layer, q_x, keys, values))  # (B, 2, d)
            c = c + layer.dropout1(_attend(layer, q_c, k_c, v_c))  # (Bc, M, d): the context among itself
            c = c + _feed_forward(layer, c)
        x = x + _feed_forward(layer, x)
    return x[:, -1]


def _feed_forward(layer: nn.TransformerEncoderLayer, x: Tensor) -> Tensor:
    """A pre-LN layer's feed-forward block with its dropouts (identities in eval mode)."""
    return layer.dropout2(layer.linear2(layer.dropout(layer.activation(layer.linear1(layer.norm2(x))))))


def context_attention_mask(length: int, device: torch.device | None = None) -> Tensor:
    """``(L, L)`` bool attention mask of ``context_attention = "skill_independent"`` for a sequence
    ``[query; context; state]`` of ``length`` tokens: True where attention is not allowed -- a context
    token (rows 1 .. L-2) attending to the query (column 0) or the state token (column L-1)."""
    mask = torch.zeros(length, length, dtype=torch.bool, device=device)
    mask[1:-1, 0] = True
    mask[1:-1, -1] = True
    return mask


def progress_output(raw: Tensor, activation: str, training: bool) -> Tensor:
    """Map the head's raw output into [-1, 1] (``ModelConfig.output_activation``).

    "tanh" squashes in both modes. "clamp" leaves the output linear while training (so a target of
    exactly +-1 is reachable and its gradient does not vanish) and clamps it to [-1, 1] in eval mode,
    which is what evaluation, event selection and the live node run.
    """
    if activation == "tanh":
        return torch.tanh(raw)
    if activation == "clamp":
        return raw if training else raw.clamp(-1.0, 1.0)
    raise ModelError(f"unknown output activation {activation!r}")

@dataclass
class WindowTokens:
    """Encoded observation window(s): the fusion's input. The model never sees images here.

    Current window: ``rgb (B, H_rgb, d)``, ``tactile_* (B, H_tac, d)`` (None when the model has no
    tactile input). Memory: the same with a slot axis after the batch, ``(B, K, H, d)``. ``B`` may be 1
    to share one window across a batch of skill queries (expanded, not copied).
    """

    rgb: Tensor
    tactile_left: Tensor | None = None
    tactile_right: Tensor | None = None

    @property
    def batch_size(self) -> int:
        return int(self.rgb.shape[0])

    def to(self, dtype: torch.dtype) -> "WindowTokens":
        def cast(t: Tensor | None) -> Tensor | None:
            return None if t is None else t.to(dtype)

        return WindowTokens(cast(self.rgb), cast(self.tactile_left), cast(self.tactile_right))  # type: ignore[arg-type]


@dataclass
class WindowFrames:
    """Raw frames of observation window(s), for training (``forward``) and token caching.

    ``rgb (*L, H_rgb, 3, H, W)``, ``tactile_* (*L, H_tac, 3, h, w)`` float in [0, 1], where the leading
    dims ``L`` are ``(B,)`` for the current window and ``(B, K)`` for memory windows.
    """

    rgb: Tensor
    tactile_left: Tensor | None = None
    tactile_right: Tensor | None = None


class VisuotactileBase(nn.Module):
    """What SkillFormer and the FiLM baseline share: encoders, projections P_m, text projection and the
    temporal / modality embeddings, so both consume the same tokens and train with the same code."""

    #: Event slots the model has embeddings for (0: no memory tokens).
    num_slots: int = 0
    #: ``ModelConfig.memory_event_tags``: the embedding of the event that retained a slot's window (see
    #: :meth:`SkillFormer.event_tag`); ``False`` for models without them (FiLM, no memory).
    has_event_tags: bool = False

    def __init__(self, config: ModelConfig, load_pretrained: bool = True) -> None:
        super().__init__()
        d = config.d_model
        self.rgb_encoder: FrameEncoder = build_encoder(config.rgb_encoder, load_pretrained)
        self.rgb_proj = nn.Linear(self.rgb_encoder.feature_dim, d)
        self.tactile_encoder: FrameEncoder | None = None
        self.tactile_proj: nn.Module | None = None
        if config.use_tactile:
            self.tactile_encoder = build_encoder(config.tactile_encoder, load_pretrained)
            # One projection for both sensors, with the paper's LayerNorm.
            self.tactile_proj = nn.Sequential(nn.Linear(self.tactile_encoder.feature_dim, d), nn.LayerNorm(d))
        self.skill_proj = nn.Linear(config.text_dim, d)
        # Each modality gets its own temporal table: H and stride differ, so position j means a
        # different age of the frame for RGB and for touch.
        self.rgb_time = nn.Parameter(torch.zeros(config.rgb_horizon, d))
        self.tactile_time = nn.Parameter(torch.zeros(config.tactile_horizon, d)) if config.use_tactile else None
        self.modality = nn.Parameter(torch.zeros(3, d))
        # Record the resolved encoder architectures so a checkpoint rebuilds them without weights_dir.
        self.config = dataclasses.replace(
            config,
            rgb_encoder=dataclasses.replace(config.rgb_encoder, backbone_config=self.rgb_encoder.backbone_config),
            tactile_encoder=(
                dataclasses.replace(config.tactile_encoder, backbone_config=self.tactile_encoder.backbone_config)
                if self.tactile_encoder is not None else config.tactile_encoder
            ),
        )
        self.num_window_tokens = config.rgb_horizon + (2 * config.tactile_horizon if config.use_tactile else 0)

    # ------------------------------------------------------------------------------- properties
    @property
    def dtype(self) -> torch.dtype:
        return self.modality.dtype

    @property
    def device(self) -> torch.device:
        return self.modality.device

    @property
    def tactile_needs_background(self) -> bool:
        """True when tactile frames need a per-sensor no-contact background (FAF encoder)."""
        return self.tactile_encoder is not None and self.tactile_encoder.needs_background

    def _init_embeddings(self) -> None:
        for p in (self.rgb_time, self.tactile_time, self.modality):
            if p is not None:
                nn.init.normal_(p, std=0.02)

    # ------------------------------------------------------------------------------- encoding
    def encode_rgb(self, frames: Tensor) -> Tensor:
        """``(N, 3, H, W)`` float in [0, 1] -> ``(N, d)`` projected per-frame RGB tokens (no embeddings)."""
        tokens = self.rgb_proj(self.rgb_encoder(frames.to(self.rgb_proj.weight.dtype)))
        return tokens.to(self.dtype)  # encoders may run in another precision than the fusion

    def encode_tactile(self, frames: Tensor, background: Tensor | None = None, sensor: str | None = None) -> Tensor:
        """``(N, 3, h, w)`` float in [0, 1] -> ``(N, d)``; the same encoder and projection for both sensors.

        ``background`` / ``sensor`` are only used by the FAF encoder (see :class:`faf.FAFEncoder`).
        """
        if self.tactile_encoder is None or self.tactile_proj is None:
            raise ModelError("encode_tactile: this model was built with use_tactile=False")
        dtype = self.tactile_proj[0].weight.dtype
        frames = frames.to(dtype)
        if self.tactile_encoder.needs_background:
            background = None if background is None else background.to(dtype)
            feats = self.tactile_encoder(frames, background=background, sensor=sensor)
        else:
            feats = self.tactile_encoder(frames)
        return self.tactile_proj(feats).to(self.dtype)

    def set_encoder_dtype(self, dtype: torch.dtype) -> None:
        """Run the frame encoders and their projections in ``dtype`` while the fusion keeps its own
        precision (e.g. fp32 convolutions, which have no fast bf16 path on many CPUs, feeding a bf16
        fusion transformer); tokens are cast to the fusion's dtype on the way out."""
        modules = [self.rgb_encoder, self.rgb_proj]
        if self.tactile_encoder is not None and self.tactile_proj is not None:
            modules += [self.tactile_encoder, self.tactile_proj]
        for module in modules:
            module.to(dtype)

    def encode_window(
        self,
        frames: WindowFrames,
        valid: Tensor | None = None,
        background_left: Tensor | None = None,
        background_right: Tensor | None = None,
    ) -> WindowTokens:
        """Encode window(s) of frames into :class:`WindowTokens` with the same leading dims ``L``.

        ``valid`` (bool, shape ``L``) marks the windows to encode; the others get all-zero tokens without
        running the encoders (empty event slots cost nothing). ``background_*`` ``(B, 3, h, w)``: FAF
        backgrounds per sample, shared by all windows (current and memory) of sample b; required with a
        FAF tactile encoder, since a batch mixes episodes.
        """
        rgb = frames.rgb
        if rgb.ndim < 5 or rgb.shape[-4] != self.config.rgb_horizon or rgb.shape[-3] != 3:
            raise ModelError(f"WindowFrames.rgb must be (B[, K], {self.config.rgb_horizon}, 3, H, W), "
                             f"got {tuple(rgb.shape)}")
        leading = tuple(int(n) for n in rgb.shape[:-4])
        num_windows = int(torch.tensor(leading).prod())
        # Which sample b each flattened window belongs to (to pick its background).
        owners = torch.arange(leading[0], device=rgb.device).repeat_interleave(num_windows // leading[0])
        selected = None
        if valid is not None:
            if tuple(valid.shape) != leading or valid.dtype != torch.bool:
                raise ModelError(f"valid must be bool with shape {leading}, got {valid.dtype} {tuple(valid.shape)}")
            selected = valid.reshape(-1).nonzero().squeeze(1)  # (n_valid,) flat window indices

        rgb_tokens = self._encode_stream(rgb, self.config.rgb_horizon, leading, selected, owners,
                                         lambda images, _: self.encode_rgb(images), None)
        if self.tactile_encoder is None:
            return WindowTokens(rgb_tokens)
        h_tac = self.config.tactile_horizon
        streams = []
        for name, stream, background in (("tactile_left", frames.tactile_left, background_left),
                                         ("tactile_right", frames.tactile_right, background_right)):
            if stream is None:
                raise ModelError(f"WindowFrames.{name} is required by a model with use_tactile=True")
            if tuple(stream.shape[:-4]) != leading or stream.shape[-4] != h_tac:
                raise ModelError(f"WindowFrames.{name} must be ({', '.join(map(str, leading))}, {h_tac}, 3, h, w), "
                                 f"got {tuple(stream.shape)}")
            if self.tactile_needs_background and background is None:
                raise ModelError(f"the FAF tactile encoder needs background_{name.split('_')[1]} ({leading[0]}, 3, h, w)")
            if background is not None and (background.ndim != 4 or background.shape[0] != leading[0]):
                raise ModelError(f"background for {name} must be ({leading[0]}, 3, h, w), got {tuple(background.shape)}")
            streams.append(self._encode_stream(stream, h_tac, leading, selected, owners,
                                               lambda images, bg: self.encode_tactile(images, background=bg),
                                               background))
        return WindowTokens(rgb_tokens, streams[0], streams[1])

    def _encode_stream(self, stream: Tensor, horizon: int, leading: tuple[int, ...], selected: Tensor | None,
                       owners: Tensor, encode, background: Tensor | None) -> Tensor:
        """One modality of :meth:`encode_window`: ``(*L, H_m, 3, h, w)`` frames -> ``(*L, H_m, d)`` tokens."""
        d = self.config.d_model
        num_windows = owners.shape[0]
        flat = stream.reshape(num_windows, horizon, *stream.shape[-3:])  # (W, H_m, 3, h, w)
        if selected is not None:
            flat, owners = flat[selected], owners[selected]  # (n, H_m, 3, h, w): valid windows only
        n = flat.shape[0]
        if n == 0:
            out = torch.zeros(0, horizon, d, dtype=self.dtype, device=stream.device)
        else:
            images = flat.reshape(n * horizon, *flat.shape[-3:])  # (n * H_m, 3, h, w)
            if background is not None:
                background = background[owners].repeat_interleave(horizon, dim=0)  # (n * H_m, 3, h, w)
            out = encode(images, background).reshape(n, horizon, d)  # (n, H_m, d)
        if selected is not None:
            full = torch.zeros(num_windows, horizon, d, dtype=out.dtype, device=out.device)
            full[selected] = out  # invalid windows stay all-zero
            out = full
        return out.reshape(*leading, horizon, d)  # (*L, H_m, d)

    def fuse(
        self,
        current: WindowTokens,
        memory: WindowTokens | None,
        skill_embedding: Tensor,
        memory_valid: Tensor | None = None,
    ) -> Tensor:
        """Progress ``(B,)`` in [-1, 1] of each queried skill.

        ``skill_embedding (B, E)``: frozen text embeddings of the queried skills. ``current`` / ``memory``
        may have batch 1 to be shared by all B queries (the online case: one window, all skills).
        ``memory=None`` means no event yet: all slots empty. ``memory_valid (B|1, K)`` bool zeroes the
        features of invalid slots (they must be zero anyway). A model without event memory ignores
        ``memory`` and ``memory_valid``.
        """
        skill = self.skill_proj(self._check_skill_embedding(skill_embedding))  # (B, d)
        return self._fuse(current, memory, skill, memory_valid)

    def _fuse(self, current: WindowTokens, memory: WindowTokens | None, skill: Tensor,
              memory_valid: Tensor | None) -> Tensor:  # pragma: no cover - implemented by subclasses
        """:meth:`fuse` with the queried skills already projected: ``skill (B, d)``."""
        raise NotImplementedError

    # ------------------------------------------------------------------------------- token helpers
    def window_embeddings(self) -> Tensor:
        """``(N_win, d)``: temporal + modality embedding of each token of one window, in sequence order
        rgb (oldest..newest), tactile_left (oldest..newest), tactile_right (oldest..newest)."""
        parts = [self.rgb_time + self.modality[MODALITY_RGB]]  # (H_rgb, d)
        if self.tactile_time is not None:
            parts.append(self.tactile_time + self.modality[MODALITY_TACTILE_LEFT])  # (H_tac, d)
            parts.append(self.tactile_time + self.modality[MODALITY_TACTILE_RIGHT])  # (H_tac, d)
        return torch.cat(parts, dim=0)

    def _check_skill_embedding(self, skill_embedding: Tensor) -> Tensor:
        if skill_embedding.ndim != 2 or skill_embedding.shape[1] != self.config.text_dim:
            raise ModelError(
                f"skill_embedding must be (B, {self.config.text_dim}), got {tuple(skill_embedding.shape)}"
            )
        return skill_embedding.to(self.dtype)

    def _window_features(self, window: WindowTokens, slot_axis: bool, what: str) -> Tensor:
        """Concatenate a window's token streams: ``(B[, K], N_win, d)``, checking every shape."""
        extra = 1 if slot_axis else 0
        d = self.config.d_model
        expected = [("rgb", window.rgb, self.config.rgb_horizon)]
        if self.tactile_encoder is not None:
            expected += [("tactile_left", window.tactile_left, self.config.tactile_horizon),
                         ("tactile_right", window.tactile_right, self.config.tactile_horizon)]
        lead = tuple(window.rgb.shape[: 1 + extra])
        streams = []
        for name, tensor, horizon in expected:
            if tensor is None:
                raise ModelError(f"{what}.{name} is required by a model with use_tactile=True")
            want = "(B, K, H, d)" if slot_axis else "(B, H, d)"
            if tensor.ndim != 3 + extra or tuple(tensor.shape[: 1 + extra]) != lead or \
                    tensor.shape[-2] != horizon or tensor.shape[-1] != d:
                raise ModelError(f"{what}.{name} must be {want} with H={horizon}, d={d}, leading dims {lead}; "
                                 f"got {tuple(tensor.shape)}")
            streams.append(tensor.to(self.dtype))
        return torch.cat(streams, dim=-2)  # (B[, K], N_win, d)

    def forward(
        self,
        current: WindowFrames,
        memory: WindowFrames | None,
        skill_embedding: Tensor,
        memory_valid: Tensor | None = None,
        background_left: Tensor | None = None,
        background_right: Tensor | None = None,
    ) -> Tensor:
        """Frames -> progress ``(B,)``: encodes the windows (memory slots marked invalid are not encoded, and
        a model without memory slots encodes none) and fuses. Convenience for training; online code encodes
        each frame once and calls :meth:`fuse`."""
        cur_tokens = self.encode_window(current, background_left=background_left, background_right=background_right)
        mem_tokens = None
        if self.num_slots > 0 and memory is not None:
            mem_tokens = self.encode_window(memory, valid=memory_valid, background_left=background_left,
                                            background_right=background_right)
        return self.fuse(cur_tokens, mem_tokens, skill_embedding, memory_valid)


class SkillFormer(VisuotactileBase):
    """The paper's model: ``[q_k; Z_t; E(M_t); z_out]`` -> bidirectional transformer -> LN -> head -> tanh.

    In eval mode :meth:`fuse` computes only what the state token's output needs
    (:func:`state_token_transformer`); set ``state_token_inference = False`` to run the whole sequence
    through the transformer instead (same result to float rounding; for benchmarks and checks).
    """

    state_token_inference: bool = True

    def __init__(self, config: ModelConfig, load_pretrained: bool = True) -> None:
        if config.fusion != "attention":
            raise ModelError(f"SkillFormer needs ModelConfig.fusion='attention', got {config.fusion!r}; use build_model")
        super().__init__(config, load_pretrained)
        d = config.d_model
        self.num_slots = config.memory_slots if config.use_memory else 0
        # Row 0: the current window; row k: event slot k (1 = oldest retained event).
        self.segment = nn.Parameter(torch.zeros(1 + self.num_slots, d))
        self.state_token = nn.Parameter(torch.zeros(1, 1, d))
        # ModelConfig.memory_gate: tanh(0) = 0, so a fresh model sees empty-looking slots.
        self.memory_gate = nn.Parameter(torch.zeros(1)) if config.memory_gate and self.num_slots > 0 else None
        # ModelConfig.memory_event_tags: zero at the start, so the slots read as without them.
        self.has_event_tags = bool(config.memory_event_tags and self.num_slots > 0)
        if self.has_event_tags:
            self.event_skill = nn.Linear(config.text_dim, d, bias=False)
            self.event_outcome = nn.Parameter(torch.zeros(d))
            nn.init.zeros_(self.event_skill.weight)
        layer = nn.TransformerEncoderLayer(
            d_model=d,
            nhead=config.n_heads,
            dim_feedforward=config.ff_mult * d,
            dropout=config.dropout,
            activation="gelu",
            batch_first=True,
            norm_first=True,  # pre-LN: stable without warm-up tricks; the final LN is the paper's LN
        )
        self.transformer = nn.TransformerEncoder(layer, num_layers=config.n_layers, enable_nested_tensor=False)
        self.out_norm = nn.LayerNorm(d)
        self.head = nn.Sequential(nn.Linear(d, d), nn.GELU(), nn.Linear(d, 1))
        self._init_embeddings()
        nn.init.normal_(self.segment, std=0.02)
        nn.init.normal_(self.state_token, std=0.02)

        assert self.segment.shape == (1 + self.num_slots, d)
        assert self.window_embeddings().shape == (self.num_window_tokens, d)
        assert (self.tactile_encoder is None) == (not config.use_tactile)

    def sequence_length(self, num_slots: int | None = None) -> int:
        """Tokens in the fusion sequence: query + current window + memory slots + state token."""
        slots = self.num_slots if num_slots is None else num_slots
        return 1 + self.num_window_tokens * (1 + slots) + 1

    def gate_memory(self, features: Tensor) -> Tensor:
        """Memory-slot features as the fusion adds their embeddings to them: scaled by ``tanh(g)`` with
        ``ModelConfig.memory_gate``, unchanged without it. The one place both fusion paths (this module and
        the exported graph) take them from."""
        if self.memory_gate is None:
            return features
        return features * torch.tanh(self.memory_gate).to(features.dtype)

    def event_tag(self, skill_embedding: Tensor, outcome: Tensor) -> Tensor:
        """The embedding added to every token of an event slot (``ModelConfig.memory_event_tags``): the
        projected text embedding of the skill whose event retained the window plus ``outcome`` (+1 / -1)
        times a learned vector. ``skill_embedding (..., E)``, ``outcome (...)`` -> ``(..., d)``; an empty
        slot (zero embedding, outcome 0) gets zero. ModelError for a model without event tags."""
        if not self.has_event_tags:
            raise ModelError("this model has no event tags (ModelConfig.memory_event_tags is False)")
        embedding = skill_embedding.to(self.dtype)
        return self.event_skill(embedding) + outcome.to(self.dtype).unsqueeze(-1) * self.event_outcome

    def empty_memory(self, batch_size: int = 1, num_slots: int | None = None) -> WindowTokens:
        """All-zero memory tokens (no events yet) with ``num_slots`` (default: all) slots."""
        k = self.num_slots if num_slots is None else num_slots
        d, dev, dt = self.config.d_model, self.device, self.dtype
        rgb = torch.zeros(batch_size, k, self.config.rgb_horizon, d, device=dev, dtype=dt)
        if self.tactile_encoder is None:
            return WindowTokens(rgb)
        tac = torch.zeros(batch_size, k, self.config.tactile_horizon, d, device=dev, dtype=dt)
        return WindowTokens(rgb, tac, tac.clone())

    def _fuse(self, current: WindowTokens, memory: WindowTokens | None, skill: Tensor,
              memory_valid: Tensor | None) -> Tensor:
        """The query token, the current window and the event slots through the transformer; the slots
        (and ``memory_valid``) are left out when ``use_memory=False``."""
        query = skill.unsqueeze(1)  # (B, 1, d)
        batch = query.shape[0]
        window_emb = self.window_embeddings()  # (N_win, d)

        skill_independent = self.config.context_attention == "skill_independent"
        # The context's batch: 1 (shared by all queries) or the queries'; with a skill-independent context
        # also any divisor of it (queries grouped by window, as a training step with several per window).
        allowed = (lambda n: batch % n == 0) if skill_independent else (lambda n: n in (1, batch))  # noqa: E731
        cur = self._window_features(current, slot_axis=False, what="current")  # (Bc, N_win, d)
        if not allowed(cur.shape[0]):
            raise ModelError(f"current window batch {cur.shape[0]} must be 1 or match the {batch} skill queries")
        cur = cur + (window_emb + self.segment[0])  # (Bc, N_win, d)
        parts = [query, cur]  # context parts keep batch 1 when shared by all queries

        if self.num_slots > 0:
            if memory is None:
                mem_feat = torch.zeros(1, self.num_slots, self.num_window_tokens, self.config.d_model,
                                       dtype=self.dtype, device=self.device)  # (1, K, N_win, d)
            else:
                mem_feat = self._window_features(memory, slot_axis=True, what="memory")  # (Bm, K, N_win, d)
            mem_batch, slots = mem_feat.shape[0], mem_feat.shape[1]
            if not allowed(mem_batch):
                raise ModelError(f"memory batch {mem_batch} must be 1 or match the {batch} skill queries")
            if slots > self.num_slots:
                raise ModelError(f"memory has {slots} slots but the model has embeddings for {self.num_slots}")
            if memory_valid is not None and memory is not None:
                if memory_valid.shape != (mem_batch, slots) or memory_valid.dtype != torch.bool:
                    raise ModelError(f"memory_valid must be bool ({mem_batch}, {slots}), got "
                                     f"{memory_valid.dtype} {tuple(memory_valid.shape)}")
                mem_feat = mem_feat * memory_valid[:, :, None, None].to(mem_feat.dtype)
            mem_feat = self.gate_memory(mem_feat)
            slot_emb = window_emb.unsqueeze(0) + self.segment[1 : 1 + slots].unsqueeze(1)  # (K, N_win, d)
            mem = (mem_feat + slot_emb).reshape(mem_batch, slots * self.num_window_tokens, -1)  # (Bm, K*N_win, d)
            parts.append(mem)

        if skill_independent and (self.training or self.state_token_inference):
            # The context's layers once per window (training too: each window once for all its queries).
            context_batch = max(p.shape[0] for p in parts[1:])
            context = torch.cat([_per_query(p, context_batch) for p in parts[1:]], dim=1)  # (Bc, M, d)
            hidden = skill_independent_transformer(self.transformer, query, context, self.state_token)  # (B, d)
        elif self.training or not self.state_token_inference:
            tokens = torch.cat([_per_query(p, batch) for p in parts] + [self.state_token.expand(batch, -1, -1)],
                               dim=1)  # (B, L, d)
            # "full": bidirectional, no mask (the paper); "skill_independent": the context ignores q and z_out.
            mask = context_attention_mask(tokens.shape[1], tokens.device) if skill_independent else None
            hidden = self.transformer(tokens, mask=mask)[:, -1]  # (B, d)
        else:
            context_batch = max(p.shape[0] for p in parts[1:])
            context = torch.cat([p.expand(context_batch, -1, -1) for p in parts[1:]]
                                + [self.state_token.expand(context_batch, -1, -1)], dim=1)  # (1|B, L-1, d)
            hidden = state_token_transformer(self.transformer, query, context)  # (B, d)
        state = self.out_norm(hidden)  # (B, d) = h_t^k
        return progress_output(self.head(state).squeeze(-1), self.config.output_activation, self.training)  # (B,)


def build_model(config: ModelConfig, load_pretrained: bool = True) -> VisuotactileBase:
    """SkillFormer (``fusion="attention"``) or the FiLM baseline (``fusion="film"``); both share the
    encode_* / fuse / forward API of :class:`VisuotactileBase`.

    ``load_pretrained=False`` builds the architecture only (weights come from a checkpoint next).
    """
    if config.fusion == "film":
        from .film import FiLMBaseline  # film builds on this module

        return FiLMBaseline(config, load_pretrained)
    return SkillFormer(config, load_pretrained)
