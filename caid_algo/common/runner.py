"""Collection over a Gymnasium vector env of joint-agent views, honouring ``NEXT_STEP`` autoreset.

:func:`make_vector_env` turns what the user passes (a Gymnasium id, a PettingZoo ParallelEnv,
a factory of them, a joint-view ``gymnasium.Env`` or a vector env of joint views) into one
vector env; :class:`EpisodeRunner` cuts its stream of steps into whole :class:`Episode` s.
"""

from __future__ import annotations

import difflib
import re
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.vector import AutoresetMode, VectorEnv
from numpy.typing import NDArray
from pettingzoo import AECEnv, ParallelEnv

from caid_algo.common.buffer import Episode

EnvLike = str | ParallelEnv | gym.Env | VectorEnv | Callable[[], ParallelEnv]


@dataclass(frozen=True)
class JointDims:
    """The sizes that the networks are built from."""

    n_agents: int
    obs_dim: int
    state_dim: int
    n_actions: int


def make_vector_env(env: EnvLike, n_envs: int) -> VectorEnv:
    """Build the vector env of joint views that collection runs on.

    - a Gymnasium id: ``gymnasium.make_vec(id, n_envs)``, the family's native batched env
      when the id registers one (all ``cmarl_envs`` ids do), else ``AsyncVectorEnv``;
    - a ``VectorEnv``: used as it is (``n_envs`` is ignored);
    - a factory returning a ParallelEnv: ``SyncVectorEnv`` over ``n_envs`` ``JointAgentEnv`` copies;
    - a ParallelEnv or a joint-view ``gymnasium.Env``: one instance cannot be copied, so ``n_envs`` must be 1.

    :raises ValueError: on anything else, or spaces that value decomposition cannot use.
    """
    from cmarl_envs.wrappers import JointAgentEnv

    if n_envs < 1:
        raise ValueError(f"n_envs must be >= 1, got {n_envs}")
    if isinstance(env, AECEnv):
        raise ValueError(_AEC_HINT.format(type(env).__name__))
    if isinstance(env, str):
        try:
            spec = gym.spec(env)
        except gym.error.Error as e:
            hint = _suggest_id(env)
            if hint is None:
                raise
            raise ValueError(f"{env!r} is not a Gymnasium id: did you mean {hint!r}? ({e})") from e
        if spec.vector_entry_point is not None:
            venv: VectorEnv = gym.make_vec(env, num_envs=n_envs, vectorization_mode="vector_entry_point")
        else:
            venv = gym.vector.AsyncVectorEnv([lambda: gym.make(env) for _ in range(n_envs)])
    elif isinstance(env, VectorEnv):
        venv = env
    elif isinstance(env, ParallelEnv | gym.Env):
        if n_envs != 1:
            raise ValueError(
                f"one {type(env).__name__} instance cannot run {n_envs} episodes in parallel: pass n_envs=1, "
                "a Gymnasium id, a factory (a callable returning a fresh ParallelEnv) or a vector env"
            )
        single = JointAgentEnv(env) if isinstance(env, ParallelEnv) else env
        venv = gym.vector.SyncVectorEnv([lambda: single])
    elif callable(env):
        venv = gym.vector.SyncVectorEnv([lambda: JointAgentEnv(_parallel(env())) for _ in range(n_envs)])
    else:
        raise ValueError(f"env must be a Gymnasium id, a ParallelEnv, a factory or a vector env, got {type(env)}")
    check_joint_spaces(venv)
    return venv


_AEC_HINT = (
    "got a PettingZoo AEC env ({}): caid_algo's algorithms step every agent at once, so they take a ParallelEnv; "
    "wrap it with pettingzoo.utils.conversions.aec_to_parallel(env), or build the task's parallel_env()"
)


def _parallel(env: Any) -> Any:
    """``env`` unless it is an AEC env, which gets the hint to convert it."""
    if isinstance(env, AECEnv):
        raise ValueError(_AEC_HINT.format(type(env).__name__))
    return env


def _suggest_id(env: str) -> str | None:
    """The ``cmarl_envs`` Gymnasium id that an unknown id most likely means (``"balance"``), or ``None``."""
    import cmarl_envs

    def key(name: str) -> str:  # case, separators, the namespace and the version do not count
        name = name.lower().split(":")[-1].removeprefix("cmarl_envs/")
        return re.sub(r"[^a-z0-9]", "", re.sub(r"-v\d+$", "", name))

    ids = {key(name): cmarl_envs.gym_id(name) for name in cmarl_envs.list_envs()}
    close = difflib.get_close_matches(key(env), list(ids), n=1, cutoff=0.8)
    return ids[close[0]] if close else None


def check_joint_spaces(venv: VectorEnv) -> JointDims:
    """:return: the sizes of a vector env of joint views. :raises ValueError: where it is not one."""
    obs_space, act_space = venv.single_observation_space, venv.single_action_space
    if isinstance(act_space, spaces.Box):
        raise ValueError(
            f"value decomposition needs discrete actions, got continuous {act_space}; create the task with "
            "its discrete actions (the default of every cmarl task)"
        )
    needed = {"obs", "state", "action_mask"}
    if not isinstance(obs_space, spaces.Dict) or not needed <= set(obs_space.spaces):
        keys = sorted(obs_space.spaces) if isinstance(obs_space, spaces.Dict) else obs_space
        raise ValueError(
            f"the joint observation must be Dict(obs, state, action_mask) (cmarl_envs.wrappers.JointAgentEnv), got "
            f"{keys}; an env without a global state needs state() and state_space, or JointAgentEnv's fallback"
        )
    if not isinstance(act_space, spaces.MultiDiscrete) or len(set(act_space.nvec.tolist())) != 1:
        raise ValueError(f"the joint action space must be MultiDiscrete([A] * n), got {act_space}")
    n, obs_dim = obs_space["obs"].shape
    a = int(act_space.nvec[0])
    if obs_space["action_mask"].shape != (n, a) or len(act_space.nvec) != n:
        raise ValueError(
            f"mismatched spaces: obs has {n} agents, action_mask {obs_space['action_mask'].shape}, actions {act_space}"
        )
    mode = venv.metadata.get("autoreset_mode", AutoresetMode.NEXT_STEP)
    if mode != AutoresetMode.NEXT_STEP:
        raise ValueError(f"the vector env must use autoreset_mode NEXT_STEP, got {mode}")
    return JointDims(int(n), int(obs_dim), int(obs_space["state"].shape[0]), a)


class EpisodeRunner:
    """Cuts a ``NEXT_STEP`` vector env's steps into whole episodes.

    Under ``NEXT_STEP`` the step that ends an episode returns its true final observation; the
    next step resets that env, ignores its action and returns the first observation of a new
    episode. ``episode_start[b]`` is True when the current observation of env ``b`` begins an
    episode (the agents' recurrent state must be reset).

    :param venv: the vector env.
    """

    def __init__(self, venv: VectorEnv) -> None:
        self.venv = venv
        self.num_envs = venv.num_envs
        self.obs: dict[str, NDArray[Any]] = {}
        self.episode_start = np.ones(self.num_envs, bool)
        self._resetting = np.zeros(self.num_envs, bool)
        self._tracks: list[dict[str, list[Any]]] = []

    def reset(self, seed: int | None = None) -> dict[str, NDArray[Any]]:
        """Reset every env and start an episode in each."""
        self.obs, _ = self.venv.reset(seed=seed)
        self._tracks = [self._new_track(b) for b in range(self.num_envs)]
        self.episode_start[:] = True
        self._resetting[:] = False
        return self.obs

    def _new_track(self, b: int) -> dict[str, list[Any]]:
        o = self.obs
        return {"obs": [o["obs"][b]], "state": [o["state"][b]], "mask": [o["action_mask"][b]], "act": [], "rew": [],
                "term": []}  # fmt: skip

    def step(self, actions: NDArray[np.int64]) -> tuple[list[Episode], list[dict[str, Any]]]:
        """Step every env.

        :param actions: ``[num_envs, n]``.
        :return: the episodes that ended at this step, and their ``info["cmarl_episode"]`` entries.
        """
        obs, reward, terminated, truncated, info = self.venv.step(actions)
        self.obs = obs
        done: list[Episode] = []
        stats: list[dict[str, Any]] = []
        ep_info, ep_mask = info.get("cmarl_episode"), info.get("_cmarl_episode")  # our key, not Gymnasium's "episode"
        for b in range(self.num_envs):
            if self._resetting[b]:  # this step reset env b: its observation starts an episode
                self._tracks[b] = self._new_track(b)
                continue
            tr = self._tracks[b]
            tr["act"].append(np.asarray(actions[b], np.int64))
            tr["rew"].append(float(reward[b]))
            tr["term"].append(bool(terminated[b]))
            tr["obs"].append(obs["obs"][b])
            tr["state"].append(obs["state"][b])
            tr["mask"].append(obs["action_mask"][b])
            if terminated[b] or truncated[b]:
                done.append(self._finish(tr))
                has = ep_info is not None and (ep_mask is None or ep_mask[b])
                stats.append({k: v[b] for k, v in ep_info.items() if not k.startswith("_")} if has else {})
        self.episode_start = self._resetting.copy()  # envs reset by this step now show a first observation
        self._resetting = np.asarray(terminated | truncated, bool)
        return done, stats

    @staticmethod
    def _finish(tr: dict[str, list[Any]]) -> Episode:
        return Episode(
            obs=np.stack(tr["obs"]).astype(np.float32),
            state=np.stack(tr["state"]).astype(np.float32),
            action_mask=np.stack(tr["mask"]).astype(np.int8),
            actions=np.stack(tr["act"]),
            rewards=np.asarray(tr["rew"], np.float32),
            terminated=np.asarray(tr["term"], bool),
        )
