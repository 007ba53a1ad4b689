"""Views that turn unmasked random actions into legal ones, for tools that sample without masks.

PettingZoo's ``parallel_seed_test``, Gymnasium's ``check_env``, SuperSuit + SB3 and other
tools explore with ``action_space(agent).sample()``, which knows nothing of action masks. On
the masked families (skirmish, traffic) the envs reject a masked action by default; these
views map each action onto a legal one under the mask the env published last:

* an allowed action is kept as it is;
* a masked action ``a`` becomes the allowed action ``allowed[a % len(allowed)]``, so uniform
  random actions stay spread over the legal ones and the map is deterministic.

:class:`MaskedSamplingParallelEnv` wraps a PettingZoo ``ParallelEnv`` (masks read from
``infos[agent]["action_mask"]`` or from PettingZoo's masked ``Dict`` observation);
:class:`MaskedSamplingJointEnv` wraps the joint Gymnasium view (masks read from
``obs["action_mask"]``). The env's own ``masked_actions="noop"`` policy does the same job
inside the env (replacing by the first legal action, counted in the infos); these views
leave the env's counts at zero. Learners that honour masks need neither.

Example::

    import cmarl_envs
    from cmarl_envs.wrappers import MaskedSamplingParallelEnv

    env = MaskedSamplingParallelEnv(cmarl_envs.make("protoss_5_vs_5"))
    obs, infos = env.reset(seed=0)
    obs, rewards, terms, truncs, infos = env.step({a: env.action_space(a).sample() for a in env.agents})
"""

from __future__ import annotations

from typing import Any

import gymnasium
import numpy as np
from numpy.typing import NDArray
from pettingzoo import ParallelEnv
from pettingzoo.utils.wrappers import BaseParallelWrapper


def legal_action(mask: NDArray[Any] | None, action: Any) -> Any:
    """``action`` where ``mask`` allows it (or there is no mask), else ``allowed[action % len(allowed)]``.

    :param mask: the agent's ``[A]`` action mask, or ``None``.
    :param action: an integer action.
    :return: a legal action (``action`` itself when legal).
    """
    if mask is None:
        return action
    a = int(action)
    if 0 <= a < len(mask) and mask[a]:
        return action
    allowed = np.flatnonzero(mask)
    if allowed.size == 0:
        return action  # nothing is legal: let the env say so
    return int(allowed[a % allowed.size])


def legal_joint_action(masks: NDArray[Any], actions: NDArray[Any]) -> NDArray[np.int64]:
    """:func:`legal_action` over ``[..., n]`` actions and their ``[..., n, A]`` masks."""
    actions = np.asarray(actions, np.int64)
    flat_m, flat_a = np.asarray(masks).reshape(-1, masks.shape[-1]), actions.reshape(-1)
    return np.array([legal_action(m, a) for m, a in zip(flat_m, flat_a)], np.int64).reshape(actions.shape)


def _published_masks(obs: dict[str, Any], infos: dict[str, dict[str, Any]]) -> dict[str, Any]:
    masks = {}
    for agent in set(obs) | set(infos):
        info, o = infos.get(agent, {}), obs.get(agent)
        if "action_mask" in info:
            masks[agent] = np.asarray(info["action_mask"])
        elif isinstance(o, dict) and "action_mask" in o:
            masks[agent] = np.asarray(o["action_mask"])
    return masks


class MaskedSamplingParallelEnv(BaseParallelWrapper):
    """A PettingZoo ``ParallelEnv`` whose masked actions are mapped onto legal ones (see the module).

    Discrete actions only; continuous actions pass through unchanged.

    :param env: the parallel env.
    """

    def __init__(self, env: ParallelEnv) -> None:
        super().__init__(env)
        self._masks: dict[str, Any] = {}

    def reset(
        self, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, Any], dict[str, dict[str, Any]]]:
        """Reset the env and remember the masks it publishes."""
        obs, infos = self.env.reset(seed=seed, options=options)
        self._masks = _published_masks(obs, infos)
        return obs, infos

    def step(self, actions: dict[str, Any]) -> tuple[Any, Any, Any, Any, Any]:
        """Step with every masked action replaced by a legal one."""
        legal = {a: legal_action(self._masks.get(a), v) for a, v in actions.items()}
        out = self.env.step(legal)
        self._masks = _published_masks(out[0], out[4])
        return out


class MaskedSamplingJointEnv(gymnasium.Wrapper, gymnasium.utils.RecordConstructorArgs):
    """The joint Gymnasium view with each joint action made legal under the last ``obs["action_mask"]``.

    :param env: a joint-view env (:class:`~cmarl_envs.wrappers.JointAgentEnv` or ``gymnasium.make``
        of a cmarl id); an env without ``action_mask`` in its observations passes actions through.
    """

    def __init__(self, env: gymnasium.Env) -> None:
        gymnasium.utils.RecordConstructorArgs.__init__(self)
        gymnasium.Wrapper.__init__(self, env)
        self._mask: NDArray[Any] | None = None

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[Any, dict[str, Any]]:
        """Reset the env and remember its masks."""
        obs, info = self.env.reset(seed=seed, options=options)
        self._mask = obs.get("action_mask") if isinstance(obs, dict) else None
        return obs, info

    def step(self, action: Any) -> tuple[Any, Any, bool, bool, dict[str, Any]]:
        """Step with every masked agent action replaced by a legal one."""
        if self._mask is not None:
            action = legal_joint_action(self._mask, np.asarray(action))
        out = self.env.step(action)
        self._mask = out[0].get("action_mask") if isinstance(out[0], dict) else None
        return out
