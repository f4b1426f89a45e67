"""``visnav/NavWorld-v0``: the simulated robot as a Gymnasium environment.

Observation: the head camera's RGB image, ``uint8 (H, W, 3)``.
Action: ``(v, omega)`` in m/s and rad/s, held for ``control_period_s``.
Task: reach a goal position drawn at reset; reward is the decrease of the
straight-line distance to the goal (metres) minus ``bump_penalty`` on every
bumper contact; the episode terminates within ``goal_radius_m`` of the goal
(drawn at least ``min_goal_distance_m`` from the start) and is truncated
after ``max_episode_steps`` (500). ``step`` after the episode ended, or after
``close()``, raises RuntimeError.
``info`` carries the odometry, sonar and bumper (what the robot senses) and,
under ``"oracle"``, the ground truth an evaluator needs.

The same ``reset(seed=...)`` gives the same start, goal, sensor noise and so
the same episode for the same actions.
"""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from visnav.errors import InvalidInputError
from visnav.sim.config import RobotConfig, WorldOptions
from visnav.sim.oracle import Oracle
from visnav.sim.robot import SimRobot
from visnav.sim.world import SimWorld

__all__ = ["NavWorldEnv"]


class NavWorldEnv(gym.Env):
    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}

    def __init__(
        self,
        layout: str = "lab-open",
        world_seed: int = 0,
        options: WorldOptions | None = None,
        robot_config: RobotConfig | None = None,
        control_period_s: float = 0.1,
        goal_radius_m: float = 0.3,
        bump_penalty: float = 0.5,
        render_mode: str | None = None,
        max_episode_steps: int = 500,
        min_goal_distance_m: float = 1.0,
    ):
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise InvalidInputError(f"render_mode must be one of {self.metadata['render_modes']}, got {render_mode!r}")
        if not (goal_radius_m > 0 and control_period_s > 0 and bump_penalty >= 0 and max_episode_steps >= 1
                and min_goal_distance_m > goal_radius_m):
            raise InvalidInputError(
                f"need goal_radius_m > 0, control_period_s > 0, bump_penalty >= 0, max_episode_steps >= 1 and "
                f"min_goal_distance_m > goal_radius_m; got {goal_radius_m}, {control_period_s}, {bump_penalty}, "
                f"{max_episode_steps}, {min_goal_distance_m}")
        self.render_mode = render_mode
        self.world = SimWorld(layout, world_seed, options, robot_config=robot_config)
        self.oracle = Oracle(self.world)
        cfg = self.world.robot_config
        cam = cfg.camera
        self.observation_space = spaces.Box(0, 255, shape=(cam.height, cam.width, 3), dtype=np.uint8)
        self.action_space = spaces.Box(
            low=np.array([-cfg.v_max, -cfg.omega_max], dtype=np.float32),
            high=np.array([cfg.v_max, cfg.omega_max], dtype=np.float32),
            dtype=np.float32,
        )
        self.control_period_s = control_period_s
        self.goal_radius_m = goal_radius_m
        self.bump_penalty = bump_penalty
        self.max_episode_steps = max_episode_steps
        self.min_goal_distance_m = min_goal_distance_m
        self._steps = 0
        self._ended: str | None = None  # "terminated", "truncated" or "closed"
        self._accessible = self.oracle.accessible_grid(clearance_m=0.3)
        self.robot: SimRobot | None = None
        self._goal = np.zeros(2)
        self._last_obs: np.ndarray | None = None

    def _draw_free_pose(self, rng: np.random.Generator) -> tuple[float, float, float]:
        X, Y = self.world.spec.cell_centers()
        k = int(rng.choice(np.flatnonzero(self._accessible)))
        return float(X.flat[k]), float(Y.flat[k]), float(rng.uniform(-math.pi, math.pi))

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        if self._ended == "closed":
            raise RuntimeError("the environment is closed; make a new one")
        start = self._draw_free_pose(self.np_random)
        for _ in range(1000):  # a goal the robot does not start inside
            goal = self._draw_free_pose(self.np_random)
            if math.dist(goal[:2], start[:2]) >= self.min_goal_distance_m:
                break
        else:
            raise InvalidInputError(f"no free goal {self.min_goal_distance_m} m from the start in this world")
        self.world.reset(start)
        self._steps, self._ended = 0, None
        self.robot = SimRobot(self.world, np.random.default_rng(self.np_random.integers(2**63)))
        self._goal = np.array(goal[:2])
        self._last_obs = self.robot.capture().image
        return self._last_obs, self._info(bumped=False)

    def _distance(self) -> float:
        return float(np.linalg.norm(self.oracle.robot_pose()[:2] - self._goal))

    def _info(self, bumped: bool) -> dict:
        assert self.robot is not None
        sonar = self.robot.sonar()
        return {
            "odom_pose": self.robot.odometry(),
            "sonar_m": sonar.range_m,
            "bumped": bumped,
            "oracle": {"robot_pose": self.oracle.robot_pose(), "goal_xy": self._goal.copy(), "distance_m": self._distance()},
        }

    def step(self, action):
        if self.robot is None:
            raise RuntimeError("call reset() before step()")
        if self._ended is not None:
            raise RuntimeError(f"the episode is {self._ended}; call reset() before step()"
                               if self._ended != "closed" else "the environment is closed; make a new one")
        a = np.asarray(action, dtype=float).reshape(2)
        before = self._distance()
        report = self.robot.drive(float(a[0]), float(a[1]), self.control_period_s, stop_on_bump=False)
        after = self._distance()
        reward = (before - after) - (self.bump_penalty if report.bumped else 0.0)
        terminated = after < self.goal_radius_m
        self._steps += 1
        truncated = not terminated and self._steps >= self.max_episode_steps
        self._ended = "terminated" if terminated else "truncated" if truncated else None
        self._last_obs = self.robot.capture().image
        return self._last_obs, float(reward), bool(terminated), bool(truncated), self._info(report.bumped)

    def render(self):
        if self.render_mode == "rgb_array":
            return self._last_obs
        return None

    def close(self):
        if self._ended != "closed":
            self.world.close()
        self._ended = "closed"
