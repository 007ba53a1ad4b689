"""The hyperparameter defaults, in one place: the CAID paper's Table 2 (equal to PyMARL2's QMIX).

Every constructor in :mod:`caid_algo` reads its defaults from :data:`TABLE2`
(``learning_rate: float = TABLE2.learning_rate``), so a change here changes them all.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Table2:
    """Table 2 of the CAID paper (Appendix A.2) plus the PyMARL2 settings it inherits.

    :param learning_rate: Adam step size (Table 2).
    :param target_update_interval: episodes between hard target copies (Table 2).
    :param max_grad_norm: global gradient-norm clip (Table 2).
    :param batch_size: episodes per gradient step (Table 2).
    :param buffer_size: capacity of the replay buffer, in episodes (Table 2).
    :param n_envs: episodes collected in parallel (Table 2, "batch size for parallel execution").
    :param gamma: discount factor (Table 2).
    :param td_lambda: lambda of the TD(lambda) target (PyMARL2 ``td_lambda``).
    :param exploration_initial_eps: epsilon at step 0 (Appendix A.2).
    :param exploration_final_eps: epsilon after the anneal (Appendix A.2).
    :param exploration_steps: env steps of the linear epsilon anneal (Appendix A.2).
    :param rnn_hidden_dim: GRU width of the agent network (PyMARL2).
    :param mixing_embed_dim: QMIX mixing width (PyMARL2).
    :param hypernet_embed: QMIX hypernetwork width (PyMARL2).
    :param caid_d_model: width of CAID's encoder and decoder (our choice; the paper gives none).
    :param caid_n_heads: attention heads of CAID's Transformers (our choice).
    :param caid_n_layers: layers of CAID's encoder and of its decoder (our choice).
    """

    learning_rate: float = 1e-3
    target_update_interval: int = 200
    max_grad_norm: float = 10.0
    batch_size: int = 128
    buffer_size: int = 5000
    n_envs: int = 8
    gamma: float = 0.99
    td_lambda: float = 0.6
    exploration_initial_eps: float = 1.0
    exploration_final_eps: float = 0.05
    exploration_steps: int = 50_000
    rnn_hidden_dim: int = 64
    mixing_embed_dim: int = 32
    hypernet_embed: int = 64
    caid_d_model: int = 32
    caid_n_heads: int = 4
    caid_n_layers: int = 1


TABLE2 = Table2()

#: the ``policy_kwargs`` keys (network sizes) and what reads each: the shared agent, the mixers, CAID.
POLICY_KWARGS: dict[str, str] = {
    "rnn_hidden_dim": "the agent's GRU width",
    "mixing_embed_dim": "the QMIX mixing width",
    "hypernet_embed": "the QMIX/QPLEX hypernetwork width",
    "caid_d_model": "CAID's encoder/decoder width",
    "caid_n_heads": "CAID's attention heads (must divide caid_d_model)",
    "caid_n_layers": "CAID's encoder and decoder layers",
}
