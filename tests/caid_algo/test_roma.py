"""ROMA: role encoder (diagonal Gaussian, floored variance), role hypernetwork, the two regularisers by hand, masks,
greedy acting, learning, save/load of the role networks."""

import math

import numpy as np
import pytest
import torch
from coordination_game import CoordinationGame

from caid_algo.roma import (
    ROMA,
    ROMA_DEFAULTS,
    RoleAgent,
    RoleHypernetwork,
    RoleNetworks,
    identifiability_loss,
    specialisation_loss,
)
from caid_algo.roma.losses import gaussian_entropy, gaussian_kl

SMALL = {"n_envs": 2, "batch_size": 2, "buffer_size": 8, "target_update_interval": 2}
# test_learning.py's fast settings, but a target copy every 60 episodes (15 updates) instead of 20 (5 updates): with
# the faster one the role-generated heads overestimate on this game (Q_tot far above its bound 1 / (1 - gamma) = 100)
FAST = {"n_envs": 4, "batch_size": 32, "buffer_size": 500, "exploration_steps": 1000, "target_update_interval": 60,
        "learning_rate": 3e-3}  # fmt: skip
RANDOM_RETURN, OPTIMAL_RETURN = 5 / 9, 5.0  # the coordination game (see test_learning.py)


def test_defaults_are_the_authors():
    assert ROMA_DEFAULTS == {"latent_dim": 3, "role_hidden_dim": 16, "var_floor": 0.002, "kl_loss_weight": 1e-4,
                             "h_loss_weight": 1e-4, "dis_loss_weight": 1e-3, "soft_constraint_weight": 1.0,
                             "dis_time": 0, "dis_sigmoid": False}  # fmt: skip
    model = ROMA(lambda: CoordinationGame(), seed=0, **SMALL)
    nets = model.online["roles"]
    assert nets.encoder.net[0].out_features == 16 and nets.encoder.net[-1].out_features == 2 * 3
    assert nets.encoder.var_floor == 0.002 and nets.posterior.var_floor == 0.002
    # the posterior reads the GRU state and the agent input; the mixer is QMIX's
    assert nets.posterior.net[0].in_features == 64 + 2 + 3 + 2
    assert type(model.mixer).__name__ == "QMixer"
    assert model.hparams["latent_dim"] == 3 and model.hparams["test_role"] == "mean"


def test_role_distribution_is_a_diagonal_gaussian_with_a_variance_floor():
    torch.manual_seed(0)
    nets = RoleNetworks(input_dim=7, rnn_hidden_dim=8, latent_dim=4, hidden_dim=16, var_floor=0.05)
    x = torch.randn(5, 3, 7)
    mean, var = nets.encoder(x)
    assert mean.shape == var.shape == (5, 3, 4) and (var >= 0.05).all()
    raw = nets.encoder.net(x)
    torch.testing.assert_close(mean, raw[..., :4])
    torch.testing.assert_close(var, raw[..., 4:].exp().clamp(min=0.05))  # exp of a log-variance, floored
    with torch.no_grad():
        nets.encoder.net[-1].bias[4:] = -50.0  # log-variance far below log(floor)
    assert torch.equal(nets.encoder(x)[1], torch.full((5, 3, 4), 0.05))
    # the role: a reparameterised sample [.., latent_dim] (or the mean), with the distribution's moments
    assert nets.roles(x).shape == (5, 3, 4)
    torch.testing.assert_close(nets.roles(x, sample=False), nets.encoder(x)[0])
    with torch.no_grad():
        nets.encoder.net[-1].bias[4:] = math.log(0.7)
        nets.encoder.net[-1].weight[4:] = 0.0
    one = x[:1, :1].expand(20000, 1, 7)
    draws = nets.roles(one)
    torch.testing.assert_close(draws.mean(0), nets.encoder(x[:1, :1])[0][0], atol=0.03, rtol=0)
    torch.testing.assert_close(draws.var(0), torch.full((1, 4), 0.7), atol=0.03, rtol=0)
    # the dissimilarity of every ordered pair, non-negative
    d = nets.pair_dissimilarity(torch.randn(5, 3, 4))
    assert d.shape == (5, 3, 3) and (d >= 0).all()
    roles = torch.randn(3, 4)
    pair = torch.cat([roles[2], roles[0]])
    torch.testing.assert_close(nets.pair_dissimilarity(roles)[2, 0], nets.dissimilarity(pair).abs()[0])


def test_hypernetwork_generates_each_agents_utility_head():
    torch.manual_seed(1)
    hyper = RoleHypernetwork(latent_dim=3, rnn_hidden_dim=8, n_actions=5, hidden_dim=16)
    w, b = hyper(torch.randn(4, 2, 3))
    assert w.shape == (4, 2, 8, 5) and b.shape == (4, 2, 5)
    agent = RoleAgent(input_dim=6 + 3, latent_dim=3, n_actions=5, hidden_dim=8, role_hidden_dim=16)
    assert not hasattr(agent, "fc2") and agent.fc1.in_features == 6
    x, hidden = torch.randn(4, 2, 6), torch.randn(4, 2, 8)
    roles_a, roles_b = torch.randn(4, 2, 3), torch.randn(4, 2, 3)
    (qa, ha), (qb, hb) = agent(torch.cat([x, roles_a], -1), hidden), agent(torch.cat([x, roles_b], -1), hidden)
    torch.testing.assert_close(ha, hb)  # the memory does not read the role
    w, b = agent.head(roles_a)
    for i in range(4):
        for j in range(2):  # Q_ij = h_ij W(rho_ij) + b(rho_ij), by hand
            torch.testing.assert_close(qa[i, j], ha[i, j] @ w[i, j] + b[i, j])
    assert not torch.allclose(qa, qb)


def test_kl_and_entropy_of_known_gaussians():
    # KL(N(0, 1) || N(1, 4)) = 0.5 (log 4 + (1 + 1) / 4 - 1); H(N(., 2)) = 0.5 log(2 pi e 2)
    kl = gaussian_kl(torch.tensor([0.0]), torch.tensor([1.0]), torch.tensor([1.0]), torch.tensor([4.0]))
    torch.testing.assert_close(kl, torch.tensor(0.5 * (math.log(4) + 0.5 - 1)))
    entropy = torch.tensor(0.5 * math.log(2 * math.pi * math.e * 2))
    torch.testing.assert_close(gaussian_entropy(torch.tensor([2.0])), entropy)
    g = torch.Generator().manual_seed(2)
    m1, m2 = torch.randn(6, 3, generator=g), torch.randn(6, 3, generator=g)
    v1, v2 = torch.rand(6, 3, generator=g) + 0.1, torch.rand(6, 3, generator=g) + 0.1
    normal = torch.distributions.Normal
    ref = torch.distributions.kl_divergence(normal(m1, v1.sqrt()), normal(m2, v2.sqrt()))
    torch.testing.assert_close(gaussian_kl(m1, v1, m2, v2), ref.sum(-1))


def test_identifiability_loss_by_hand_and_padding_contributes_nothing():
    # B = 2 episodes, T = 2 steps, one agent, L = 1; episode 1 has one step (its step 1 is padding)
    mean = torch.tensor([[0.0, 0.5], [1.0, 7.0]]).reshape(2, 2, 1, 1)
    var = torch.tensor([[1.0, 2.0], [0.5, 3.0]]).reshape(2, 2, 1, 1)
    post_mean = torch.tensor([[1.0, 0.0], [1.0, 0.0]]).reshape(2, 2, 1, 1)
    post_var = torch.tensor([[4.0, 1.0], [0.5, 1.0]]).reshape(2, 2, 1, 1)
    valid = torch.tensor([[True, True], [True, False]])
    kw, hw = 0.3, 0.2

    def term(m, v, pm, pv):
        kl = 0.5 * (math.log(pv / v) + (v + (m - pm) ** 2) / pv - 1)
        return hw * 0.5 * math.log(2 * math.pi * math.e * v) + kw * kl

    step0 = (term(0.0, 1.0, 1.0, 4.0) + term(1.0, 0.5, 1.0, 0.5)) / 2  # both episodes
    step1 = term(0.5, 2.0, 0.0, 1.0)  # episode 0 only
    softplus = lambda x: math.log(1 + math.exp(x))  # noqa: E731
    expected = (softplus(step0) + softplus(step1)) / 2
    loss = identifiability_loss(mean, var, post_mean, post_var, valid, kw, hw)
    torch.testing.assert_close(loss, torch.tensor(expected))
    # padding holding anything (inf, nan) changes nothing
    for garbage in (float("inf"), float("nan"), 1e6):
        m2, v2 = mean.clone(), var.clone()
        m2[1, 1], v2[1, 1] = garbage, 1.0 if math.isnan(garbage) else abs(garbage)
        torch.testing.assert_close(identifiability_loss(m2, v2, post_mean, post_var, valid, kw, hw), loss)
    # the authors' clip before the softplus
    big = identifiability_loss(mean, var, post_mean + 1e4, post_var, valid, 1.0, 0.0)
    torch.testing.assert_close(big, torch.tensor(2e3))


def _specialisation_by_hand(roles, mean, var, dis, w_sc, clip=True, floor=True):
    """One step, one episode: the authors' loops over shifted pairs, written out with Python floats."""
    n, latent = len(roles), len(roles[0])
    mi, di = [], []
    for i in range(n):
        for j in range(n):
            s = 0.0
            for l in range(latent):
                logp = -0.5 * ((roles[j][l] - mean[i][l]) ** 2 / var[i][l] + math.log(2 * math.pi * var[i][l]))
                s += max(logp + 13.9, -13.9) if floor else logp + 13.9
            mi.append(s / latent)
            di.append(dis[i][j])
    norm = lambda xs: [(x - min(xs)) / (max(xs) - min(xs) + 1e-12) for x in xs]  # noqa: E731
    mi, di = norm(mi), norm(di)
    return (sum(di) - w_sc * sum(min(a + b, 1.0) if clip else a + b for a, b in zip(mi, di))) / (n * n)


def test_specialisation_loss_by_hand_with_its_clips():
    roles = [[0.0, 1.0], [0.2, 0.9], [40.0, -3.0]]  # agent 2 far away: its log-density under 0, 1 hits the floor
    mean = [[0.0, 1.0], [0.1, 1.0], [5.0, 0.0]]
    var = [[1.0, 0.5], [0.3, 0.4], [0.01, 2.0]]
    dis = [[0.0, 0.2, 0.9], [0.2, 0.05, 0.7], [0.9, 0.8, 0.1]]
    expected = _specialisation_by_hand(roles, mean, var, dis, 0.7)
    as_t = lambda x: torch.tensor(x).reshape(1, 1, 3, -1)  # noqa: E731
    valid = torch.ones(1, 1, dtype=torch.bool)
    loss = specialisation_loss(as_t(roles), as_t(mean), as_t(var), torch.tensor(dis).reshape(1, 1, 3, 3), valid, 0.7)
    torch.testing.assert_close(loss, torch.tensor(expected, dtype=torch.float32))
    # both clips are active here: a pair's normalised mi + d over 1 counts 1, and far roles' log-densities are floored
    assert expected > _specialisation_by_hand(roles, mean, var, dis, 0.7, clip=False)
    assert expected != pytest.approx(_specialisation_by_hand(roles, mean, var, dis, 0.7, floor=False))
    # masks: a padded step (and a padded episode) changes nothing
    r2, m2, v2 = as_t(roles).repeat(2, 2, 1, 1), as_t(mean).repeat(2, 2, 1, 1), as_t(var).repeat(2, 2, 1, 1)
    d2 = torch.tensor(dis).reshape(1, 1, 3, 3).repeat(2, 2, 1, 1)
    r2[1, :], r2[0, 1], d2[1, :] = float("nan"), 1e6, float("inf")
    padded = torch.tensor([[True, False], [False, False]])
    torch.testing.assert_close(specialisation_loss(r2, m2, v2, d2, padded, 0.7), loss)


def test_roles_are_decentralised_and_greedy_acting_takes_the_mean():
    model = ROMA(lambda: CoordinationGame(), seed=0, **SMALL)
    obs, last = torch.rand(7, 2, 2), torch.randint(-1, 3, (7, 2))
    torch.manual_seed(3)
    inputs = model._agent_inputs(obs, last, model.online)
    assert inputs.shape == (7, 2, 2 + 3 + 2 + 3)  # the role last
    other = obs.clone()
    other[:, 1] = torch.rand(7, 2) * 10
    torch.manual_seed(3)  # the same noise: agent 0's role reads agent 0's input only
    torch.testing.assert_close(model._agent_inputs(other, last, model.online)[:, 0], inputs[:, 0])
    # which role each acting call takes
    seen = []
    roles = model.online["roles"].roles
    model.online["roles"].roles = lambda x, sample=True: seen.append(sample) or roles(x, sample)
    o = {"obs": np.random.default_rng(0).random((1, 2, 2)).astype(np.float32), "action_mask": np.ones((1, 2, 3))}
    model.predict(o, deterministic=True)
    model.predict(o, deterministic=False)
    assert seen == [False, True] and model._sample_roles
    model._roma["test_role"] = "sample"  # the authors': sampled at test time too
    model.predict(o, deterministic=True)
    assert seen[-1] is True
    del model.online["roles"].roles


def test_training_step_trains_every_role_network_and_the_schedule():
    model = ROMA(lambda: CoordinationGame(), seed=0, **SMALL)
    assert model.specialisation_weight() == 0.0  # t = 0, not past dis_time = 0 (the authors' step schedule)
    model.learn(40)
    assert model.specialisation_weight() == 1e-3
    before = {k: v.clone() for k, v in model.online.state_dict().items()}
    stats = model.train()
    assert all(np.isfinite(stats[k]) for k in ("loss", "td_loss", "ce_loss", "dis_loss", "role_var_mean"))
    total = stats["td_loss"] + stats["ce_loss"] + 1e-3 * stats["dis_loss"]
    torch.testing.assert_close(torch.tensor(stats["loss"]), torch.tensor(total))
    after = model.online.state_dict()
    for part in ("roles.encoder.", "roles.posterior.", "roles.dissimilarity.", "agent.head.", "agent.rnn.", "mixer."):
        assert any(not torch.equal(before[k], after[k]) for k in after if k.startswith(part)), part
    late = ROMA(lambda: CoordinationGame(), seed=0, dis_time=10_000, **SMALL)
    late.learn(40)
    assert late.specialisation_weight() == 0.0 and late.train()["dis_loss"] == 0.0
    sig = ROMA(lambda: CoordinationGame(), seed=0, dis_sigmoid=True, **SMALL)
    sig.num_timesteps = 10**7
    assert sig.specialisation_weight() == pytest.approx(1e-3 / 2)


def test_padded_steps_do_not_reach_the_role_losses():
    """Episodes of different lengths (success terminates): what padding holds does not change the regularisers."""
    model = ROMA(lambda: CoordinationGame(terminate_on_success=True), seed=2, **{**SMALL, "batch_size": 8})
    model.learn(120)
    batch = model.replay_buffer.sample(8, model.device)
    assert (batch.mask == 0).any()  # some padding in the batch
    torch.manual_seed(0)
    reference, _ = model.role_losses(batch)
    pad = torch.cat([batch.mask, torch.zeros_like(batch.mask[:, :1])], dim=1)[..., 0] == 0  # [B, T + 1]
    obs = batch.obs.clone()
    obs[pad] = 1e3
    torch.manual_seed(0)
    torch.testing.assert_close(model.role_losses(batch._replace(obs=obs))[0], reference)


def test_beats_random_on_contextual_coordination():
    model = ROMA(lambda: CoordinationGame(), seed=0, **FAST)
    model.learn(3000)
    result = model.evaluate(20, seed=100)
    assert result["return_mean"] >= 0.8 * OPTIMAL_RETURN > 4 * RANDOM_RETURN
    assert result["success_mean"] >= 0.8


def test_save_load_keeps_the_role_networks_and_their_noise(tmp_path):
    # test_algorithm_contract.py checks predictions, networks and counters; here what ROMA adds
    model = ROMA(lambda: CoordinationGame(), seed=1, **SMALL)
    model.learn(60)
    model.save(tmp_path / "model")
    loaded = ROMA.load(tmp_path / "model.zip")
    torch.manual_seed(7)
    q1 = model._agent_inputs(torch.rand(3, 2, 2), torch.zeros(3, 2, dtype=torch.long), model.online)
    torch.manual_seed(7)
    q2 = loaded._agent_inputs(torch.rand(3, 2, 2), torch.zeros(3, 2, dtype=torch.long), loaded.online)
    torch.testing.assert_close(q1, q2, rtol=0, atol=0)  # sampled roles too, from the same noise
    for part in ("online", "target"):
        assert {"roles.posterior.net.0.weight", "agent.head.weight.weight"} <= set(getattr(loaded, part).state_dict())


def test_helpful_errors():
    make = lambda: CoordinationGame()  # noqa: E731
    with pytest.raises(ValueError, match="latent_dim must be an integer >= 1, got 0"):
        ROMA(make, latent_dim=0)
    with pytest.raises(TypeError, match="latent_dim"):
        ROMA(make, latent_dim=3.0)
    with pytest.raises(ValueError, match="var_floor"):
        ROMA(make, var_floor=0.0)
    with pytest.raises(ValueError, match="kl_loss_weight"):
        ROMA(make, kl_loss_weight=-1e-4)
    with pytest.raises(TypeError, match="dis_sigmoid"):
        ROMA(make, dis_sigmoid=1)
    with pytest.raises(ValueError, match=r"test_role must be one of \['mean', 'sample'\], got 'mode'"):
        ROMA(make, test_role="mode")
    with pytest.raises(ValueError, match="batch_size"):
        ROMA(make, batch_size=0)
