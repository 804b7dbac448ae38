from __future__ import annotations

import dataclasses

import pytest
import torch

from skillformer_core.errors import ModelError
from skillformer_core.model import SkillFormer, WindowFrames, WindowTokens, build_model
from skillformer_core.model.film import FiLMBaseline

from .builders import SMALL_ENCODER, make_model, random_frames, random_tokens, small_config

VARIANTS = {
    "attention": {},
    "film": {"fusion": "film"},
    "vision_only": {"use_tactile": False},
    "no_memory": {"use_memory": False},
    "h2": {"tactile_horizon": 2},
}


@pytest.mark.parametrize("variant", sorted(VARIANTS))
def test_shapes_and_range_for_every_variant(variant: str) -> None:
    model = make_model(**VARIANTS[variant])
    config = model.config
    batch = 3
    current = random_frames(config, batch)
    memory = random_frames(config, batch, 2, seed=5)
    valid = torch.tensor([[True, False], [True, True], [False, False]])
    skills = torch.randn(batch, 384)
    with torch.no_grad():
        tokens = model.encode_window(current)
        assert tokens.rgb.shape == (batch, config.rgb_horizon, 32)
        if config.use_tactile:
            assert tokens.tactile_left.shape == tokens.tactile_right.shape == (batch, config.tactile_horizon, 32)
        else:
            assert tokens.tactile_left is None and tokens.tactile_right is None
        mem_tokens = model.encode_window(memory, valid=valid)
        assert mem_tokens.rgb.shape == (batch, 2, config.rgb_horizon, 32)
        fused = model.fuse(tokens, mem_tokens, skills, valid)
        direct = model(current, memory, skills, valid)
    assert fused.shape == (batch,)
    assert torch.all(fused.abs() <= 1.0)
    torch.testing.assert_close(direct, fused)


def test_encode_shapes_and_tactile_shared() -> None:
    model = make_model()
    frames = torch.rand(5, 3, 48, 64)
    assert model.encode_rgb(frames).shape == (5, 32)
    tac = model.encode_tactile(frames)
    assert tac.shape == (5, 32)
    # The tactile projection ends with the paper's LayerNorm: each token is normalised.
    torch.testing.assert_close(tac.mean(dim=-1), torch.zeros(5), atol=1e-5, rtol=0)
    with pytest.raises(ModelError, match="use_tactile=False"):
        make_model(use_tactile=False).encode_tactile(frames)


def test_tanh_bounds_hold_for_extreme_weights() -> None:
    model = make_model()
    with torch.no_grad():
        model.head[-1].weight.mul_(1000.0)
        out = model.fuse(random_tokens(model, 4), random_tokens(model, 4, 3, seed=3), torch.randn(4, 384))
    assert torch.all(out.abs() <= 1.0)
    assert torch.all(out.abs() > 0.99)  # saturated, not clipped elsewhere


@pytest.mark.parametrize("fusion", ["attention", "film"])
def test_clamp_output_is_linear_in_training_and_clamped_in_eval(fusion: str) -> None:
    model = make_model(output_activation="clamp", fusion=fusion, use_memory=fusion == "attention")
    with torch.no_grad():
        model.head[-1].weight.mul_(1000.0)
    current = random_tokens(model, 4)
    memory = random_tokens(model, 4, 3, seed=3) if fusion == "attention" else None
    skills = torch.randn(4, 384)
    with torch.no_grad():
        clamped = model.fuse(current, memory, skills)
        model.train()
        raw = model.fuse(current, memory, skills)
    assert torch.all(raw.abs() > 1.5)  # linear: the huge head weights show up unsquashed
    torch.testing.assert_close(clamped, raw.clamp(-1.0, 1.0))
    assert set(clamped.abs().unique().tolist()) == {1.0}


def test_output_depends_on_memory_only_with_use_memory() -> None:
    skills = torch.randn(2, 384)
    model = make_model()
    current = random_tokens(model, 2)
    with torch.no_grad():
        a = model.fuse(current, random_tokens(model, 2, 3, seed=10), skills)
        b = model.fuse(current, random_tokens(model, 2, 3, seed=11), skills)
    assert (a - b).abs().max() > 1e-4

    no_mem = make_model(use_memory=False)
    assert no_mem.sequence_length() == 1 + no_mem.num_window_tokens + 1
    with torch.no_grad():
        a = no_mem.fuse(current, random_tokens(no_mem, 2, 3, seed=10), skills)
        b = no_mem.fuse(current, random_tokens(no_mem, 2, 3, seed=11), skills)
        c = no_mem.fuse(current, None, skills)
    torch.testing.assert_close(a, b, rtol=0, atol=0)
    torch.testing.assert_close(a, c, rtol=0, atol=0)


def test_event_tags_start_at_zero_and_add_the_events_skill_and_outcome() -> None:
    tagged = make_model(memory_event_tags=True)
    assert tagged.has_event_tags and not make_model().has_event_tags
    assert not make_model(use_memory=False, memory_event_tags=True).has_event_tags  # no slots to tag
    embedding = torch.randn(2, 3, 384)
    outcome = torch.tensor([[1.0, -1.0, 0.0], [1.0, 1.0, -1.0]])
    # zero at the start: a model initialised from one without tags reads the memory as it did
    assert tagged.event_tag(embedding, outcome).abs().max() == 0.0
    with torch.no_grad():
        tagged.event_skill.weight.normal_()
        tagged.event_outcome.normal_()
    tag = tagged.event_tag(embedding, outcome)  # (2, 3, d)
    assert tag.shape == (2, 3, 32)
    expected = embedding @ tagged.event_skill.weight.T + outcome.unsqueeze(-1) * tagged.event_outcome
    torch.testing.assert_close(tag, expected)
    assert tagged.event_tag(torch.zeros(384), torch.tensor(0.0)).abs().max() == 0.0  # an empty slot
    assert tagged.event_skill.weight.requires_grad and tagged.event_outcome.requires_grad
    with pytest.raises(ModelError, match="no event tags"):
        make_model().event_tag(embedding, outcome)


def test_memory_gate_starts_closed_and_scales_the_memory_features() -> None:
    skills = torch.randn(2, 384)
    gated = make_model(memory_gate=True)
    assert gated.memory_gate is not None and float(gated.memory_gate.detach()) == 0.0
    current = random_tokens(gated, 2)
    mem_a, mem_b = random_tokens(gated, 2, 3, seed=10), random_tokens(gated, 2, 3, seed=11)
    with torch.no_grad():
        # closed (tanh(0) = 0): the slots look empty whatever they hold
        a, b, empty = (gated.fuse(current, m, skills) for m in (mem_a, mem_b, None))
        torch.testing.assert_close(a, b, rtol=0, atol=1e-6)
        torch.testing.assert_close(a, empty, rtol=0, atol=1e-6)
        gated.memory_gate.fill_(0.8)
        opened = gated.fuse(current, mem_a, skills)
        assert (opened - gated.fuse(current, mem_b, skills)).abs().max() > 1e-4
        # opened: the same as the ungated model fed the features scaled by tanh(0.8)
        plain = make_model()
        plain.load_state_dict({k: v for k, v in gated.state_dict().items() if k != "memory_gate"})
        scale = float(torch.tanh(torch.tensor(0.8)))
        scaled = WindowTokens(*(None if t is None else t * scale
                                for t in (mem_a.rgb, mem_a.tactile_left, mem_a.tactile_right)))
        torch.testing.assert_close(opened, plain.fuse(current, scaled, skills), rtol=0, atol=1e-5)
    # the gate is trained, without weight decay (a 1-D parameter)
    assert gated.memory_gate.requires_grad
    assert make_model().memory_gate is None and make_model(use_memory=False, memory_gate=True).memory_gate is None


def test_empty_slots_are_zero_features_with_embeddings() -> None:
    model = make_model()
    skills = torch.randn(3, 384)
    current = random_tokens(model, 1)
    memory = random_tokens(model, 1, 3, seed=20)
    with torch.no_grad():
        # No memory at all == all K slots present with zero features.
        none = model.fuse(current, None, skills)
        zeros = model.fuse(current, model.empty_memory(1), skills)
        torch.testing.assert_close(none, zeros, rtol=0, atol=0)
        # memory_valid=False zeroes whatever features the caller left in a slot.
        valid = torch.tensor([[True, True, False]])
        masked = model.fuse(current, memory, skills, valid)
        cleared = WindowTokens(*(t.clone() for t in (memory.rgb, memory.tactile_left, memory.tactile_right)))
        for t in (cleared.rgb, cleared.tactile_left, cleared.tactile_right):
            t[:, 2] = 0.0
        torch.testing.assert_close(masked, model.fuse(current, cleared, skills), rtol=0, atol=1e-6)
        # An empty slot is not the same as no slot: its embeddings stay in the sequence.
        two_slots = WindowTokens(memory.rgb[:, :2], memory.tactile_left[:, :2], memory.tactile_right[:, :2])
        assert (masked - model.fuse(current, two_slots, skills)).abs().max() > 1e-5


def test_token_sequence_layout_and_embeddings() -> None:
    model = make_model()
    model.state_token_inference = False  # the whole sequence goes through the transformer: capture it
    captured: list[torch.Tensor] = []
    model.transformer.register_forward_pre_hook(lambda mod, args: captured.append(args[0]))
    current = random_tokens(model, 1)
    memory = random_tokens(model, 1, 3, seed=4)
    valid = torch.tensor([[True, False, False]])
    skills = torch.randn(2, 384)
    with torch.no_grad():
        model.fuse(current, memory, skills, valid)
        emb = model.window_embeddings()  # (14, d)
        n = model.num_window_tokens
        seq = captured[0]
        assert seq.shape == (2, model.sequence_length(), 32)
        torch.testing.assert_close(seq[:, 0], model.skill_proj(skills))  # q_k first
        cur = torch.cat([current.rgb, current.tactile_left, current.tactile_right], dim=1)[0]
        torch.testing.assert_close(seq[0, 1: 1 + n], cur + emb + model.segment[0])
        slot1 = torch.cat([memory.rgb[0, 0], memory.tactile_left[0, 0], memory.tactile_right[0, 0]])
        torch.testing.assert_close(seq[1, 1 + n: 1 + 2 * n], slot1 + emb + model.segment[1])
        # Empty slots: zero features, but their temporal / modality / slot embeddings are present.
        for k in (2, 3):
            torch.testing.assert_close(seq[0, 1 + k * n: 1 + (k + 1) * n], emb + model.segment[k])
        torch.testing.assert_close(seq[1, -1], model.state_token[0, 0])  # z_out last


def test_invalid_memory_windows_are_not_encoded() -> None:
    model = make_model()
    seen: list[int] = []
    model.rgb_encoder.register_forward_hook(lambda mod, args, out: seen.append(int(args[0].shape[0])))
    frames = random_frames(model.config, 2, 3)
    valid = torch.tensor([[True, False, False], [False, False, True]])
    with torch.no_grad():
        tokens = model.encode_window(frames, valid=valid)
        nothing = model.encode_window(frames, valid=torch.zeros(2, 3, dtype=torch.bool))
    assert seen == [2 * model.config.rgb_horizon]  # two valid windows; the all-invalid call encodes nothing
    assert torch.all(tokens.rgb[0, 1:] == 0) and torch.all(tokens.tactile_left[1, :2] == 0)
    assert tokens.rgb[0, 0].abs().sum() > 0 and tokens.tactile_right[1, 2].abs().sum() > 0
    assert all(torch.all(t == 0) for t in (nothing.rgb, nothing.tactile_left, nothing.tactile_right))
    with torch.no_grad():
        full = model.encode_window(frames)
    torch.testing.assert_close(tokens.rgb[0, 0], full.rgb[0, 0])
    torch.testing.assert_close(tokens.tactile_left[1, 2], full.tactile_left[1, 2])


@pytest.mark.parametrize("variant", ["attention", "film"])
def test_broadcast_window_equals_explicit_repetition(variant: str) -> None:
    model = make_model(**VARIANTS[variant])
    skills = torch.randn(7, 384)
    current = random_tokens(model, 1)
    memory = random_tokens(model, 1, 3, seed=4)

    def repeat(w: WindowTokens) -> WindowTokens:
        return WindowTokens(*(t.expand(7, *t.shape[1:]).clone() for t in (w.rgb, w.tactile_left, w.tactile_right)))

    with torch.no_grad():
        shared = model.fuse(current, memory, skills)
        explicit = model.fuse(repeat(current), repeat(memory), skills)
    torch.testing.assert_close(shared, explicit, rtol=0, atol=1e-6)
    # Each row is the model applied to one query alone.
    with torch.no_grad():
        single = torch.stack([model.fuse(current, memory, skills[i: i + 1])[0] for i in range(7)])
    torch.testing.assert_close(shared, single, rtol=0, atol=1e-5)


def test_output_is_skill_conditioned_and_order_aware() -> None:
    model = make_model()
    current = random_tokens(model, 1)
    memory = random_tokens(model, 1, 3, seed=4)
    skills = torch.randn(4, 384)
    with torch.no_grad():
        base = model.fuse(current, memory, skills)
        assert base.std() > 1e-4  # different queries, different progress for the same observations
        swapped_time = WindowTokens(current.rgb.flip(1), current.tactile_left, current.tactile_right)
        swapped_sensor = WindowTokens(current.rgb, current.tactile_right, current.tactile_left)
        reordered_memory = WindowTokens(memory.rgb.flip(1), memory.tactile_left.flip(1), memory.tactile_right.flip(1))
        for other in (model.fuse(swapped_time, memory, skills), model.fuse(swapped_sensor, memory, skills),
                      model.fuse(current, reordered_memory, skills)):
            assert (other - base).abs().max() > 1e-5


def test_same_seed_same_model_and_outputs() -> None:
    a, b = make_model(seed=3), make_model(seed=3)
    for (name, pa), pb in zip(a.state_dict().items(), b.state_dict().values()):
        assert torch.equal(pa, pb), name
    frames = random_frames(a.config, 2)
    skills = torch.randn(2, 384)
    with torch.no_grad():
        torch.testing.assert_close(a(frames, None, skills), b(frames, None, skills), rtol=0, atol=0)
    c = make_model(seed=4)
    assert not torch.equal(a.rgb_proj.weight, c.rgb_proj.weight)


def test_training_gradients_reach_encoders_unless_frozen() -> None:
    model = make_model(tactile_encoder=dataclasses.replace(SMALL_ENCODER, freeze=True)).train()
    assert not model.tactile_encoder.training  # a frozen encoder stays in eval mode
    frames = random_frames(model.config, 2)
    memory = random_frames(model.config, 2, 3, seed=9)
    valid = torch.tensor([[True, False, False], [True, True, False]])
    out = model(frames, memory, torch.randn(2, 384), valid)
    out.square().sum().backward()
    assert model.rgb_encoder.stages[0].down.weight.grad.abs().sum() > 0
    assert model.segment.grad[1:3].abs().sum() > 0
    assert all(p.grad is None for p in model.tactile_encoder.parameters())
    assert model.tactile_proj[0].weight.grad.abs().sum() > 0


def test_bfloat16_fusion_is_close_to_float32() -> None:
    model = make_model()
    current, memory = random_tokens(model, 1), random_tokens(model, 1, 3, seed=4)
    skills = torch.randn(5, 384)
    with torch.no_grad():
        reference = model.fuse(current, memory, skills)
        model.to(torch.bfloat16)
        low = model.fuse(current, memory, skills)  # float32 inputs are cast to the model's dtype
        assert model.encode_rgb(torch.rand(2, 3, 48, 64)).dtype == torch.bfloat16
    assert low.dtype == torch.bfloat16
    torch.testing.assert_close(low.float(), reference, rtol=0, atol=0.05)


def test_sequence_layout() -> None:
    model = make_model()
    assert model.num_window_tokens == 2 + 2 * 6
    assert model.sequence_length() == 1 + 14 * 4 + 1
    assert model.sequence_length(1) == 1 + 14 * 2 + 1
    assert isinstance(build_model(small_config(fusion="film")), FiLMBaseline)
    with pytest.raises(ModelError, match="fusion='attention'"):
        SkillFormer(small_config(fusion="film"))


def test_bad_inputs_raise_model_errors_naming_the_input() -> None:
    model = make_model()
    current, memory = random_tokens(model, 1), random_tokens(model, 1, 3, seed=4)
    skills = torch.randn(2, 384)
    with pytest.raises(ModelError, match="skill_embedding"):
        model.fuse(current, memory, torch.randn(2, 100))
    with pytest.raises(ModelError, match="current.rgb"):
        model.fuse(WindowTokens(current.rgb[:, :1], current.tactile_left, current.tactile_right), memory, skills)
    with pytest.raises(ModelError, match="current.tactile_left"):
        model.fuse(WindowTokens(current.rgb), memory, skills)
    with pytest.raises(ModelError, match="current window batch 3"):
        model.fuse(random_tokens(model, 3), memory, skills)
    with pytest.raises(ModelError, match="4 slots"):
        model.fuse(current, random_tokens(model, 1, 4), skills)
    with pytest.raises(ModelError, match="memory_valid"):
        model.fuse(current, memory, skills, torch.ones(1, 2, dtype=torch.bool))
    with pytest.raises(ModelError, match="WindowFrames.rgb"):
        model.encode_window(WindowFrames(torch.rand(2, 5, 3, 48, 64)))
    with pytest.raises(ModelError, match=r"\(N, 3, H, W\)"):
        model.encode_rgb(torch.rand(2, 48, 64))


SKILL_INDEPENDENT = {"context_attention": "skill_independent"}


@pytest.mark.parametrize("changes", [{}, {"n_layers": 1}, {"n_layers": 3}, {"use_memory": False},
                                     {"use_tactile": False}, SKILL_INDEPENDENT, {**SKILL_INDEPENDENT, "n_layers": 1},
                                     {**SKILL_INDEPENDENT, "n_layers": 3}, {**SKILL_INDEPENDENT, "use_memory": False}])
@pytest.mark.parametrize("shared", [True, False])
def test_state_token_inference_equals_the_whole_sequence(changes: dict, shared: bool) -> None:
    model = make_model(**changes)
    with torch.no_grad():  # make the context matter: large, distinct tokens
        model.segment.normal_(0.0, 0.5)
    lead = 1 if shared else 6
    current = random_tokens(model, lead, scale=2.0)
    memory = random_tokens(model, lead, model.num_slots, seed=4, scale=2.0) if model.num_slots else None
    skills = torch.randn(6, 384)
    with torch.no_grad():
        fast = model.fuse(current, memory, skills)
        model.state_token_inference = False
        whole = model.fuse(current, memory, skills)
    assert whole.std() > 1e-3
    torch.testing.assert_close(fast, whole, rtol=0, atol=2e-6)
    # Training runs with dropout (the whole sequence, or a skill-independent context's own layers),
    # whatever the flag says.
    model.state_token_inference = True
    model.train()
    assert model.fuse(current, memory, skills).requires_grad


def test_state_token_transformer_matches_torch_on_a_random_stack() -> None:
    from skillformer_core.model.skillformer import state_token_transformer

    torch.manual_seed(0)
    layer = torch.nn.TransformerEncoderLayer(48, 4, 96, dropout=0.0, activation="gelu", batch_first=True,
                                             norm_first=True)
    stack = torch.nn.TransformerEncoder(layer, num_layers=2, enable_nested_tensor=False).eval()
    query, context = torch.randn(5, 1, 48), torch.randn(1, 20, 48)
    with torch.no_grad():
        expected = stack(torch.cat([query, context.expand(5, -1, -1)], dim=1))[:, -1]
        torch.testing.assert_close(state_token_transformer(stack, query, context), expected, rtol=0, atol=2e-6)
    post_ln = torch.nn.TransformerEncoder(
        torch.nn.TransformerEncoderLayer(48, 4, 96, batch_first=True, norm_first=False), 1, enable_nested_tensor=False)
    with pytest.raises(ModelError, match="pre-LN"):
        state_token_transformer(post_ln, query, context)


def test_skill_independent_transformer_matches_the_masked_stack() -> None:
    from skillformer_core.model.skillformer import context_attention_mask, skill_independent_transformer

    torch.manual_seed(0)
    layer = torch.nn.TransformerEncoderLayer(48, 4, 96, dropout=0.0, activation="gelu", batch_first=True,
                                             norm_first=True)
    stack = torch.nn.TransformerEncoder(layer, num_layers=3, enable_nested_tensor=False).eval()
    query, context, state = torch.randn(5, 1, 48), torch.randn(1, 20, 48), torch.randn(1, 1, 48)
    tokens = torch.cat([query, context.expand(5, -1, -1), state.expand(5, -1, -1)], dim=1)  # (5, 22, 48)
    mask = context_attention_mask(22)
    assert mask.sum() == 2 * 20 and mask[1:-1, 0].all() and mask[1:-1, -1].all() and not mask[0].any()
    with torch.no_grad():
        expected = stack(tokens, mask=mask)[:, -1]
        torch.testing.assert_close(skill_independent_transformer(stack, query, context, state), expected,
                                   rtol=0, atol=2e-6)
        # Without the mask the context reads the query: another result.
        assert (stack(tokens)[:, -1] - expected).abs().max() > 1e-3


def test_skill_independent_transformer_groups_queries_by_context_and_trains_with_dropout() -> None:
    """Contexts (Bc, M, d) for Bc groups of queries equal the masked stack over the repeated contexts, in
    training mode too (values and gradients, dropout 0); with dropout the layers' dropout is applied."""
    from skillformer_core.model.skillformer import context_attention_mask, skill_independent_transformer

    torch.manual_seed(1)
    layer = torch.nn.TransformerEncoderLayer(48, 4, 96, dropout=0.0, activation="gelu", batch_first=True,
                                             norm_first=True)
    stack = torch.nn.TransformerEncoder(layer, num_layers=3, enable_nested_tensor=False).train()
    query, state = torch.randn(6, 1, 48), torch.randn(1, 1, 48)
    context = torch.randn(2, 20, 48, requires_grad=True)  # 2 windows, 3 queries each
    grouped = skill_independent_transformer(stack, query, context, state)
    grad_grouped = torch.autograd.grad(grouped.square().sum(), context)[0]
    tokens = torch.cat([query, context.repeat_interleave(3, dim=0), state.expand(6, -1, -1)], dim=1)
    whole = stack(tokens, mask=context_attention_mask(22))[:, -1]
    grad_whole = torch.autograd.grad(whole.square().sum(), context)[0]
    torch.testing.assert_close(grouped, whole, rtol=0, atol=2e-6)
    torch.testing.assert_close(grad_grouped, grad_whole, rtol=0, atol=2e-5)
    with pytest.raises(ModelError, match="does not divide"):
        skill_independent_transformer(stack, query[:5], context, state)

    dropped = torch.nn.TransformerEncoder(torch.nn.TransformerEncoderLayer(
        48, 4, 96, dropout=0.3, activation="gelu", batch_first=True, norm_first=True), 2, enable_nested_tensor=False)
    dropped.load_state_dict(stack.state_dict(), strict=False)
    with torch.no_grad():
        torch.manual_seed(5)
        first = skill_independent_transformer(dropped.train(), query, context, state)
        torch.manual_seed(5)
        again = skill_independent_transformer(dropped, query, context, state)
        torch.manual_seed(6)
        other = skill_independent_transformer(dropped, query, context, state)
        plain = skill_independent_transformer(dropped.eval(), query, context, state)
    torch.testing.assert_close(first, again, rtol=0, atol=0)
    assert (first - other).abs().max() > 1e-3 and (first - plain).abs().max() > 1e-3


def test_skill_independent_context_does_not_read_the_query() -> None:
    """With context_attention="skill_independent" the observation tokens' outputs of every layer are the
    same whatever skill is queried (so they can be computed once per tick); with "full" they are not."""
    from skillformer_core.model.skillformer import context_attention_mask

    for changes, independent in ((SKILL_INDEPENDENT, True), ({}, False)):
        model = make_model(**changes)
        context = model._window_features(random_tokens(model, 1, scale=2.0), False, "current")  # (1, N, d)
        queries = model.skill_proj(torch.randn(2, 384)).unsqueeze(1)  # (2, 1, d): two skills
        tokens = torch.cat([queries, context.expand(2, -1, -1), model.state_token.expand(2, -1, -1)], dim=1)
        mask = context_attention_mask(tokens.shape[1]) if independent else None
        with torch.no_grad():
            hidden = model.transformer(tokens, mask=mask)  # (2, L, d)
        context_change = (hidden[0, 1:-1] - hidden[1, 1:-1]).abs().max()
        assert bool(context_change == 0) is independent, (changes, float(context_change))
        assert (hidden[0, -1] - hidden[1, -1]).abs().max() > 1e-3  # the state token reads the skill either way


def test_skill_independent_needs_the_attention_fusion() -> None:
    from skillformer_core.errors import ConfigError

    with pytest.raises(ConfigError, match="context_attention='skill_independent' needs fusion='attention'"):
        small_config(fusion="film", context_attention="skill_independent")
    with pytest.raises(ConfigError, match="context_attention"):
        small_config(context_attention="causal")
