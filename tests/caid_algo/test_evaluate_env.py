"""evaluate() leaves an env the caller passed open, so one evaluation env serves many calls."""

import gymnasium as gym

import cmarl_envs  # noqa: F401  (registers the ids)
from caid_algo import QMIX


def test_an_evaluation_env_passed_in_serves_repeated_calls():
    model = QMIX("cmarl_envs/Balance-v0", n_envs=2, seed=0)
    eval_env = gym.make_vec("cmarl_envs/Balance-v0", num_envs=2)
    first = model.evaluate(2, env=eval_env, seed=5)
    second = model.evaluate(2, env=eval_env, seed=5)  # raised "this vector env is closed" when evaluate closed it
    assert first == second
    eval_env.close()
