"""Weighted QMIX (CW-QMIX, OW-QMIX): the paper's matrix game, learning, save/load of Q*, the weightings, Q*."""

import numpy as np
import pytest
import torch
from coordination_game import CoordinationGame
from matrix_game import OPTIMAL, PAYOFF, MatrixGame

from caid_algo.baselines import QMIX
from caid_algo.common.agent import build_inputs
from caid_algo.mixers import QMixer
from caid_algo.wqmix import (
    ALPHA,
    CWQMIX,
    OWQMIX,
    CentralMixer,
    centrally_weighted,
    optimistically_weighted,
    weighted_td_loss,
)

MODELS = [CWQMIX, OWQMIX]
SMALL = {"n_envs": 2, "batch_size": 2, "buffer_size": 8, "target_update_interval": 2}
# the paper's matrix-game setting: uniform exploration over the joint actions throughout (epsilon = 1)
UNIFORM = {"exploration_initial_eps": 1.0, "exploration_final_eps": 1.0, "n_envs": 8, "batch_size": 32,
           "buffer_size": 500, "target_update_interval": 20}  # fmt: skip
FAST = {"n_envs": 4, "batch_size": 32, "buffer_size": 500, "exploration_steps": 1000, "target_update_interval": 20,
        "learning_rate": 3e-3}  # fmt: skip
MATRIX_OBS = {"obs": np.ones((2, 5), np.float32), "action_mask": np.ones((2, 3), np.int8)}
JOINT = torch.cartesian_prod(torch.arange(3), torch.arange(3))  # the 9 joint actions [9, 2], row-major


@torch.no_grad()
def joint_tables(model):
    """Q_tot and Q* of the matrix game's 9 joint actions ``[3, 3]`` (the game's one observation)."""
    inputs = build_inputs(torch.ones(1, 2, 5), torch.full((1, 2), -1), 3, True)  # [1, 2, in]
    q, _ = model.agent(inputs, model.agent.init_hidden(1, 2))  # [1, 2, 3]
    central = model.online["central_agent"]
    cq, _ = central(inputs, central.init_hidden(1, 2))  # [1, 2, 3] (embed 1)
    state = torch.ones(1, 9, 5)
    agents = torch.arange(2)
    q_tot = model.mixer(q[0][agents, JOINT].reshape(1, 9, 2), state)
    q_star = model.online["central_mixer"](cq[0][agents, JOINT].reshape(1, 9, 2), state)
    return q_tot.reshape(3, 3).numpy(), q_star.reshape(3, 3).numpy()


# ------------------------------------------------------------------ the paper's matrix game
def test_matrix_game_weighted_recover_optimum_qmix_does_not():
    greedy = {}
    for cls in (QMIX, CWQMIX, OWQMIX):
        model = cls(lambda: MatrixGame(), seed=0, **UNIFORM)
        model.learn(1500)
        actions, _ = model.predict(MATRIX_OBS, deterministic=True)
        greedy[cls.__name__] = tuple(int(a) for a in actions)
        if cls is not QMIX:
            q_tot, q_star = joint_tables(model)
            np.testing.assert_allclose(q_star, PAYOFF, atol=1.5)  # Q* represents the non-monotonic payoff
            assert abs(q_tot[OPTIMAL] - PAYOFF[OPTIMAL]) < 1.5  # Q_tot is right where it matters
            assert np.unravel_index(q_tot.argmax(), q_tot.shape) == OPTIMAL
    assert greedy["CWQMIX"] == OPTIMAL and greedy["OWQMIX"] == OPTIMAL
    assert greedy["QMIX"] != OPTIMAL  # the monotonic projection under uniform data misses (A, A)


# ------------------------------------------------------------------ learning, save/load
@pytest.mark.parametrize("cls", MODELS)
def test_beats_random_on_contextual_coordination(cls):
    model = cls(lambda: CoordinationGame(), seed=0, **FAST)
    model.learn(3000)
    result = model.evaluate(20, seed=100)
    assert result["return_mean"] >= 0.8 * 5.0 > 4 * 5 / 9  # optimal 5, random 5/9
    stats = model.train()  # one more step, for its statistics (the logger clears them at each dump)
    assert np.isfinite(stats["central_loss"])
    assert stats["loss"] == pytest.approx(stats["qmix_loss"] + stats["central_loss"])
    assert model.alpha <= stats["weight_mean"] <= 1.0


@pytest.mark.parametrize("cls", MODELS)
def test_save_load_keeps_q_star_and_the_weighting(cls, tmp_path):
    # test_algorithm_contract.py checks predictions, networks and counters; here what Weighted QMIX adds
    model = cls(lambda: CoordinationGame(), seed=1, alpha=0.3, central_mixing_embed_dim=16, **SMALL)
    model.learn(60)
    assert {"central_agent", "central_mixer"} <= set(model.target.keys())  # Q* has target copies
    model.save(tmp_path / "model")
    loaded = cls.load(tmp_path / "model.zip")
    assert loaded.alpha == 0.3 and loaded.central_mixing_embed_dim == 16
    assert any(k.startswith("central_mixer.") for k in loaded.target.state_dict())
    batch = model.replay_buffer.sample(2)
    with torch.no_grad():  # the central Q* predicts the same after the round trip
        torch.testing.assert_close(loaded._central_qs(loaded.online, batch), model._central_qs(model.online, batch))


def test_alpha_one_makes_the_weightings_equal():
    # with alpha = 1 both weightings are 1 everywhere: CW and OW must train the very same networks
    models = [cls(lambda: CoordinationGame(), seed=2, alpha=1.0, **SMALL).learn(80) for cls in MODELS]
    assert models[0].n_updates >= 3
    for k, v in models[0].online.state_dict().items():
        torch.testing.assert_close(models[1].online.state_dict()[k], v, rtol=0, atol=0)
    # with alpha < 1 the weightings differ, and so do QMIX's networks (Q*'s own loss is unweighted)
    cw, ow = (cls(lambda: CoordinationGame(), seed=2, alpha=0.1, **SMALL).learn(80) for cls in MODELS)
    assert not torch.equal(cw.mixer.hyper_b1.weight, ow.mixer.hyper_b1.weight)


@pytest.mark.parametrize(
    ("kwargs", "error", "match"),
    [({"alpha": 0.0}, ValueError, "alpha"), ({"alpha": 1.5}, ValueError, "alpha"),
     ({"alpha": "0.1"}, TypeError, "alpha"), ({"central_mixing_embed_dim": 0}, ValueError, "central_mixing_embed_dim"),
     ({"central_action_embed": 2.0}, TypeError, "central_action_embed")],
)  # fmt: skip
def test_bad_arguments(kwargs, error, match):
    with pytest.raises(error, match=match):
        CWQMIX(lambda: CoordinationGame(), **kwargs)


def test_default_alpha_is_the_authors():
    assert ALPHA == 0.1 and CWQMIX(lambda: CoordinationGame(), **SMALL).alpha == 0.1


# ------------------------------------------------------------------ module checks
def test_centrally_weighted_by_hand():
    alpha = 0.25
    # four transitions of one episode, two agents
    actions = torch.tensor([[[0, 1], [2, 1], [2, 1], [0, 0]]])  # [1, 4, 2]
    greedy = torch.tensor([[[0, 1], [0, 1], [0, 1], [0, 1]]])
    targets = torch.tensor([[[-5.0], [3.0], [1.0], [2.0]]])
    qstar_greedy = torch.tensor([[[0.0], [2.0], [2.0], [2.0]]])
    # t0: the greedy joint action (even with y < Q*(s, u_hat)); t1: y > Q*(s, u_hat); t2: neither;
    # t3: y = Q*(s, u_hat), not greedy (the inequality is strict)
    w = centrally_weighted(actions, greedy, targets, qstar_greedy, alpha)
    torch.testing.assert_close(w, torch.tensor([[[1.0], [1.0], [alpha], [alpha]]]))


def test_optimistically_weighted_by_hand():
    alpha = 0.5
    q_tot = torch.tensor([[[0.0], [2.0], [1.0]]])
    targets = torch.tensor([[[1.0], [1.0], [1.0]]])
    # underestimated -> 1, overestimated -> alpha, exact -> alpha
    w = optimistically_weighted(q_tot, targets, alpha)
    torch.testing.assert_close(w, torch.tensor([[[1.0], [alpha], [alpha]]]))


def test_weighted_td_loss_by_hand():
    td = torch.tensor([[[2.0], [1.0], [4.0]]], requires_grad=True)
    w = torch.tensor([[[1.0], [0.1], [1.0]]])
    mask = torch.tensor([[[1.0], [1.0], [0.0]]])  # the last step is padding
    loss = weighted_td_loss(td, w, mask)
    torch.testing.assert_close(loss, torch.tensor(0.5 * (4.0 + 0.1) / 2))
    loss.backward()
    torch.testing.assert_close(td.grad, torch.tensor([[[1.0], [0.05], [0.0]]]))


def _fit(mixer, utilities, steps=400):
    """Fit ``mixer`` over learnable per-agent utilities ``[2, 3]`` to the payoff; :return: |error| ``[3, 3]``."""
    opt = torch.optim.Adam([*mixer.parameters(), utilities], lr=1e-2)
    state = torch.ones(1, 9, 5)
    target = torch.as_tensor(PAYOFF).reshape(1, 9, 1)
    for _ in range(steps):
        pred = mixer(utilities[torch.arange(2), JOINT].reshape(1, 9, 2), state)
        loss = (pred - target).pow(2).mean()
        opt.zero_grad()
        loss.backward()
        opt.step()
    return (pred - target).abs().reshape(3, 3).detach().numpy()


def test_central_q_is_unconstrained_where_qmix_is_monotonic():
    torch.manual_seed(0)
    central_error = _fit(CentralMixer(2, 5, embed_dim=32), torch.randn(2, 3, requires_grad=True))
    qmix_error = _fit(QMixer(2, 5, mixing_embed_dim=8, hypernet_embed=16), torch.randn(2, 3, requires_grad=True))
    assert central_error.max() < 0.5  # Q* fits the non-monotonic payoff
    assert qmix_error.max() > 3.0  # a monotonic mixer cannot
    # Q* may decrease in an agent's utility (negative effective weights); QMIX's Q_tot never does
    qs = torch.randn(1, 64, 2, requires_grad=True)
    for mixer, can_decrease in ((CentralMixer(2, 5, embed_dim=32), True), (QMixer(2, 5), False)):
        (grad,) = torch.autograd.grad(mixer(qs, torch.randn(1, 64, 5)).sum(), qs)
        assert bool((grad < 0).any()) is can_decrease


def test_central_mixer_shapes_with_action_embed():
    mixer = CentralMixer(3, 4, action_embed=2, embed_dim=8)
    assert mixer(torch.randn(5, 7, 3, 2), torch.randn(5, 7, 4)).shape == (5, 7, 1)


def test_action_embed_trains():
    model = CWQMIX(lambda: CoordinationGame(), seed=0, central_action_embed=3, **SMALL).learn(40)
    assert model.n_updates >= 1 and np.isfinite(model.logger.name_to_value["train/central_loss"])
