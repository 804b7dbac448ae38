"""FiLM baseline (paper, "FiLM-conditioned baseline"): feature-wise modulation instead of token attention.

Same encoders, projections, horizons and temporal / modality embeddings as SkillFormer, no event
memory. The skill embedding (and, for the visual stream, a summary of the tactile window) produce
per-feature scales and shifts (gamma, beta) that modulate the tokens inside residual MLP blocks; the
tokens are then mean-pooled per modality and a head + tanh gives the progress. Language therefore
only *gates* the sensory features; it never takes part in attention, which is the distinction the
paper's comparison tests. ``fuse`` / ``forward`` have SkillFormer's signature (memory is ignored), so
training and evaluation code is shared.
"""

from __future__ import annotations

import torch
from torch import Tensor, nn

from ..errors import ModelError
from .config import ModelConfig
from .skillformer import VisuotactileBase, WindowTokens, progress_output

__all__ = ["FiLMBlock", "FiLMBaseline"]


class FiLMBlock(nn.Module):
    """Residual MLP over tokens whose normalised input is modulated by each conditioning vector:
    ``y = LN(x); y = y * (1 + gamma_c) + beta_c  (for each c); x + MLP(y)``."""

    def __init__(self, d: int, ff_mult: int, dropout: float, num_conditions: int) -> None:
        super().__init__()
        self.norm = nn.LayerNorm(d)
        self.generators = nn.ModuleList(nn.Linear(d, 2 * d) for _ in range(num_conditions))
        for gen in self.generators:
            # Start as the identity modulation so early training sees the unconditioned MLP.
            nn.init.zeros_(gen.weight)
            nn.init.zeros_(gen.bias)
        self.fc1 = nn.Linear(d, ff_mult * d)
        self.fc2 = nn.Linear(ff_mult * d, d)
        self.dropout = nn.Dropout(dropout)

    def forward(self, x: Tensor, conditions: list[Tensor]) -> Tensor:
        assert len(conditions) == len(self.generators)
        y = self.norm(x)  # (B, N, d)
        for gen, cond in zip(self.generators, conditions):
            gamma, beta = gen(cond).unsqueeze(1).chunk(2, dim=-1)  # (B, 1, d) each
            y = y * (1.0 + gamma) + beta
        return x + self.dropout(self.fc2(self.dropout(nn.functional.gelu(self.fc1(y)))))


class FiLMBaseline(VisuotactileBase):
    """Skill- and touch-modulated visual features, skill-modulated tactile features, pooled, MLP + tanh."""

    def __init__(self, config: ModelConfig, load_pretrained: bool = True) -> None:
        if config.fusion != "film":
            raise ModelError(f"FiLMBaseline needs ModelConfig.fusion='film', got {config.fusion!r}")
        super().__init__(config, load_pretrained)
        d, n = config.d_model, config.n_layers
        self.num_slots = 0  # the baseline has no event memory
        tactile = config.use_tactile
        # Visual blocks are conditioned on the skill and (with touch) on the tactile summary.
        self.visual_blocks = nn.ModuleList(
            FiLMBlock(d, config.ff_mult, config.dropout, 2 if tactile else 1) for _ in range(n)
        )
        self.tactile_blocks = nn.ModuleList(FiLMBlock(d, config.ff_mult, config.dropout, 1) for _ in range(n)) \
            if tactile else None
        self.tactile_summary = nn.Sequential(nn.LayerNorm(d), nn.Linear(d, d), nn.GELU(), nn.Linear(d, d)) \
            if tactile else None
        pooled = 2 * d if tactile else d
        self.out_norm = nn.LayerNorm(pooled)
        self.head = nn.Sequential(nn.Linear(pooled, d), nn.GELU(), nn.Linear(d, 1))
        self._init_embeddings()
        assert self.window_embeddings().shape == (self.num_window_tokens, d)

    def _fuse(self, current: WindowTokens, memory: WindowTokens | None, skill: Tensor,
              memory_valid: Tensor | None) -> Tensor:
        """The current window modulated by the skill (and touch), pooled; ``memory`` / ``memory_valid``
        are accepted and ignored."""
        del memory, memory_valid  # no event memory in this baseline
        batch = skill.shape[0]
        tokens = self._window_features(current, slot_axis=False, what="current")  # (Bc, N_win, d)
        if tokens.shape[0] not in (1, batch):
            raise ModelError(f"current window batch {tokens.shape[0]} must be 1 or match the {batch} skill queries")
        tokens = (tokens + self.window_embeddings()).expand(batch, -1, -1)  # (B, N_win, d)
        h_rgb = self.config.rgb_horizon
        visual = tokens[:, :h_rgb]  # (B, H_rgb, d)
        if self.tactile_blocks is None or self.tactile_summary is None:
            for block in self.visual_blocks:
                visual = block(visual, [skill])
            pooled = visual.mean(dim=1)  # (B, d)
        else:
            tactile = tokens[:, h_rgb:]  # (B, 2 * H_tac, d)
            touch = self.tactile_summary(tactile).mean(dim=1)  # (B, d): what touch says about this window
            for v_block, t_block in zip(self.visual_blocks, self.tactile_blocks):
                visual = v_block(visual, [skill, touch])
                tactile = t_block(tactile, [skill])
            pooled = torch.cat([visual.mean(dim=1), tactile.mean(dim=1)], dim=-1)  # (B, 2d)
        raw = self.head(self.out_norm(pooled)).squeeze(-1)
        return progress_output(raw, self.config.output_activation, self.training)  # (B,)
