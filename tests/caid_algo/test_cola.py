"""COLA: the consensus builder (one-hot consensus, cross-view loss, EMA teacher, centre), learning, save/load."""

import numpy as np
import pytest
import torch
from coordination_game import CoordinationGame
from torch.nn import functional as F

from caid_algo.cola import COLA, COLA_DEFAULTS, ConsensusAgent, ConsensusBuilder

SMALL = {"n_envs": 2, "batch_size": 2, "buffer_size": 8, "target_update_interval": 2}
FAST = {"n_envs": 4, "batch_size": 32, "buffer_size": 500, "exploration_steps": 1000, "target_update_interval": 20,
        "learning_rate": 3e-3}  # fmt: skip
RANDOM_RETURN, OPTIMAL_RETURN = 5 / 9, 5.0  # the coordination game (see test_learning.py)


def test_defaults_are_the_authors():
    assert COLA_DEFAULTS == {"n_consensus": 4, "consensus_hidden_dim": 64, "consensus_embed_dim": 4,
                             "teacher_momentum": 0.996, "centre_momentum": 0.9, "student_temperature": 0.1,
                             "teacher_temperature": 0.04}  # fmt: skip
    model = COLA(lambda: CoordinationGame(), seed=0, **SMALL)
    builder = model.online["consensus"]
    assert (builder.teacher_momentum, builder.centre_momentum) == (0.996, 0.9)
    assert (builder.student_temperature, builder.teacher_temperature) == (0.1, 0.04)
    assert builder.n_consensus == 4 and builder.student[-1].out_features == 4


def test_consensus_is_one_hot_and_decentralised():
    model = COLA(lambda: CoordinationGame(), n_consensus=5, seed=0, **SMALL)
    obs = torch.rand(7, 2, 2)  # [B, n, o]
    last = torch.randint(-1, 3, (7, 2))
    inputs = model._agent_inputs(obs, last, model.online)  # [B, n, o + A + n + K]
    assert inputs.shape == (7, 2, 2 + 3 + 2 + 5)
    consensus = inputs[..., -5:]
    assert set(consensus.unique().tolist()) <= {0.0, 1.0} and (consensus.sum(-1) == 1).all()
    # an agent's consensus reads its own input only: changing agent 1's observation leaves agent 0's
    other = obs.clone()
    other[:, 1] = torch.rand(7, 2) * 10
    torch.testing.assert_close(model._agent_inputs(other, last, model.online)[:, 0], inputs[:, 0])
    # the agent's GRU reads the input without the consensus, its output layer the consensus too
    assert model.agent.fc1.in_features == 2 + 3 + 2 and model.agent.fc2.in_features == 2 * 64


def test_consensus_agent_routes_the_consensus_after_the_gru():
    torch.manual_seed(0)
    agent = ConsensusAgent(input_dim=6 + 4, n_consensus=4, n_actions=3, hidden_dim=8)
    x, hidden = torch.rand(2, 3, 6), torch.rand(2, 3, 8)
    a = torch.cat([x, F.one_hot(torch.zeros(2, 3, dtype=torch.long), 4).float()], -1)
    b = torch.cat([x, F.one_hot(torch.full((2, 3), 2), 4).float()], -1)
    (qa, ha), (qb, hb) = agent(a, hidden), agent(b, hidden)
    torch.testing.assert_close(ha, hb)  # the memory does not see the consensus
    assert not torch.allclose(qa, qb)  # the Q-values do


def test_loss_is_the_centred_sharpened_cross_view_distillation():
    torch.manual_seed(1)
    builder = ConsensusBuilder(5, n_consensus=3, hidden_dim=8)
    builder.centre.copy_(torch.tensor([0.3, -0.2, 0.5]))
    with torch.no_grad():  # a teacher apart from the student
        for p in builder.teacher.parameters():
            p.add_(0.5 * torch.randn_like(p))
    views = torch.randn(4, 3, 5)  # 4 states, 3 agents
    loss, teacher_mean = builder.loss(views)
    expected, terms = 0.0, 0
    for s in range(4):
        for i in range(3):
            target = F.softmax((builder.teacher(views[s, i]) - builder.centre) / 0.04, -1)  # centred, sharpened
            for j in range(3):
                if i != j:
                    expected -= (target * F.log_softmax(builder.student(views[s, j]) / 0.1, -1)).sum()
                    terms += 1
    torch.testing.assert_close(loss, expected / terms)
    torch.testing.assert_close(teacher_mean, builder.teacher(views).reshape(-1, 3).mean(0))
    loss.backward()
    assert all(p.grad is None for p in builder.teacher.parameters())  # the teacher learns by EMA only
    assert all(p.grad is not None for p in builder.student.parameters())
    assert builder.loss(torch.randn(4, 1, 5))[0].item() == 0.0  # one agent: no other view to agree with


def test_teacher_is_the_ema_of_the_student_and_the_centre_moves():
    torch.manual_seed(2)
    builder = ConsensusBuilder(5, n_consensus=3, hidden_dim=8, teacher_momentum=0.9, centre_momentum=0.7)
    for t, s in zip(builder.teacher.parameters(), builder.student.parameters()):
        torch.testing.assert_close(t, s)  # the teacher starts as the student
        assert not t.requires_grad
    with torch.no_grad():
        for p in builder.student.parameters():
            p.add_(torch.randn_like(p))
    teacher_before = [t.clone() for t in builder.teacher.parameters()]
    centre_before = torch.tensor([1.0, -1.0, 2.0])
    builder.centre.copy_(centre_before)
    mean = torch.tensor([0.5, 0.5, -0.5])
    builder.update(mean)
    torch.testing.assert_close(builder.centre, 0.7 * centre_before + 0.3 * mean)
    for t, t0, s in zip(builder.teacher.parameters(), teacher_before, builder.student.parameters()):
        torch.testing.assert_close(t, 0.9 * t0 + 0.1 * s)
    assert {"centre", "teacher.0.weight", "student.0.weight"} <= set(builder.state_dict())


def test_training_step_updates_student_then_teacher_and_centre():
    model = COLA(lambda: CoordinationGame(), seed=0, **SMALL)
    model.learn(40)
    builder = model.online["consensus"]
    teacher = [t.clone() for t in builder.teacher.parameters()]
    student = [s.clone() for s in builder.student.parameters()]
    centre = builder.centre.clone()
    stats = model.train()
    assert np.isfinite(stats["contrastive_loss"]) and np.isfinite(stats["loss"])
    assert 1 <= stats["consensus_classes"] <= 4
    assert not all(torch.equal(s0, s) for s0, s in zip(student, builder.student.parameters()))
    for t, t0, s in zip(builder.teacher.parameters(), teacher, builder.student.parameters()):
        torch.testing.assert_close(t, 0.996 * t0 + 0.004 * s)  # EMA towards the student after its step
    assert not torch.equal(builder.centre, centre)


def test_consensus_agrees_across_viewpoints_and_tells_states_apart():
    """Three states, each seen by three agents through different linear views plus noise: after 500 updates
    every agent infers the same consensus of a state, and the three states get three different ones."""
    g = torch.Generator().manual_seed(0)
    torch.manual_seed(0)
    n_states, n_agents, d = 3, 3, 8
    prototypes = torch.randn(n_states, d, generator=g)
    views = torch.randn(n_agents, d, d, generator=g) / d**0.5 + torch.eye(d)  # agent a sees V_a s

    def sample(m):
        s = torch.randint(n_states, (m,), generator=g)
        x = torch.einsum("aij,mj->mai", views, prototypes[s])
        return x + 0.1 * torch.randn(m, n_agents, d, generator=g), s

    builder = ConsensusBuilder(d, n_consensus=4, hidden_dim=32)
    optimizer = torch.optim.Adam(builder.student.parameters(), lr=1e-3)
    x_test, s_test = sample(300)

    def agreement():
        c = builder.consensus(x_test).argmax(-1)  # [m, n]
        return (c == c[:, :1]).all(1).float().mean().item(), c

    _, c = agreement()
    assert len(c.unique()) < n_states  # untrained: the states are not told apart
    for _ in range(500):
        loss, teacher_mean = builder.loss(sample(64)[0])
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
        builder.update(teacher_mean)
    after, c = agreement()
    assert after >= 0.97
    majority = [int(torch.mode(c[s_test == k].flatten()).values) for k in range(n_states)]
    assert len(set(majority)) == n_states  # different states, different consensus
    for k in range(n_states):
        assert (c[s_test == k] == majority[k]).float().mean() >= 0.95


def test_beats_random_on_contextual_coordination():
    model = COLA(lambda: CoordinationGame(), seed=0, **FAST)
    model.learn(3000)
    result = model.evaluate(20, seed=100)
    assert result["return_mean"] >= 0.8 * OPTIMAL_RETURN > 4 * RANDOM_RETURN
    assert result["success_mean"] >= 0.8


def test_save_load_keeps_the_teacher_and_centre(tmp_path):
    # test_algorithm_contract.py checks predictions, networks and counters; here what COLA adds
    model = COLA(lambda: CoordinationGame(), seed=1, **SMALL)
    model.learn(60)
    assert model.online["consensus"].centre.abs().sum() > 0  # trained: a centre and teacher of its own
    model.save(tmp_path / "model")
    loaded = COLA.load(tmp_path / "model.zip")
    for part in ("online", "target"):
        restored = getattr(loaded, part).state_dict()
        assert {"consensus.centre", "consensus.teacher.0.weight"} <= set(restored)
        torch.testing.assert_close(restored["consensus.centre"], getattr(model, part).state_dict()["consensus.centre"])
    assert loaded.online["consensus"].teacher_momentum == model.online["consensus"].teacher_momentum


def test_helpful_errors():
    make = lambda: CoordinationGame()  # noqa: E731
    with pytest.raises(ValueError, match="n_consensus must be an integer >= 2, got 1"):
        COLA(make, n_consensus=1)
    with pytest.raises(TypeError, match="n_consensus"):
        COLA(make, n_consensus=4.0)
    with pytest.raises(ValueError, match="teacher_momentum"):
        COLA(make, teacher_momentum=1.5)
    with pytest.raises(ValueError, match="teacher_temperature"):
        COLA(make, teacher_temperature=0.0)
    with pytest.raises(TypeError, match="student_temperature"):
        COLA(make, student_temperature="0.1")
    with pytest.raises(ValueError, match="batch_size"):
        COLA(make, batch_size=0)
