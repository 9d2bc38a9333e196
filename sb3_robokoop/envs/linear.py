"""A point mass with exactly linear dynamics, seen through a small rendered image.

The quick learning check for a Koopman/LQR agent: the true dynamics are a discrete
double integrator ``s_{t+1} = A s_t + B u_t`` with ``s = (x, y, vx, vy)``, so a latent
linear model and an LQR controller are exactly right, and the optimal controller on the
true state (``optimal_action``, from SciPy's discrete algebraic Riccati solution) is the
reference a pixel agent is measured against.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
import scipy.linalg
from gymnasium import spaces

from sb3_robokoop.validation import check_int


class LinearPointMass(gym.Env):
    """Drive a damped 2-D point mass to a goal position (the origin by default) from pixels.

    Reward per step: ``exp(-(e^T Q e + u^T R u))`` in (0, 1] with ``e = s - (g_x, g_y, 0, 0)``,
    the exponential of the negative LQR stage cost, so the return is positive
    (0..``max_steps``) and the LQR controller that minimises the quadratic cost is the
    natural optimum. The dynamics have no drift in position, so every goal at rest is an
    equilibrium under ``u = 0`` and the same gain ``K`` tracks any goal: ``u = -K e``.

    :param image_size: side of the square ``uint8`` frame ``(size, size, 3)``.
    :param max_steps: episode length (ends by truncation).
    :param dt: integration step.
    :param damping: velocity damping per step, in [0, 1).
    :param observation: ``"pixels"`` or ``"state"`` (the true state, for MlpPolicy checks).
    :param goal: ``(x, y)`` of the goal, inside the rendered square [-1.5, 1.5]^2.
    :param show_goal: draw the goal's marker in the frames. ``False`` leaves the mass alone in
        them, so the goal reaches a pixel agent only through ``goal_image()`` (the re-targeting
        experiment, where the frames must not depend on the goal).

    :param render_mode: ``"rgb_array"`` (the frames the pixel observation shows) or None.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 20}

    def __init__(
        self,
        image_size: int = 32,
        max_steps: int = 50,
        dt: float = 0.2,
        damping: float = 0.1,
        observation: str = "pixels",
        render_mode: str | None = "rgb_array",
        goal: tuple[float, float] = (0.0, 0.0),
        show_goal: bool = True,
    ) -> None:
        image_size, max_steps = check_int("image_size", image_size, minimum=8), check_int("max_steps", max_steps)
        if not 0.0 < dt <= 1.0:
            raise ValueError(f"dt must be in (0, 1], got {dt!r}")
        if not 0.0 <= damping < 1.0:
            raise ValueError(f"damping must be in [0, 1), got {damping!r}")
        if observation not in ("pixels", "state"):
            raise ValueError(f"observation must be 'pixels' or 'state', got {observation!r}")
        goal = np.asarray(goal, dtype=np.float64)
        if goal.shape != (2,) or not np.all(np.abs(goal) <= 1.5):
            raise ValueError(f"goal must be an (x, y) pair inside the rendered square [-1.5, 1.5]^2, got {goal.tolist()!r}")
        self.goal = goal
        self.goal_state = np.concatenate([goal, np.zeros(2)])
        self.show_goal = bool(show_goal)
        self.image_size, self.max_steps, self.observation = image_size, max_steps, observation
        self.render_mode = render_mode
        eye = np.eye(2)
        self.A = np.block([[eye, dt * eye], [np.zeros((2, 2)), (1.0 - damping) * eye]])
        self.B = np.vstack([0.5 * dt**2 * eye, dt * eye])
        self.Q = np.diag([1.0, 1.0, 0.1, 0.1])
        self.R = 0.1 * np.eye(2)
        P = scipy.linalg.solve_discrete_are(self.A, self.B, self.Q, self.R)
        self.K = np.linalg.solve(self.R + self.B.T @ P @ self.B, self.B.T @ P @ self.A)
        self.action_space = spaces.Box(-1.0, 1.0, (2,), dtype=np.float32)
        if observation == "pixels":
            self.observation_space = spaces.Box(0, 255, (self.image_size, self.image_size, 3), dtype=np.uint8)
        else:
            self.observation_space = spaces.Box(-np.inf, np.inf, (4,), dtype=np.float32)
        grid = (np.arange(self.image_size) + 0.5) / self.image_size * 3.0 - 1.5  # the image spans [-1.5, 1.5]
        self._gx, self._gy = np.meshgrid(grid, grid[::-1])
        self.state = np.zeros(4)
        self._t = 0

    def optimal_action(self, state: np.ndarray | None = None) -> np.ndarray:
        """The infinite-horizon LQR control ``-K (s - s_goal)`` on the true state, clipped to the bounds.

        :param state: the true state (x, y, vx, vy) (default: the current one).
        """
        s = self.state if state is None else np.asarray(state, dtype=np.float64)
        return np.clip(-self.K @ (s - self.goal_state), -1.0, 1.0).astype(np.float32)

    def distance_to_goal(self) -> float:
        """Euclidean distance of the mass from the goal position."""
        return float(np.linalg.norm(self.state[:2] - self.goal))

    def _render_state(self, state: np.ndarray) -> np.ndarray:
        blob = np.exp(-((self._gx - state[0]) ** 2 + (self._gy - state[1]) ** 2) / (2 * 0.12**2))
        if self.show_goal:
            target = np.exp(-((self._gx - self.goal[0]) ** 2 + (self._gy - self.goal[1]) ** 2) / (2 * 0.06**2))
        else:
            target = np.zeros_like(blob)
        frame = np.stack([blob, 0.5 * target, 0.25 * target], axis=-1)
        return (np.clip(frame, 0.0, 1.0) * 255).astype(np.uint8)

    def _obs(self) -> np.ndarray:
        if self.observation == "state":
            return self.state.astype(np.float32)
        return self._render_state(self.state)

    def goal_image(self, goal: tuple[float, float] | None = None) -> np.ndarray:
        """A frame of the mass at rest on ``goal`` (default: this env's goal), rendered like an observation.

        The marker stays where this env draws it, so ``goal_image(g)`` is what this env's camera would
        show with the mass resting at ``g``.

        :param goal: the goal position (default: this env's goal).
        """
        position = self.goal if goal is None else np.asarray(goal, dtype=np.float64)
        return self._render_state(np.concatenate([position, np.zeros(2)]))

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        """Start an episode at a random position at rest, as Gymnasium's ``reset``.

        :param seed: seeds the start, as in Gymnasium.
        :param options: unused; accepted for Gymnasium's interface.
        """
        super().reset(seed=seed)
        self.state = np.concatenate([self.np_random.uniform(-1.0, 1.0, 2), np.zeros(2)])
        self._t = 0
        return self._obs(), {}

    def step(self, action: np.ndarray):
        """One step of the damped point mass under ``action``, as Gymnasium's ``step``; the reward is
        ``exp(-(e^T Q e + u^T R u))`` of the state's error ``e`` from the goal state.

        :param action: the force (2,) in [-1, 1].
        """
        u = np.clip(np.asarray(action, dtype=np.float64), -1.0, 1.0)
        error = self.state - self.goal_state
        cost = float(error @ self.Q @ error + u @ self.R @ u)
        self.state = self.A @ self.state + self.B @ u
        self._t += 1
        info = {"position": self.state[:2].copy(), "distance_to_goal": self.distance_to_goal()}
        return self._obs(), float(np.exp(-cost)), False, self._t >= self.max_steps, info

    def render(self) -> np.ndarray | None:
        """The current frame (H, W, 3) uint8."""
        return None if self.render_mode is None else self._render_state(self.state)

    def get_state(self) -> dict[str, Any]:
        """State, step counter and random generator: all the rest of an episode depends on (for exact resume)."""
        return {"state": self.state.copy(), "t": self._t, "np_random": self.np_random}

    def set_state(self, state: dict[str, Any]) -> None:
        """Restore a :meth:`get_state` snapshot.

        :param state: the snapshot.
        """
        self.state, self._t, self.np_random = state["state"].copy(), state["t"], state["np_random"]
