"""dm-control suite tasks as Gymnasium environments, observed through pixels or states.

Built on shimmy's ``DmControlCompatibilityV0``: the physics, the task reward and the
1000-step time limit are dm-control's own; this wrapper replaces the state observation
by a rendered ``uint8`` frame ``(height, width, 3)`` (``observation="pixels"``) or by the
task's observation dict flattened into one float32 vector in dm-control's key order
(``observation="state"``, for ``MlpPolicy``), and repeats each action ``action_repeat``
times, summing the rewards (the benchmark convention of CURL and the paper). Frame
stacking is left to SB3's ``VecFrameStack`` (channel-last), so SB3 still sees an image space.
"""

from __future__ import annotations

import math
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from sb3_robokoop.validation import check_int

#: The paper's six tasks and the benchmark's action repeat for each.
PAPER_TASKS: dict[str, int] = {
    "cartpole-swingup": 8,
    "reacher-easy": 4,
    "reacher-hard": 4,
    "walker-walk": 2,
    "ball_in_cup-catch": 4,
    "cheetah-run": 4,
}


OBSERVATIONS = ("pixels", "state")


class DMCPixels(gym.Env):
    """A dm-control suite task observed through a camera (or, with ``observation="state"``, its state vector).

    :param domain: dm-control domain, e.g. ``"cartpole"``.
    :param task: task of that domain, e.g. ``"swingup"``.
    :param height: frame height in pixels (default 100; the policy crops to 84).
    :param width: frame width in pixels.
    :param camera_id: MuJoCo camera index (0 is the suite's default view).
    :param action_repeat: physics control steps per agent step; rewards are summed.
    :param fast_render: turn off shadows and multi-sample anti-aliasing. Several times
        faster on a CPU renderer, at a small change of the image; off by default so the
        frames are dm-control's standard quality.
    :param shadow_size: side in pixels of the shadow map MuJoCo renders every frame (None: the
        model's own, 2048 in the suite). The shadow pass at 2048 x 2048 is most of a small
        frame's cost on a CPU renderer (llvmpipe); 1024 renders faster and changes a few pixels on
        shadow edges (docs/performance.md).
    :param render_mode: only ``"rgb_array"`` (the observation itself) is supported.
    :param observation: ``"pixels"`` (``uint8`` frames) or ``"state"`` (the flattened
        observation dict; ``render()`` still draws the camera view for videos).

    ``episode_steps`` holds the agent steps per episode (dm-control's time limit over the control step and the
    action repeat: 125 on cartpole-swingup, 250 on reacher, cheetah and ball_in_cup, 500 on walker).
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 50}

    def __init__(
        self,
        domain: str = "cartpole",
        task: str = "swingup",
        height: int = 100,
        width: int = 100,
        camera_id: int = 0,
        action_repeat: int = 1,
        fast_render: bool = False,
        shadow_size: int | None = None,
        render_mode: str | None = "rgb_array",
        observation: str = "pixels",
    ) -> None:
        from dm_control import suite
        from shimmy.dm_control_compatibility import DmControlCompatibilityV0

        if (domain, task) not in suite.ALL_TASKS:
            known = sorted(f"{d}-{t}" for d, t in suite.ALL_TASKS)
            raise ValueError(f"unknown dm-control domain/task {domain!r}/{task!r}; allowed: {', '.join(known)}")
        self.height = check_int("height", height)
        self.width = check_int("width", width)
        self.action_repeat = check_int("action_repeat", action_repeat)
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode must be 'rgb_array' or None, got {render_mode!r}")
        if observation not in OBSERVATIONS:
            raise ValueError(f"observation must be one of {OBSERVATIONS}, got {observation!r}")
        self.render_mode = render_mode
        self.domain, self.task, self.observation = domain, task, observation

        dm_env = suite.load(domain, task)
        n_cameras = dm_env.physics.model.ncam
        if isinstance(camera_id, bool) or not isinstance(camera_id, (int, np.integer)) or not -1 <= camera_id < n_cameras:
            raise ValueError(f"camera_id must be an integer in [-1, {n_cameras - 1}] for {domain}-{task}, got {camera_id!r}")
        self.camera_id = int(camera_id)
        if fast_render:
            dm_env.physics.model.light_castshadow[:] = 0
            dm_env.physics.model.vis.quality.offsamples = 0
        if shadow_size is not None:  # read when the first frame creates the rendering context
            dm_env.physics.model.vis.quality.shadowsize = check_int("shadow_size", shadow_size)
        self._env = DmControlCompatibilityV0(dm_env)  # frames come from this wrapper's own camera (_draw)
        self.episode_steps = math.ceil(dm_env._step_limit / self.action_repeat) if math.isfinite(dm_env._step_limit) else None
        self.physics = dm_env.physics
        if observation == "pixels":
            self.observation_space = spaces.Box(0, 255, (self.height, self.width, 3), dtype=np.uint8)
        else:
            size = sum(int(np.prod(spec.shape)) for spec in dm_env.observation_spec().values())
            self.observation_space = spaces.Box(-np.inf, np.inf, (size,), dtype=np.float32)
        low, high = self._env.action_space.low, self._env.action_space.high
        self.action_space = spaces.Box(low.astype(np.float32), high.astype(np.float32), dtype=np.float32)
        self.metadata = {**self.metadata, "render_fps": round(1.0 / (dm_env.control_timestep() * self.action_repeat))}
        self._goal: np.ndarray | None = None
        self._last_frame: np.ndarray | None = None
        self._last_state: np.ndarray | None = None
        self._camera = None  # dm_control.mujoco.Camera, made with the first frame

    def _draw(self) -> np.ndarray:
        """The camera's view of the physics as it is now: a new ``(height, width, 3)`` uint8 array.

        One dm-control ``Camera`` draws every frame. ``physics.render`` builds a new one per call, and
        building its scene (``MjvScene``) is a sizeable part of a small frame's cost on a CPU renderer
        (docs/performance.md). The frames are the same pixel for pixel.
        """
        if self._camera is None:
            from dm_control.mujoco import Camera

            self._camera = Camera(self.physics, height=self.height, width=self.width, camera_id=self.camera_id)
        return np.array(self._camera.render(), dtype=np.uint8)  # a copy: the camera draws into one buffer

    def _render_frame(self) -> np.ndarray:
        self._last_frame = self._draw()
        return self._last_frame

    def _observe(self, state: dict[str, np.ndarray]) -> np.ndarray:
        """The frame, or the observation dict flattened in dm-control's key order (``flatten_observation``'s)."""
        if self.observation == "pixels":
            return self._render_frame()
        self._last_frame = None  # rendered on demand only
        self._last_state = np.concatenate([np.asarray(v, dtype=np.float32).ravel() for v in state.values()])
        return self._last_state.copy()

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        """Start an episode, as Gymnasium's ``reset``; returns the first frame and the info.

        :param seed: seeds the task's random start, as in Gymnasium.
        :param options: ``{"target": (x, y)}`` on reacher puts this episode's target there instead of where
            the task drew it (the arm's random start is the task's own); the frames, the state observation
            and the reward all see the moved target. No other option is accepted.
        """
        target = self._target_option(options)
        super().reset(seed=seed)
        # shimmy reseeds the task's RandomState from this seed: same seed, same start.
        state, _ = self._env.reset(seed=int(seed)) if seed is not None else self._env.reset()
        if target is not None:
            self.physics.named.model.geom_pos["target", ["x", "y"]] = target
            self.physics.forward()
            state = self._env._env.task.get_observation(self.physics)
        return self._observe(state), {}

    def _target_option(self, options: dict[str, Any] | None) -> np.ndarray | None:
        """The ``target`` of ``reset``'s options, checked: reacher only, an (x, y) pair within the arm's reach."""
        if not options:
            return None
        unknown = sorted(set(options) - {"target"})
        if unknown:
            raise ValueError(f"options: unknown key(s) {unknown}; the only option is 'target' (reacher)")
        return self._checked_target(options["target"], "options['target']")

    def _checked_target(self, target, name: str) -> np.ndarray:
        """Reacher's target position ``(x, y)``, checked to lie within the arm's reach."""
        if self.domain != "reacher":
            raise ValueError(f"{name} is for reacher only; {self.domain} has a fixed goal")
        target = np.asarray(target, dtype=np.float64)
        reach = self.physics.named.model.body_pos["hand", "x"] + self.physics.named.model.body_pos["finger", "x"]
        if target.shape != (2,) or not np.isfinite(target).all() or np.linalg.norm(target) > reach:
            raise ValueError(f"{name} must be an (x, y) pair within the arm's reach ({reach:.2f}), got {np.asarray(target).tolist()!r}")
        return target

    def step(self, action: np.ndarray):
        """Apply ``action`` for ``action_repeat`` physics steps, summing their rewards, as Gymnasium's ``step``.

        :param action: the action in the task's bounds.
        """
        action = np.asarray(action, dtype=np.float64)
        total_reward = 0.0
        terminated = truncated = False
        info: dict[str, Any] = {}
        for _ in range(self.action_repeat):
            state, reward, terminated, truncated, info = self._env.step(action)
            total_reward += float(reward)
            if terminated or truncated:
                break
        return self._observe(state), total_reward, bool(terminated), bool(truncated), dict(info)

    def render(self) -> np.ndarray | None:
        """The current frame (H, W, 3) uint8, as the observation shows it."""
        if self.render_mode is None:
            return None
        return self._last_frame if self._last_frame is not None else self._render_frame()

    # ----------------------------------------------------------------------------------
    # Goal images
    # ----------------------------------------------------------------------------------
    def _set_goal_state(self) -> bool:
        """Put the physics in the task's goal configuration; False if the task has none."""
        physics = self.physics
        if self.domain == "cartpole":
            physics.data.qpos[:] = 0.0  # cart centred, every pole upright
        elif self.domain == "ball_in_cup":
            physics.named.data.qpos[["cup_x", "cup_z"]] = 0.0
            physics.named.data.qpos[["ball_x", "ball_z"]] = 0.0
            physics.forward()
            target = physics.named.data.site_xpos["target", ["x", "z"]]
            ball = physics.named.data.xpos["ball", ["x", "z"]]
            physics.named.data.qpos[["ball_x", "ball_z"]] = target - ball
        else:
            return False
        physics.data.qvel[:] = 0.0
        physics.forward()
        return True

    def _place_fingertip(self, target: np.ndarray) -> None:
        """Reacher: the target at ``target`` and the arm, at rest, with its fingertip on it (two-link inverse kinematics)."""
        physics = self.physics
        upper, lower = physics.named.model.body_pos["hand", "x"], physics.named.model.body_pos["finger", "x"]
        x, y = target
        cos_wrist = np.clip((x * x + y * y - upper**2 - lower**2) / (2 * upper * lower), -1.0, 1.0)
        wrist = np.arccos(cos_wrist)
        shoulder = np.arctan2(y, x) - np.arctan2(lower * np.sin(wrist), upper + lower * np.cos(wrist))
        physics.named.model.geom_pos["target", ["x", "y"]] = target
        physics.named.data.qpos[["shoulder", "wrist"]] = shoulder, wrist
        physics.data.qvel[:] = 0.0
        physics.forward()

    def goal_image(self, target: tuple[float, float] | None = None) -> np.ndarray | None:
        """The goal configuration rendered like an observation ``(H, W, 3)``, or None.

        Cartpole (pole upright, cart centred) and ball_in_cup (ball in the cup) have a
        static goal; other tasks return None and RoboKoop learns its goal latent instead.
        State observations return None too: a state policy learns its goal latent.
        The physics state is restored afterwards, so calling this never changes an episode.

        :param target: reacher only: ``(x, y)`` in the arena (within the arm's reach, 0.24), the
            frame then shows the target there and the fingertip on it. Reacher's target moves every
            episode, so without ``target`` it has no goal image.
        """
        if self.observation == "state":
            return None
        if target is not None:
            target = self._checked_target(target, "target")
            target_pos = self.physics.named.model.geom_pos["target"].copy()
            frame = self._render_configuration(lambda: self._place_fingertip(target))
            self.physics.named.model.geom_pos["target"] = target_pos  # the episode's own target
            return frame
        if self._goal is None and self.domain in ("cartpole", "ball_in_cup"):
            self._goal = self._render_configuration(self._set_goal_state)
        return None if self._goal is None else self._goal.copy()

    def _render_configuration(self, configure) -> np.ndarray:
        """The frame of the physics as ``configure()`` leaves it; the episode's state is restored afterwards."""
        state = self.physics.get_state().copy()
        with self.physics.reset_context():
            configure()
        frame = self._draw()
        with self.physics.reset_context():
            self.physics.set_state(state)
        return frame

    # ----------------------------------------------------------------------------------
    # Snapshots, for exact resume (sb3_robokoop.training_state)
    # ----------------------------------------------------------------------------------
    def get_state(self) -> dict[str, Any]:
        """Everything the rest of the episode depends on: MuJoCo's full integration state
        (time, qpos, qvel, act, ctrl, warm start, ...), the task's random generator,
        dm-control's step counter and the last frame. Picklable."""
        import mujoco

        physics, dm_env = self.physics, self._env._env
        spec = mujoco.mjtState.mjSTATE_INTEGRATION
        mj_state = np.empty(mujoco.mj_stateSize(physics.model.ptr, spec))
        mujoco.mj_getState(physics.model.ptr, physics.data.ptr, mj_state, spec)
        return {"mujoco": mj_state, "task_random": dm_env.task.random.get_state(), "step_count": dm_env._step_count,
                "reset_next_step": dm_env._reset_next_step, "last_frame": self._last_frame, "last_state": self._last_state,
                "np_random": self.np_random}

    def set_state(self, state: dict[str, Any]) -> None:
        """Restore a :meth:`get_state` snapshot; the episode then continues exactly as it would have.

        :param state: the snapshot.
        """
        import mujoco

        physics, dm_env = self.physics, self._env._env
        with physics.reset_context():
            mujoco.mj_setState(physics.model.ptr, physics.data.ptr, state["mujoco"], mujoco.mjtState.mjSTATE_INTEGRATION)
        dm_env.task.random.set_state(state["task_random"])
        dm_env._step_count, dm_env._reset_next_step = state["step_count"], state["reset_next_step"]
        self._last_frame, self._last_state, self.np_random = state["last_frame"], state.get("last_state"), state["np_random"]

    def close(self) -> None:
        """Release the renderer."""
        if self._camera is not None:
            self._camera.scene.free()
            self._camera = None
        self._env.close()


def make_dmc(env_id: str, **kwargs: Any) -> DMCPixels:
    """Build ``DMCPixels`` from a ``"domain-task"`` name, e.g. ``make_dmc("walker-walk")``.

    The paper's tasks get the benchmark's action repeat unless ``action_repeat`` is given.

    :param env_id: the ``"domain-task"`` name of a dm-control task (``PAPER_TASKS`` or any other of the suite).
    """
    if not isinstance(env_id, str) or "-" not in env_id:
        raise ValueError(f"env_id must look like 'domain-task' (e.g. 'cartpole-swingup'), got {env_id!r}")
    domain, task = env_id.split("-", 1)
    kwargs.setdefault("action_repeat", PAPER_TASKS.get(env_id, 1))
    return DMCPixels(domain, task, **kwargs)
