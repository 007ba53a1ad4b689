"""``CAID``: context-aware identity generation on value decomposition (Xu et al., ICML 2025)."""

from __future__ import annotations

from typing import Any, ClassVar

import torch
from torch import nn

from caid_algo.caid.encoder import ContextualStateEncoder
from caid_algo.caid.identity import AgentIdentityDecoder
from caid_algo.caid.learner import IDENTITY_MODES, TARGET_IDENTITY_MODES, caid_regulate
from caid_algo.caid.regulator import ActionRegulator
from caid_algo.common.buffer import EpisodeBatch
from caid_algo.common.checks import check_bool, check_choice
from caid_algo.common.defaults import TABLE2
from caid_algo.common.off_policy import ValueDecomposition
from caid_algo.common.runner import EnvLike
from caid_algo.mixers import QMixer, QPLEXMixer, VDNMixer


class CAID(ValueDecomposition):
    """CAID (Xu et al., "Reidentify: Context-Aware Identity Generation for Contextual Multi-Agent
    Reinforcement Learning", ICML 2025, openreview.net/forum?id=vUDWRMB3tX), on QMIX by default.

    A contextual state encoder (Eq. 2) gives ``c_hat``; a causal identity decoder (Eqs. 3-5, 8)
    gives each agent a unique identity; an action regulator (Eq. 6) rescales each agent's
    Q-values by its identity; the mixer sees ``s_hat = (s, c_hat)``; all is trained on the TD
    loss (Eq. 7). Execution uses the raw agent Q-values only (the regulator keeps each argmax).
    Training defaults are Table 2 (:data:`caid_algo.common.defaults.TABLE2`); CAID's own
    widths (``caid_d_model``, ``caid_n_heads``, ``caid_n_layers`` in ``policy_kwargs``) are ours.

    :param env: see :class:`~caid_algo.common.off_policy.ValueDecomposition`.
    :param mixer: ``"qmix"``, ``"vdn"`` or ``"qplex"``.
    :param identities: ``"sampled"`` (the paper), ``"greedy"`` (w/o ST: argmax identities),
        ``"index"`` (fixed by agent index), ``"random"`` (a random permutation per episode) or
        ``"none"`` (w/o AI: no identities, no regulator).
    :param contextual_state: feed ``s_hat = (s, c_hat)`` to the mixer; False is w/o CS (the mixer sees ``s``).
    :param regulator_init: how the action regulator's w and b start (the paper is silent):
        ``"unit"`` (``|w| = 1, b = 0`` for every identity: CAID starts as its mixer alone) or
        ``"default"`` (PyTorch's init). See ``docs/algorithm.md``, "The pilot".
    :param target_identities: the identities of the target pass (the paper is silent):
        ``"sampled"`` (drawn anew, as the online pass) or ``"greedy"`` (the most likely ones, which
        keeps the sampling noise out of the TD target). Only read with ``identities="sampled"``.
    :param obs_agent_id: append the one-hot agent index to the agent input (default True, as PyMARL2
        and the baselines, so that CAID's non-CAID settings equal QMIX's).
    :param kwargs: the hyperparameters of :class:`~caid_algo.common.off_policy.ValueDecomposition`.
    """

    mixer_aliases: ClassVar[dict[str, type[nn.Module]]] = {"qmix": QMixer, "vdn": VDNMixer, "qplex": QPLEXMixer}
    default_obs_agent_id: ClassVar[bool] = True

    def __init__(
        self,
        env: EnvLike | None,
        mixer: str = "qmix",
        identities: str = "sampled",
        contextual_state: bool = True,
        regulator_init: str = "unit",
        target_identities: str = "sampled",
        **kwargs: Any,
    ) -> None:
        # every argument checked before anything is built, as the base's (and so what a model file holds)
        mixer = check_choice("mixer", mixer, self.mixer_aliases)
        identities = check_choice("identities", identities, IDENTITY_MODES)
        contextual_state = check_bool("contextual_state", contextual_state)
        regulator_init = check_choice("regulator_init", regulator_init, ActionRegulator.INITS)
        target_identities = check_choice("target_identities", target_identities, TARGET_IDENTITY_MODES)
        self.regulator_init, self.target_identities = regulator_init, target_identities
        self.mixer_name, self.identities, self.contextual_state = mixer, identities, contextual_state
        self.mixer_class = self.mixer_aliases[mixer]
        super().__init__(env, **kwargs)

    def _extra_hparams(self) -> dict[str, Any]:
        return {"mixer": self.mixer_name, "identities": self.identities, "contextual_state": self.contextual_state,
                "regulator_init": self.regulator_init, "target_identities": self.target_identities}  # fmt: skip

    def _sizes(self) -> tuple[int, int, int]:
        pk = self.policy_kwargs
        return (pk.get("caid_d_model", TABLE2.caid_d_model), pk.get("caid_n_heads", TABLE2.caid_n_heads),
                pk.get("caid_n_layers", TABLE2.caid_n_layers))  # fmt: skip

    def _policy_kwargs_read(self) -> set[str]:
        caid = {"caid_d_model", "caid_n_heads", "caid_n_layers"} if self._has_encoder() else set()
        return super()._policy_kwargs_read() | caid

    def _configuration(self) -> str:
        return (f"CAID(mixer={self.mixer_name!r}, identities={self.identities!r}, "
                f"contextual_state={self.contextual_state})")  # fmt: skip

    def _has_encoder(self) -> bool:
        """The encoder (and with it every CAID width) exists for c_hat in the mixer or for the decoder's identities."""
        return self.contextual_state or self.identities in ("sampled", "greedy")

    def _mixer_state_dim(self) -> int:
        return self.dims.state_dim + (self._sizes()[0] if self.contextual_state else 0)

    def _build_extra_modules(self) -> dict[str, nn.Module]:
        d = self.dims
        d_model, heads, layers = self._sizes()
        modules: dict[str, nn.Module] = {}
        if self._has_encoder():
            modules["encoder"] = ContextualStateEncoder(d.state_dim, d.obs_dim, d_model, heads, layers)
        if self.identities in ("sampled", "greedy"):
            modules["decoder"] = AgentIdentityDecoder(d.n_agents, d_model, heads, layers)
        if self.identities != "none":
            modules["regulator"] = ActionRegulator(d.n_agents, self.regulator_init)
        return modules

    def _regulate(
        self, qs: torch.Tensor, batch: EpisodeBatch, modules: nn.ModuleDict
    ) -> tuple[torch.Tensor, torch.Tensor]:
        # the online pass feeds Q_tot of the actions taken (steps t), the target pass the bootstrap (steps t + 1)
        target = modules is self.target
        steps = "next" if target else "current"
        identities = self.identities
        if target and identities == "sampled" and self.target_identities == "greedy":
            identities = "greedy"
        return caid_regulate(qs, batch, modules, identities, self.contextual_state, steps)
