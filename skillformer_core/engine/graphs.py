"""The modules exported to ONNX: one tick's frame encoders and the fusion of all skills at once.

Each is a thin ``nn.Module`` over a loaded SkillFormer / FiLM model, whose ``forward`` takes the
arrays the online estimator holds and returns what it needs, so the exported graph does the whole
step (the uint8 -> float conversion included) in one call:

- :class:`EncoderGraph`: uint8 frames ``(N, H, W, 3)`` at the encoder's input size (and, for encoders
  that subtract one, each frame's no-contact background, same shape) -> tokens ``(N, d)``; the encoder
  and its projection P_m, as ``encode_rgb`` / ``encode_tactile`` compute them.
- :class:`SkillFormerFusionGraph`: skill embeddings ``(S, E)``, the current window's token streams
  ``(1, H_m, d)`` and the event memory's ``(1, K, H_m, d)`` -> progress ``(S,)``: what
  ``SkillFormer.fuse`` computes in eval mode, with the savings of
  :func:`~skillformer_core.model.skillformer.state_token_transformer` and three more exact ones that
  only pay off once the graph runs without per-op Python overhead (see the class docstring); for a model
  with ``context_attention = "skill_independent"``, the context's layers once and each skill's two rows
  (:func:`~skillformer_core.model.skillformer.skill_independent_transformer`).
- :class:`FiLMFusionGraph`: the FiLM baseline's ``fuse`` as it is (no memory, no attention).

The graphs compute in float32. Shapes are static: a graph is exported per skill count S and memory
size K (:mod:`.onnx_cache` names the files by them).
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from ..errors import EngineError
from ..model.film import FiLMBaseline
from ..model.skillformer import SkillFormer, progress_output, skill_independent_transformer
from ..streams import RGB, STREAMS

__all__ = ["EncoderGraph", "SkillFormerFusionGraph", "FiLMFusionGraph", "stream_names"]


def stream_names(use_tactile: bool) -> tuple[str, ...]:
    """The token streams of a window, in sequence order (the fusion graphs' input order)."""
    return STREAMS if use_tactile else (RGB,)


def _frames_to_float(frames: Tensor) -> Tensor:
    """uint8 ``(N, H, W, 3)`` -> float ``(N, 3, H, W)`` in [0, 1], as the online estimator converts frames."""
    return frames.permute(0, 3, 1, 2).to(torch.float32) / 255.0


class EncoderGraph(nn.Module):
    """One stream's encoder + projection: uint8 frames ``(N, H, W, 3)`` [+ backgrounds] -> tokens ``(N, d)``."""

    def __init__(self, model: nn.Module, stream: str) -> None:
        super().__init__()
        if stream not in ("rgb", "tactile"):
            raise EngineError(f"EncoderGraph stream must be 'rgb' or 'tactile', got {stream!r}")
        if stream == "tactile" and getattr(model, "tactile_encoder", None) is None:
            raise EngineError("EncoderGraph('tactile'): the model has no tactile encoder (use_tactile=False)")
        self.model = model
        self.stream = stream
        self.needs_background = stream == "tactile" and bool(model.tactile_needs_background)

    def forward(self, frames: Tensor, background: Tensor | None = None) -> Tensor:
        pixels = _frames_to_float(frames)  # (N, 3, H, W)
        if self.stream == "rgb":
            return self.model.encode_rgb(pixels)  # (N, d)
        if self.needs_background:
            assert background is not None
            return self.model.encode_tactile(pixels, background=_frames_to_float(background))  # (N, d)
        return self.model.encode_tactile(pixels)  # (N, d)


def _split_heads(t: Tensor, heads: int) -> Tensor:
    """``(..., n, d)`` -> ``(..., heads, n, d / heads)``."""
    return t.unflatten(-1, (heads, t.shape[-1] // heads)).transpose(-3, -2)


def _merge_heads(t: Tensor) -> Tensor:
    """``(..., heads, n, dh)`` -> ``(..., n, heads * dh)``."""
    return t.transpose(-3, -2).flatten(-2)


def _feed_forward(layer: nn.TransformerEncoderLayer, x: Tensor) -> Tensor:
    """The pre-LN block's second half: ``x + FF(LN2(x))``."""
    return x + layer.linear2(layer.activation(layer.linear1(layer.norm2(x))))


class SkillFormerFusionGraph(nn.Module):
    """``SkillFormer.fuse`` in eval mode for ``S`` skill queries sharing one window and memory.

    The sequence of skill ``s`` is ``[q_s; context]`` where the context (current window, memory slots,
    state token; ``M`` tokens) is the same for every skill. Equal to ``SkillFormer.fuse`` to float
    rounding; computed as:

    - first layer: the context's LayerNorm and Q/K/V once (as ``state_token_transformer``), and its
      attention among itself once too: a context token's attention over ``[q_s; context]`` differs per
      skill only by the one key of ``q_s``, so with the context-only softmax numerator ``A_i`` and
      denominator ``Z_i`` (per head) the output is ``(a A_i + b v_s) / (a Z_i + b)``
      (``b = exp(score(i, q_s) - m)``, ``a`` the rescaling to a common maximum ``m``); the
      out-projection is linear, so it is applied once to ``A_i`` and once to each ``v_s`` and the
      per-skill outputs are weighted sums of those;
    - middle layers (``n_layers > 2``): every token of every skill, as the transformer does;
    - last layer: only the state token's output; its attention scores ``q . (W_k h_j + b_k)`` are
      ``(W_k^T q) . h_j`` plus a per-skill constant the softmax ignores, and its values
      ``sum_j p_j (W_v h_j + b_v) = W_v (sum_j p_j h_j) + b_v``, so no key or value of the other
      tokens is projected at all.

    Inputs (``forward`` positional order): skill embeddings ``(S, E)``, the current window's streams
    ``(1, H_m, d)`` (:func:`stream_names` order), then, when ``memory_slots`` is not None, the memory's
    streams ``(1, K, H_m, d)`` in the same order. ``memory_slots=None`` is the model's behaviour with
    ``memory=None``: every slot it has present but empty (zero features, their embeddings).
    """

    def __init__(self, model: SkillFormer, memory_slots: int | None) -> None:
        super().__init__()
        if not isinstance(model, SkillFormer):
            raise EngineError(f"SkillFormerFusionGraph needs a SkillFormer, got {type(model).__name__}")
        layers = list(model.transformer.layers)
        for layer in layers:
            if not layer.norm_first or layer.self_attn.in_proj_weight is None or not layer.self_attn.batch_first:
                raise EngineError("the fusion graph needs pre-LN, batch-first layers with a packed in-projection")
        if memory_slots is not None and not 0 <= memory_slots <= model.num_slots:
            raise EngineError(f"memory_slots={memory_slots} outside 0..{model.num_slots} (the model's event slots)")
        self.model = model
        self.layers = layers
        self.memory_slots = memory_slots
        self.heads = layers[0].self_attn.num_heads
        self.use_tactile = model.tactile_encoder is not None

    # ------------------------------------------------------------------------------------ tokens
    def _context(self, streams: tuple[Tensor, ...]) -> Tensor:
        """Current window, memory and state token with their embeddings: ``(M, d)``."""
        model = self.model
        n = len(stream_names(self.use_tactile))
        window_emb = model.window_embeddings()  # (N_win, d)
        parts = [torch.cat(streams[:n], dim=1)[0] + (window_emb + model.segment[0])]  # (N_win, d), as fuse adds them
        if model.num_slots > 0:
            if self.memory_slots is None:  # no memory given: every slot present with zero features
                slots = model.num_slots
                features = torch.zeros(slots, window_emb.shape[0], window_emb.shape[1], dtype=window_emb.dtype)
            else:
                slots = self.memory_slots
                features = model.gate_memory(torch.cat(streams[n:], dim=2)[0])  # (K, N_win, d)
            slot_emb = window_emb.unsqueeze(0) + model.segment[1: 1 + slots].unsqueeze(1)  # (K, N_win, d)
            parts.append((features + slot_emb).flatten(0, 1))  # (K * N_win, d)
        parts.append(model.state_token[0])  # (1, d)
        return torch.cat(parts, dim=0)  # (M, d)

    # ------------------------------------------------------------------------------------ layers
    def _first_layer(self, layer: nn.TransformerEncoderLayer, query: Tensor, context: Tensor,
                     last: bool) -> tuple[Tensor | None, Tensor]:
        """Layer 1 over ``[q_s; context]`` for every skill: (query rows ``(S, 1, d)`` or None when this
        is also the last layer, context rows ``(S, R, d)``; R = M, or 1 (the state token) when last)."""
        attn, heads = layer.self_attn, self.heads
        d = query.shape[-1]
        scale = (d // heads) ** -0.5
        q_q, k_q, v_q = F.linear(layer.norm1(query), attn.in_proj_weight, attn.in_proj_bias).split(d, dim=-1)
        q_c, k_c, v_c = F.linear(layer.norm1(context), attn.in_proj_weight, attn.in_proj_bias).split(d, dim=-1)
        q_q, k_q, v_q = (_split_heads(t, heads) for t in (q_q, k_q, v_q))  # (H, S, dh)
        q_c, k_c, v_c = (_split_heads(t, heads) for t in (q_c, k_c, v_c))  # (H, M, dh)
        rows = context
        if last:  # only the state token (the context's last row) is read
            q_c, rows = q_c[:, -1:], context[-1:]  # (H, 1, dh), (1, d)
        out_heads = attn.out_proj.weight.t().unflatten(0, (heads, d // heads))  # (H, dh, d): W_o per head

        # Context rows: the context-only part once, then each skill's one extra key.
        inner = torch.matmul(q_c, k_c.transpose(-1, -2)) * scale  # (H, R, M)
        extra = torch.matmul(q_c, k_q.transpose(-1, -2)) * scale  # (H, R, S): score of each skill's q_s
        peak = inner.amax(dim=-1, keepdim=True)  # (H, R, 1)
        both = torch.maximum(peak, extra)  # (H, R, S): the common maximum per skill
        weights = torch.exp(inner - peak)  # (H, R, M)
        total = weights.sum(dim=-1, keepdim=True)  # (H, R, 1): Z_i
        mixed = torch.matmul(weights, v_c)  # (H, R, dh): A_i
        rescale = torch.exp(peak - both)  # (H, R, S)
        own = torch.exp(extra - both)  # (H, R, S)
        denominator = rescale * total + own  # (H, R, S)
        context_part = torch.matmul(mixed, out_heads)  # (H, R, d): W_o A_i per head
        skill_part = torch.matmul(v_q, out_heads)  # (H, S, d): W_o v_s per head
        # sum over heads of (rescale / den) * W_o A_i + (own / den) * W_o v_s
        from_context = torch.matmul((rescale / denominator).permute(1, 2, 0), context_part.transpose(0, 1))  # (R, S, d)
        from_skill = torch.matmul((own / denominator).permute(2, 1, 0), skill_part.transpose(0, 1))  # (S, R, d)
        context_rows = rows + attn.out_proj.bias + from_context.transpose(0, 1) + from_skill  # (S, R, d)
        if last:
            return None, context_rows

        # Query rows: q_s attends to itself and the context.
        own_score = (q_q * k_q).sum(dim=-1, keepdim=True) * scale  # (H, S, 1)
        context_score = torch.matmul(q_q, k_c.transpose(-1, -2)) * scale  # (H, S, M)
        p = torch.softmax(torch.cat([own_score, context_score], dim=-1), dim=-1)  # (H, S, 1 + M)
        out = p[..., :1] * v_q + torch.matmul(p[..., 1:], v_c)  # (H, S, dh)
        query_rows = query + attn.out_proj(_merge_heads(out))  # (S, d)
        return query_rows.unsqueeze(1), context_rows

    def _middle_layer(self, layer: nn.TransformerEncoderLayer, x: Tensor) -> Tensor:
        """Attention of every token of every skill's sequence ``(S, L, d)`` (pre-LN, no mask)."""
        attn, heads = layer.self_attn, self.heads
        d = x.shape[-1]
        q, k, v = (_split_heads(t, heads) for t in
                   F.linear(layer.norm1(x), attn.in_proj_weight, attn.in_proj_bias).split(d, dim=-1))  # (S, H, L, dh)
        p = torch.softmax(torch.matmul(q, k.transpose(-1, -2)) * (d // heads) ** -0.5, dim=-1)  # (S, H, L, L)
        return x + attn.out_proj(_merge_heads(torch.matmul(p, v)))  # (S, L, d)

    def _last_layer(self, layer: nn.TransformerEncoderLayer, x: Tensor) -> Tensor:
        """The state token's (last row's) attention output ``(S, d)`` over ``x (S, L, d)``."""
        attn, heads = layer.self_attn, self.heads
        d = x.shape[-1]
        dh = d // heads
        w_q, w_k, w_v = attn.in_proj_weight.split(d, dim=0)  # (d, d) each
        b_q, _, b_v = attn.in_proj_bias.split(d, dim=0)  # the key bias shifts all scores alike: dropped
        h = layer.norm1(x)  # (S, L, d)
        q = F.linear(h[:, -1], w_q, b_q).unflatten(-1, (heads, 1, dh))  # (S, H, 1, dh)
        key_side = torch.matmul(q, w_k.unflatten(0, (heads, dh)))  # (S, H, 1, d): W_k^T q per head
        scores = torch.matmul(key_side, h.transpose(1, 2).unsqueeze(1)) * dh ** -0.5  # (S, H, 1, L)
        pooled = torch.matmul(torch.softmax(scores, dim=-1), h.unsqueeze(1))  # (S, H, 1, d): sum_j p_j h_j
        values = torch.matmul(pooled, w_v.unflatten(0, (heads, dh)).transpose(1, 2))  # (S, H, 1, dh)
        values = values + b_v.unflatten(0, (heads, 1, dh))  # (S, H, 1, dh)
        return x[:, -1] + attn.out_proj(values.flatten(1))  # (S, d)

    # ------------------------------------------------------------------------------------ forward
    def forward(self, skill_embedding: Tensor, *streams: Tensor) -> Tensor:
        model = self.model
        query = model.skill_proj(skill_embedding)  # (S, d)
        context = self._context(streams)  # (M, d)
        if model.config.context_attention == "skill_independent":  # the context's layers once for all skills
            state = skill_independent_transformer(model.transformer, query.unsqueeze(1), context[None, :-1],
                                                  model.state_token)  # (S, d)
        else:
            state = self._full_attention(query, context)  # (S, d)
        raw = model.head(model.out_norm(state)).squeeze(-1)  # (S,)
        return progress_output(raw, model.config.output_activation, training=False)

    def _full_attention(self, query: Tensor, context: Tensor) -> Tensor:
        """The state token's output ``(S, d)`` of the paper's attention over ``[q_s; context]``."""
        n = len(self.layers)
        query_rows, context_rows = self._first_layer(self.layers[0], query, context, last=n == 1)
        if n == 1:
            return _feed_forward(self.layers[0], context_rows[:, 0])  # (S, d)
        x = _feed_forward(self.layers[0], torch.cat([query_rows, context_rows], dim=1))  # (S, L, d)
        for layer in self.layers[1:-1]:
            x = _feed_forward(layer, self._middle_layer(layer, x))  # (S, L, d)
        return _feed_forward(self.layers[-1], self._last_layer(self.layers[-1], x))  # (S, d)


class FiLMFusionGraph(nn.Module):
    """``FiLMBaseline.fuse`` (it has no event memory): skill embeddings ``(S, E)`` and the current
    window's streams ``(1, H_m, d)`` -> progress ``(S,)``."""

    def __init__(self, model: FiLMBaseline) -> None:
        super().__init__()
        if not isinstance(model, FiLMBaseline):
            raise EngineError(f"FiLMFusionGraph needs a FiLMBaseline, got {type(model).__name__}")
        self.model = model

    def forward(self, skill_embedding: Tensor, *streams: Tensor) -> Tensor:
        from ..model.skillformer import WindowTokens

        return self.model.fuse(WindowTokens(*streams), None, skill_embedding)  # (S,)
