"""CAID's modules and the mixers: permutations, straight-through gradients, IGM, monotonicity."""

import pytest
import torch
from coordination_game import CoordinationGame

from caid_algo import CAID
from caid_algo.caid import ActionRegulator, AgentIdentityDecoder, ContextualStateEncoder
from caid_algo.mixers import QMixer, QPLEXMixer, VDNMixer


@pytest.mark.parametrize("sample", [True, False])
def test_identities_are_a_permutation(sample):
    torch.manual_seed(0)
    n = 5
    enc, dec = ContextualStateEncoder(7, 3, 16, 2, 1), AgentIdentityDecoder(n, 16, 2, 1)
    memory, context_hat = enc(torch.randn(64, 7), torch.randn(64, n, 3))
    assert memory.shape == (64, n + 1, 16) and context_hat.shape == (64, 16)
    ids, probs = dec(memory, sample=sample)
    hard = ids.detach().round()
    torch.testing.assert_close(ids.detach(), hard)  # forward value is exactly one-hot
    assert (hard.sum(-1) == 1).all() and (hard.sum(-2) == 1).all()  # one identity per agent, each used once
    assert (probs[hard.bool()] > 0).all()  # never a masked identity
    torch.testing.assert_close(probs.sum(-1), torch.ones(64, n))


def test_sampling_varies_and_greedy_is_fixed():
    torch.manual_seed(0)
    enc, dec = ContextualStateEncoder(4, 3, 16, 2, 1), AgentIdentityDecoder(4, 16, 2, 1)
    memory, _ = enc(torch.randn(1, 4).expand(200, 4), torch.randn(1, 4, 3).expand(200, 4, 3))
    sampled = dec(memory, sample=True)[0].argmax(-1)
    greedy = dec(memory, sample=False)[0].argmax(-1)
    assert len({tuple(r) for r in sampled.tolist()}) > 1
    assert len({tuple(r) for r in greedy.tolist()}) == 1


def test_straight_through_gradients_reach_the_decoder_from_the_td_loss():
    torch.manual_seed(0)
    model = CAID(lambda: CoordinationGame(), n_envs=2, batch_size=4, buffer_size=16, seed=0)
    model.learn(40)  # 8 episodes of 5 steps fill the buffer
    assert len(model.replay_buffer) >= 4
    model.train()
    decoder = model.online["decoder"]
    # with two agents the second identity is the one left (forced, zero gradient), so id_embed, which
    # feeds only the later decoding steps, takes no part; every other parameter gets a gradient
    grads = {name: p.grad for name, p in decoder.named_parameters()}
    assert all(g is not None for name, g in grads.items() if not name.startswith("id_embed"))
    assert decoder.head.weight.grad.abs().sum() > 0  # the identity logits learn from the TD loss (Eq. 8)
    assert decoder.bos.grad.abs().sum() > 0


def test_regulator_keeps_every_greedy_action():
    torch.manual_seed(0)
    reg = ActionRegulator(4)
    with torch.no_grad():
        reg.w.weight.normal_(0, 3)  # negative raw weights too: |w| keeps the sign
    qs = torch.randn(32, 4, 9)
    ids = torch.nn.functional.one_hot(torch.stack([torch.randperm(4) for _ in range(32)]), 4).float()
    out = reg(qs, ids)
    assert out.shape == qs.shape
    assert torch.equal(out.argmax(-1), qs.argmax(-1))


def test_qmix_is_monotonic_in_each_agent_q():
    torch.manual_seed(0)
    mixer = QMixer(n_agents=3, state_dim=6)
    qs = torch.randn(8, 5, 3, requires_grad=True)
    q_tot = mixer(qs, torch.randn(8, 5, 6))
    assert q_tot.shape == (8, 5, 1)
    (grad,) = torch.autograd.grad(q_tot.sum(), qs)
    assert (grad >= 0).all() and (grad > 0).any()
    bigger = qs.detach().clone()
    bigger[..., 1] += 1.0
    state = torch.randn(8, 5, 6)
    assert (mixer(bigger, state) >= mixer(qs.detach(), state)).all()


def test_vdn_sums():
    qs = torch.randn(2, 3, 4)
    torch.testing.assert_close(VDNMixer(4, 5)(qs, torch.zeros(2, 3, 5)), qs.sum(-1, keepdim=True))


def test_qplex_advantage_vanishes_at_the_greedy_action():
    torch.manual_seed(0)
    mixer = QPLEXMixer(n_agents=3, state_dim=6, n_actions=4)
    qs, state = torch.randn(2, 5, 3), torch.randn(2, 5, 6)
    actions = torch.nn.functional.one_hot(torch.randint(0, 4, (2, 5, 3)), 4).float()
    value = mixer(qs, state)
    torch.testing.assert_close(mixer(qs, state, actions_onehot=actions, max_qs=qs), value)  # at the max: A = 0
    below = mixer(qs, state, actions_onehot=actions, max_qs=qs + 1.0)
    assert below.shape == (2, 5, 1) and not torch.allclose(below, value)
    with pytest.raises(ValueError, match="max_qs"):
        mixer(qs, state, actions_onehot=actions)


def test_cached_decoder_layer_equals_a_causal_transformer_decoder_layer():
    from caid_algo.caid.identity import _CausalDecoderLayer

    torch.manual_seed(0)
    d, heads, n = 16, 4, 5
    ours = _CausalDecoderLayer(d, heads)
    ref = _reference_layer(ours)
    tgt, memory = torch.randn(3, n, d), torch.randn(3, 4, d)
    causal = torch.nn.Transformer.generate_square_subsequent_mask(n)
    expected = ref(tgt, memory, tgt_mask=causal)
    cache: dict[str, torch.Tensor] = {}
    got = torch.cat([ours(tgt[:, a : a + 1], cache, memory) for a in range(n)], dim=1)
    torch.testing.assert_close(got, expected, atol=1e-5, rtol=1e-5)


def test_every_decoder_parameter_learns_with_more_agents_and_the_last_identity_is_forced():
    torch.manual_seed(0)
    n = 4
    enc, dec = ContextualStateEncoder(5, 3, 16, 2, 1), AgentIdentityDecoder(n, 16, 2, 1)
    memory, _ = enc(torch.randn(32, 5), torch.randn(32, n, 3))
    ids, probs = dec(memory)
    (ids * torch.randn(n, n)).sum().backward()
    assert all(p.grad is not None and p.grad.abs().sum() > 0 for p in dec.parameters())
    # the last agent's distribution is the one-hot of the identity left, as the masked softmax gives
    torch.testing.assert_close(probs[:, -1], 1.0 - ids[:, :-1].detach().sum(1).round())


def _reference_layer(ours):
    """An ``nn.TransformerDecoderLayer`` copy of one cached decoder layer (the plain, uncached form)."""
    d = ours.norm1.normalized_shape[0]
    ref = torch.nn.TransformerDecoderLayer(d, ours.self_attn.num_heads, 2 * d, dropout=0.0, batch_first=True)
    ref.self_attn.load_state_dict(ours.self_attn.state_dict())
    ref.multihead_attn.load_state_dict(ours.cross_attn.state_dict())
    ref.linear1.load_state_dict(ours.ff[0].state_dict())
    ref.linear2.load_state_dict(ours.ff[2].state_dict())
    for i in (1, 2, 3):
        getattr(ref, f"norm{i}").load_state_dict(getattr(ours, f"norm{i}").state_dict())
    return ref


def _reference_layers(dec):
    """Copies of all the decoder's layers."""
    return [_reference_layer(ours) for ours in dec.layers]


def _reference_decode(dec, refs, memory):
    """The decoder as the paper states it: n greedy steps, each re-running the causal decoder on the whole prefix."""
    n_seq, n = memory.shape[0], dec.n_agents
    taken = torch.zeros(n_seq, n, dtype=torch.bool)
    tokens, identities, probs = [], [], []
    previous = dec.bos.expand(n_seq, -1)
    for a in range(n):
        tokens.append(previous + memory[:, 1 + a])
        h = torch.stack(tokens, dim=1)
        causal = torch.nn.Transformer.generate_square_subsequent_mask(len(tokens))
        for ref in refs:
            h = ref(h, memory, tgt_mask=causal)
        p = torch.softmax(dec.head(h[:, -1]).masked_fill(taken, -torch.inf), dim=-1)
        hard = torch.zeros_like(p).scatter_(-1, p.detach().argmax(-1, keepdim=True), 1.0)
        identity = hard + p - p.detach()
        taken = taken | hard.bool()
        identities.append(identity)
        probs.append(p)
        previous = dec.id_embed(identity)
    return torch.stack(identities, dim=1), torch.stack(probs, dim=1)


@pytest.mark.parametrize(("n", "layers"), [(2, 1), (4, 1), (5, 2)])
def test_encoder_and_cached_decoder_equal_the_plain_transformer_forms(n, layers):
    """Outputs and gradients of the rewritten encoder (no nn.MultiheadAttention packing) and the cached,
    n - 1 step decoder equal nn.TransformerEncoder and a decoder re-run on the whole prefix at each of the n steps."""
    torch.manual_seed(n)
    enc, dec = ContextualStateEncoder(7, 3, 16, 4, layers), AgentIdentityDecoder(n, 16, 4, layers)
    refs = _reference_layers(dec)
    state, obs = torch.randn(50, 7), torch.randn(50, n, 3)
    weights = torch.randn(n, n)

    def run(plain):
        for p in list(enc.parameters()) + list(dec.parameters()):
            p.grad = None
        if plain:
            tokens = torch.cat([enc.state_proj(state).unsqueeze(1), enc.obs_proj(obs)], dim=1)
            memory = enc.encoder(tokens)
            c_hat = memory[:, 0]
            ids, probs = _reference_decode(dec, refs, memory)
        else:
            memory, c_hat = enc(state, obs)
            ids, probs = dec(memory, sample=False)
        ((ids * weights).sum() + (probs * weights).sum() + c_hat.pow(2).sum()).backward()
        grads = [p.grad.clone() for p in enc.parameters()]
        # the reference's layers are copies: its shared parameters are bos, id_embed and head
        grads += [p.grad.clone() for p in (dec.bos, dec.head.weight, dec.head.bias)]
        if n > 2:
            grads.append(dec.id_embed.weight.grad.clone())
        layer_grads = [
            [p.grad.clone() for p in (ref if plain else ours).parameters()] for ref, ours in zip(refs, dec.layers)
        ]
        return memory.detach(), c_hat.detach(), ids.detach(), probs.detach(), grads, layer_grads

    new, old = run(False), run(True)
    for a, b in zip(new[:4], old[:4]):
        torch.testing.assert_close(a, b, atol=1e-6, rtol=1e-5)
    for a, b in zip(new[4], old[4]):
        torch.testing.assert_close(a, b, atol=1e-5, rtol=1e-4)
    for ours, ref in zip(new[5], old[5]):  # per layer, in the same parameter order (attention, feed-forward, norms)
        for a, b in zip(ours, ref, strict=True):
            torch.testing.assert_close(a, b, atol=1e-5, rtol=1e-4)


def test_identity_draws_follow_the_masked_probabilities():
    from caid_algo.caid.identity import _draw

    torch.manual_seed(0)
    p = torch.tensor([[0.0, 0.2, 0.0, 0.8], [0.5, 0.0, 0.5, 0.0], [0.0, 0.0, 0.0, 1.0], [1.0, 0.0, 0.0, 0.0]])
    idx = _draw(p.repeat(20_000, 1)).view(20_000, 4)  # [draw, row]
    for row in range(4):
        freq = torch.bincount(idx[:, row], minlength=4).float() / 20_000
        assert (freq[p[row] == 0] == 0).all()  # a taken identity is never drawn
        torch.testing.assert_close(freq, p[row], atol=0.015, rtol=0)


def test_unit_regulator_starts_as_the_identity_map():
    torch.manual_seed(0)
    qs = torch.randn(16, 4, 9)
    ids = torch.nn.functional.one_hot(torch.stack([torch.randperm(4) for _ in range(16)]), 4).float()
    torch.testing.assert_close(ActionRegulator(4, init="unit")(qs, ids), qs, rtol=0, atol=0)
    # PyTorch's init gives the identities different scales at step 0 (the pilot's "default" arm)
    scales = ActionRegulator(4, init="default").w(torch.eye(4)).abs().flatten()
    assert scales.max() > scales.min()
    with pytest.raises(ValueError, match="regulator init"):
        ActionRegulator(4, init="ones")


def _target_pass_twice(**kwargs):
    model = CAID(lambda: CoordinationGame(), n_envs=2, batch_size=4, buffer_size=16, seed=0, **kwargs)
    model.learn(40)
    batch = model.replay_buffer.sample(4)
    qs = torch.randn(*batch.obs.shape[:3], model.dims.n_actions)
    with torch.no_grad():
        return [model._regulate(qs, batch, model.target)[0] for _ in range(2)], model


def test_greedy_target_identities_take_the_noise_out_of_the_target_pass():
    # with 2 agents and fresh weights both identity orders are likely, so sampled target passes differ
    (a, b), _ = _target_pass_twice(target_identities="sampled", regulator_init="default")
    assert not torch.equal(a, b)
    (a, b), model = _target_pass_twice(target_identities="greedy", regulator_init="default")
    torch.testing.assert_close(a, b, rtol=0, atol=0)
    # the online pass still samples
    batch = model.replay_buffer.sample(4)
    qs = torch.randn(*batch.obs.shape[:3], model.dims.n_actions)
    with torch.no_grad():
        online = [model._regulate(qs, batch, model.online)[0] for _ in range(4)]
    assert any(not torch.equal(online[0], o) for o in online[1:])


def test_caid_open_choices_are_checked_and_saved(tmp_path):
    with pytest.raises(ValueError, match="regulator_init"):
        CAID(lambda: CoordinationGame(), regulator_init="zero")
    with pytest.raises(ValueError, match="target_identities"):
        CAID(lambda: CoordinationGame(), target_identities="index")
    model = CAID(lambda: CoordinationGame(), n_envs=2, regulator_init="unit", target_identities="greedy")
    model.save(tmp_path / "m")
    loaded = CAID.load(tmp_path / "m.zip")
    assert (loaded.regulator_init, loaded.target_identities) == ("unit", "greedy")
