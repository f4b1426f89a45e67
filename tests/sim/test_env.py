import gymnasium as gym
import numpy as np
from gymnasium.utils.env_checker import check_env

import visnav  # noqa: F401  (registers the environment)


def test_check_env_passes(gl_backend):
    env = gym.make("visnav/NavWorld-v0")
    check_env(env.unwrapped, skip_render_check=False)
    env.close()


def test_same_seed_same_episode(gl_backend):
    env = gym.make("visnav/NavWorld-v0", layout="corridor", world_seed=1)
    actions = [np.array([0.2, 0.3], np.float32), np.array([0.3, -0.5], np.float32), np.array([0.0, 1.0], np.float32)]
    runs = []
    for _ in range(2):
        obs, info = env.reset(seed=42)
        trace = [obs]
        rewards = []
        for a in actions:
            obs, r, term, trunc, info = env.step(a)
            trace.append(obs)
            rewards.append(r)
        runs.append((trace, rewards, info["odom_pose"]))
    for a, b in zip(runs[0][0], runs[1][0]):
        assert np.array_equal(a, b)
    assert runs[0][1] == runs[1][1]
    assert np.array_equal(runs[0][2], runs[1][2])
    obs_other, _ = env.reset(seed=43)
    assert not np.array_equal(obs_other, runs[0][0][0])
    env.close()


def test_bad_settings_and_steps_after_the_end_are_refused(gl_backend):

    import pytest

    from visnav.errors import InvalidInputError
    from visnav.sim.env import NavWorldEnv

    with pytest.raises(InvalidInputError, match="goal_radius_m > 0"):
        NavWorldEnv(layout="corridor", goal_radius_m=-1.0)
    env = NavWorldEnv(layout="corridor", world_seed=1, max_episode_steps=2)
    with pytest.raises(RuntimeError, match="reset"):
        env.step(np.zeros(2, np.float32))
    for seed in range(5):  # no start inside its goal
        _, info = env.reset(seed=seed)
        assert info["oracle"]["distance_m"] >= env.min_goal_distance_m - 1e-9 > env.goal_radius_m
    *_, term, trunc, _ = env.step(np.zeros(2, np.float32))
    assert not term and not trunc
    *_, term, trunc, _ = env.step(np.zeros(2, np.float32))
    assert trunc and not term
    with pytest.raises(RuntimeError, match="truncated"):
        env.step(np.zeros(2, np.float32))
    env.reset(seed=9)
    env.close()
    with pytest.raises(RuntimeError, match="closed"):
        env.step(np.zeros(2, np.float32))
