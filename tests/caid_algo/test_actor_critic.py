"""The on-policy loop and its actor-critics VMIX and RIIT: learning, callbacks and logger, the papers' equations.

Save/load and resume are in test_algorithm_contract.py and the runs on every env family in test_families.py, as
for every algorithm."""

import numpy as np
import pytest
import torch
from coordination_game import CoordinationGame
from stable_baselines3.common.callbacks import BaseCallback, CallbackList, CheckpointCallback
from stable_baselines3.common.logger import configure

from caid_algo.actor_critic import RIIT, VMIX
from caid_algo.actor_critic.learner import riit_actor_loss, riit_critic_loss, vmix_loss
from caid_algo.actor_critic.networks import AgentCritic
from caid_algo.common.buffer import Episode, stack_episodes
from caid_algo.common.categorical import entropy, explore, masked_log_softmax, masked_softmax, sample
from caid_algo.mixers import QMixer

RANDOM_RETURN = 5 / 9  # 5 steps, success probability 1/9 each
OPTIMAL_RETURN = 5.0
FAST_RIIT = {"learning_starts": 16, "batch_size": 8, "off_batch_size": 16, "buffer_size": 500,
             "target_update_interval": 20}  # fmt: skip
TINY = {
    VMIX: {"train_every_episodes": 2},
    RIIT: {"train_every_episodes": 2, "learning_starts": 2, "batch_size": 2, "off_batch_size": 2, "buffer_size": 8,
           "target_update_interval": 3},
}  # fmt: skip


class FiniteCoordinationGame(CoordinationGame):
    """The coordination game as the finite-horizon game it is: its time limit ends it (a termination).

    VMIX bootstraps its online value, with no target copy (as PyMARL2's ``policy_gradient_v2``); on the
    plain game every episode ends by truncation, so every return bootstraps from the value of a final
    observation that no update ever regresses, and that feedback makes VMIX's values diverge there
    (seen from seed 0 on: values in the thousands within 3000 steps). docs/baselines/vmix.md says so.
    """

    def step(self, actions):
        obs, rewards, terms, truncs, infos = super().step(actions)
        return obs, rewards, {a: terms[a] or truncs[a] for a in terms}, {a: False for a in truncs}, infos


# ------------------------------------------------------------------------------------ learning
LEARNING = [(VMIX, FiniteCoordinationGame, {"exploration_steps": 1000}), (RIIT, CoordinationGame, FAST_RIIT)]


@pytest.mark.parametrize(("cls", "game", "kwargs"), LEARNING, ids=["VMIX", "RIIT"])
def test_beats_random_on_contextual_coordination(cls, game, kwargs):
    model = cls(lambda: game(), n_envs=4, seed=0, **kwargs)
    model.learn(3000)
    assert model.n_updates >= 100
    result = model.evaluate(20, seed=100)
    assert result["return_mean"] >= 0.8 * OPTIMAL_RETURN > 4 * RANDOM_RETURN
    assert result["success_mean"] >= 0.8


# ------------------------------------------------------------------------------------ callbacks and logger
# (save/load and resume: test_algorithm_contract.py, as for every algorithm)
class Counting(BaseCallback):
    """Stops after ``n`` steps; counts the rollouts (one per update, as SB3's on-policy loop)."""

    def __init__(self, n):
        super().__init__()
        self.n, self.starts, self.ends = n, 0, 0

    def _on_rollout_start(self):
        self.starts += 1

    def _on_rollout_end(self):
        self.ends += 1

    def _on_step(self):
        return self.n_calls < self.n


@pytest.mark.parametrize("cls", [VMIX, RIIT])
def test_callbacks_and_logger(cls, tmp_path):
    count = Counting(100)
    ckpt = CheckpointCallback(save_freq=10, save_path=str(tmp_path), name_prefix="m", save_replay_buffer=True)
    model = cls(lambda: CoordinationGame(), n_envs=2, seed=0, **TINY[cls])
    model.set_logger(configure(str(tmp_path), ["csv"]))
    model.learn(1000, callback=CallbackList([ckpt, count]), log_interval=4)
    assert count.n_calls == 100 and model.num_timesteps == 200  # stopped by returning False, mid-batch
    # 2 envs x 5-step episodes + the reset step: an update every 6 steps, 16 of them in 100 steps
    assert model.n_updates == 16 and count.starts == count.ends == 17
    assert (tmp_path / "m_20_steps.zip").exists()
    assert (tmp_path / "m_replay_buffer_20_steps.pkl").exists() == (cls is RIIT)  # only RIIT keeps episodes
    cls.load(tmp_path / "m_20_steps.zip")
    keys = (tmp_path / "progress.csv").read_text().splitlines()[0].split(",")
    for key in ("rollout/ep_rew_mean", "rollout/success_mean", "rollout/exploration_rate", "time/fps"):
        assert key in keys
    assert "train/n_updates" in keys and ("train/loss" if cls is VMIX else "train/critic_loss") in keys


def test_bad_arguments_name_the_argument():
    with pytest.raises(ValueError, match="optimizer must be one of"):
        VMIX(lambda: CoordinationGame(), optimizer="sgd")
    with pytest.raises(ValueError, match="ent_coef must be"):
        VMIX(lambda: CoordinationGame(), ent_coef=-1)
    with pytest.raises(ValueError, match="batch_size 64 exceeds learning_starts 32"):
        RIIT(lambda: CoordinationGame(), batch_size=64, learning_starts=32)
    with pytest.raises(ValueError, match=r"policy_kwargs has unknown key\(s\) \['critic_hidden_dim'\]"):
        VMIX(lambda: CoordinationGame(), policy_kwargs={"critic_hidden_dim": 8})
    with pytest.raises(TypeError, match="train_every_episodes"):
        RIIT(lambda: CoordinationGame(), train_every_episodes=2.0)


# ------------------------------------------------------------------------------------ the equations
def test_mixing_is_monotonic_in_every_value():
    """A hand-set mixer: raw hypernetwork weights -2, -3 and -1 become |.|, so V_tot = ELU(2 V_1 + 3 V_2)."""
    mixer = QMixer(n_agents=2, state_dim=1, mixing_embed_dim=1, hypernet_embed=1)
    with torch.no_grad():
        for p in mixer.parameters():
            p.zero_()
        mixer.hyper_w1[0].bias.fill_(1.0)  # ReLU(1) = 1 into the last layer
        mixer.hyper_w1[2].weight.copy_(torch.tensor([[-2.0], [-3.0]]))
        mixer.hyper_w2[0].bias.fill_(1.0)
        mixer.hyper_w2[2].weight.fill_(-1.0)
    v = torch.tensor([[[1.0, 0.5], [-1.0, 0.0], [0.0, -2.0]]])  # [B=1, T=3, n=2]
    v_tot = mixer(v, torch.zeros(1, 3, 1)).squeeze(-1)
    expected = torch.nn.functional.elu(2 * v[..., 0] + 3 * v[..., 1])
    torch.testing.assert_close(v_tot, expected)
    # any mixer: dV_tot / dV_i >= 0 everywhere, and raising one V_i never lowers V_tot
    torch.manual_seed(0)
    mixer = QMixer(n_agents=3, state_dim=4)
    values = torch.randn(8, 5, 3, requires_grad=True)
    state = torch.randn(8, 5, 4)
    (grad,) = torch.autograd.grad(mixer(values, state).sum(), values)
    assert (grad >= 0).all() and (grad > 0).any()
    for i in range(3):
        raised = values.detach().clone()
        raised[..., i] += torch.rand(8, 5) * 3
        assert (mixer(raised, state) >= mixer(values.detach(), state) - 1e-6).all()


def test_masked_actions_get_probability_exactly_zero():
    logits = torch.tensor([[5.0, 50.0, -3.0, 0.0], [1e4, 0.0, 0.0, 0.0]], dtype=torch.float32)
    mask = torch.tensor([[1, 0, 1, 0], [0, 1, 1, 1]], dtype=torch.int8)
    probs = masked_softmax(logits, mask)
    assert (probs[mask == 0] == 0).all() and torch.allclose(probs.sum(-1), torch.ones(2))
    torch.testing.assert_close(probs[0, [0, 2]], torch.softmax(torch.tensor([5.0, -3.0]), -1))
    log_probs = masked_log_softmax(logits, mask)
    assert torch.isfinite(log_probs).all()
    torch.testing.assert_close(entropy(log_probs)[1], torch.log(torch.tensor(3.0)))
    # gradients stay finite through the masked entries
    x = logits.clone().requires_grad_(True)
    entropy(masked_log_softmax(x, mask)).sum().backward()
    assert torch.isfinite(x.grad).all() and (x.grad[mask == 0] == 0).all()
    # sampling (mixed with uniform exploration) never draws a masked action, whatever the draw
    p = explore(probs.double().numpy(), mask.numpy(), 0.3)
    assert (p[mask.numpy() == 0] == 0).all()
    draws = np.concatenate([np.linspace(0, 1, 1001, endpoint=False), [np.nextafter(1.0, 0)]])
    actions = sample(np.broadcast_to(p, (len(draws), 2, 4)), np.stack([draws, draws], -1))
    assert mask.numpy()[[0, 1], actions].all()
    # through the model: policy and predict, greedy and sampled
    model = VMIX(lambda: CoordinationGame(), n_envs=1, seed=0)
    obs = {"obs": np.eye(2, dtype=np.float32)[[0, 0]][None].repeat(64, 0), "state": np.zeros((64, 3), np.float32),
           "action_mask": np.tile(np.array([[0, 1, 1], [1, 0, 0]], np.int8), (64, 1, 1))}  # fmt: skip
    hidden, last = model.agent.init_hidden(64, 2), torch.full((64, 2), -1)
    probs, _ = model._policy(torch.as_tensor(obs["obs"]), torch.as_tensor(obs["action_mask"]), hidden, last)
    assert (probs[torch.as_tensor(obs["action_mask"]) == 0] == 0).all()
    for deterministic in (True, False):
        actions, _ = model.predict(obs, deterministic=deterministic)
        assert (actions[:, 0] != 0).all() and (actions[:, 1] == 0).all()


def _episode(rewards, terminated_at_end, n=2, a=3):
    length = len(rewards)
    term = np.zeros(length, bool)
    term[-1] = terminated_at_end
    return Episode(
        obs=np.zeros((length + 1, n, 2), np.float32), state=np.zeros((length + 1, 3), np.float32),
        action_mask=np.ones((length + 1, n, a), np.int8), actions=np.zeros((length, n), np.int64),
        rewards=np.asarray(rewards, np.float32), terminated=term,
    )  # fmt: skip


@pytest.mark.parametrize("terminated", [True, False])
def test_vmix_returns_and_loss_match_the_formula(terminated):
    """G^lambda_0 = (1 - l) G^(1) + (1 - l) l G^(2) + l^2 G^(3), the n-step returns G^(k) (Sutton and Barto 12.1)."""
    gamma, lam, vf_coef, ent_coef = 0.9, 0.8, 0.1, 0.01
    r, v = [1.0, 0.0, 2.0], [0.5, 1.0, -1.0, 7.0]  # V_tot of the 4 observations; V(s_3) counts only if truncated
    boot = 0.0 if terminated else v[3]
    g3 = [r[0] + gamma * r[1] + gamma**2 * r[2] + gamma**3 * boot, r[1] + gamma * r[2] + gamma**2 * boot,
          r[2] + gamma * boot]  # fmt: skip
    g1 = [r[t] + gamma * v[t + 1] for t in range(2)]
    g2 = [r[0] + gamma * r[1] + gamma**2 * v[2]]
    expected = [
        (1 - lam) * g1[0] + (1 - lam) * lam * g2[0] + lam**2 * g3[0],
        (1 - lam) * g1[1] + lam * g3[1],
        g3[2],
    ]
    batch = stack_episodes([_episode(r, terminated)])
    v_tot = torch.tensor(v).reshape(1, 4, 1)
    log_probs = torch.full((1, 4, 2, 3), float(np.log(1 / 3)))
    loss, stats = vmix_loss(log_probs, v_tot, batch, gamma, lam, vf_coef, ent_coef)
    adv = np.array(expected) - np.array(v[:3])
    np.testing.assert_allclose(stats["target_mean"], np.mean(expected), rtol=1e-6)
    np.testing.assert_allclose(stats["advantage_mean"], adv.mean(), rtol=1e-5)
    np.testing.assert_allclose(stats["value_loss"], np.mean(adv**2), rtol=1e-5)
    np.testing.assert_allclose(stats["pg_loss"], -np.log(1 / 3) * adv.mean(), rtol=1e-5)
    np.testing.assert_allclose(stats["entropy"], np.log(3), rtol=1e-6)
    np.testing.assert_allclose(
        loss.item(), -np.log(1 / 3) * adv.mean() + vf_coef * np.mean(adv**2) - ent_coef * np.log(3), rtol=1e-5
    )


def test_riit_critic_and_actor_losses():
    gamma = 0.9
    batch = stack_episodes([_episode([1.0, 0.0, 2.0], False)])
    q_next = torch.tensor([0.5, 1.0, -1.0, 7.0]).reshape(1, 4, 1)
    q_taken = torch.tensor([0.0, 1.0, 2.0]).reshape(1, 3, 1)
    loss, stats = riit_critic_loss(q_taken, q_next, batch, gamma, 0.0)  # off-policy batches: one-step targets
    targets = np.array([1.0 + gamma * 1.0, 0.0 + gamma * -1.0, 2.0 + gamma * 7.0])
    np.testing.assert_allclose(stats["target_mean"], targets.mean(), rtol=1e-6)
    np.testing.assert_allclose(loss.item(), 0.5 * np.mean((np.array([0.0, 1.0, 2.0]) - targets) ** 2), rtol=1e-6)
    # the actor's loss: -mean Q_tot(s, pi) - c H / stopgrad(H), whose bonus gradient is c grad(H) / H
    logits = torch.randn(1, 3, 2, 3, requires_grad=True)
    log_probs = masked_log_softmax(logits, torch.ones(1, 3, 2, 3))
    critic = AgentCritic(obs_dim=2, n_agents=2, n_actions=3, hidden_dim=8, agent_id=True)
    q_pi = critic(batch.obs[:, :-1], log_probs.exp()).sum(-1, keepdim=True)  # a VDN mix, for the check
    loss, stats = riit_actor_loss(q_pi, log_probs, batch.mask, 0.03)
    h = entropy(log_probs).mean(-1).mean()
    torch.testing.assert_close(loss, -q_pi.mean() - 0.03)
    np.testing.assert_allclose(stats["entropy"], h.item(), rtol=1e-6)
    (g_loss,) = torch.autograd.grad(loss, logits, retain_graph=True)
    (g_q,) = torch.autograd.grad(-q_pi.mean(), logits, retain_graph=True)
    (g_h,) = torch.autograd.grad(h, logits)
    torch.testing.assert_close(g_loss, g_q - 0.03 * g_h / h.detach())
