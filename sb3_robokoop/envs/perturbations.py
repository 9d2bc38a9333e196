"""The paper's evaluation perturbations, as Gymnasium wrappers on ``uint8`` frames.

Each draws its randomness from the wrapper's own generator, seeded on ``reset(seed=...)``,
so a perturbed evaluation is reproducible.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from scipy import ndimage

from sb3_robokoop.validation import check_int


class _FramePerturbation(gym.ObservationWrapper):
    """Base: checks for a ``uint8`` image observation and owns a seeded generator."""

    def __init__(self, env: gym.Env) -> None:
        super().__init__(env)
        space = env.observation_space
        if not (isinstance(space, gym.spaces.Box) and space.dtype == np.uint8 and len(space.shape) == 3):
            raise ValueError(f"{type(self).__name__} needs uint8 image observations (H, W, C), got {space}")
        self.rng = np.random.default_rng()

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        if seed is not None:
            self.rng = np.random.default_rng(seed)
        return super().reset(seed=seed, options=options)


class GaussianPixelNoise(_FramePerturbation):
    """Zero-mean Gaussian noise added to every pixel.

    :param std: standard deviation in units of full intensity (1.0 = 255 levels), in [0, 1].
    :param env: the pixel environment (uint8 frames) to perturb.
    """

    def __init__(self, env: gym.Env, std: float = 0.1) -> None:
        if not 0.0 <= std <= 1.0:
            raise ValueError(f"std must be in [0, 1] (fraction of full intensity), got {std!r}")
        super().__init__(env)
        self.std = float(std)

    def observation(self, observation: np.ndarray) -> np.ndarray:
        """The frame with noise added, rounded to the nearest grey level and clipped to [0, 255].

        :param observation: the uint8 frame.
        """
        noise = self.rng.normal(0.0, self.std * 255.0, observation.shape)
        return np.clip(np.rint(observation + noise), 0, 255).astype(np.uint8)  # to nearest: a cast alone rounds down


class Rain(_FramePerturbation):
    """Rain streaks: bright slanted line segments drawn anew on every frame.

    ``density`` is the fraction of pixels where a streak starts. The paper lists its
    levels as low 0.03, medium 0.75, high 0.0125, which is not monotone; we read them as
    low 0.0125, medium 0.03, high 0.075 (``Rain.LEVELS``) and document the choice.

    :param density: streak starts per pixel, in [0, 0.2], or a level name.
    :param length: streak length in pixels.
    :param slant: horizontal pixels per vertical pixel of a streak.
    :param intensity: blend weight of the streak colour, in (0, 1].
    :param env: the pixel environment (uint8 frames) to perturb.
    """

    LEVELS = {"low": 0.0125, "medium": 0.03, "high": 0.075}

    def __init__(self, env: gym.Env, density: float | str = "medium", length: int = 8, slant: float = 0.3,
                 intensity: float = 0.7) -> None:
        if isinstance(density, str):
            if density not in self.LEVELS:
                raise ValueError(f"density must be a number in [0, 0.2] or one of {sorted(self.LEVELS)}, got {density!r}")
            density = self.LEVELS[density]
        if not 0.0 <= density <= 0.2:
            raise ValueError(f"density must be in [0, 0.2], got {density!r}")
        length = check_int("length", length)
        if not 0.0 < intensity <= 1.0:
            raise ValueError(f"intensity must be in (0, 1], got {intensity!r}")
        super().__init__(env)
        self.density, self.length, self.slant, self.intensity = float(density), int(length), float(slant), float(intensity)

    def rain_mask(self, height: int, width: int) -> np.ndarray:
        """A boolean ``(H, W)`` mask of the streak pixels for one frame.

        :param height: the frame's height in pixels.
        :param width: the frame's width in pixels.
        """
        n_drops = self.rng.binomial(height * width, self.density)
        rows = self.rng.integers(-self.length, height, n_drops)
        cols = self.rng.integers(0, width, n_drops)
        steps = np.arange(self.length)
        r = rows[:, None] + steps[None, :]
        c = np.round(cols[:, None] + self.slant * steps[None, :]).astype(int) % width
        keep = (r >= 0) & (r < height)
        mask = np.zeros((height, width), dtype=bool)
        mask[r[keep], c[keep]] = True
        return mask

    def observation(self, observation: np.ndarray) -> np.ndarray:
        """The frame with this step's streaks blended in.

        :param observation: the uint8 frame.
        """
        mask = self.rain_mask(*observation.shape[:2])
        out = observation.astype(np.float32)
        out[mask] = (1 - self.intensity) * out[mask] + self.intensity * 220.0
        return np.rint(out).astype(np.uint8)  # to nearest: a cast alone rounds down


class CameraJerk(_FramePerturbation):
    """Camera jerk: each frame is shifted and rotated by a random amount.

    The named levels are calibrated per task on dm-control frames so that the mean SSIM
    (scikit-image's) to the clean frame falls in the paper's bands: low > 0.8, medium
    0.4-0.5, high < 0.3, at 100 px and at 72 px (``zoo_scripts/calibrate_camera_jerk.py``; the
    tests check every task at both sizes on other seeds). One set of ranges cannot do it:
    reacher's wide uniform arena keeps SSIM at 0.68 under the shifts that bring cartpole to 0.44. ``TASK_LEVELS`` holds the
    calibrated ranges; ``LEVELS`` (cartpole's) serve any other env.

    :param level: ``"low"``, ``"medium"`` or ``"high"``, or a ``(max_shift_px, max_rotation_deg)``
        pair; shifts and angles are drawn uniformly in ``[-max, max]``, shifts scaled to a
        100-pixel frame.
    :param task: ``"<domain>-<task>"`` whose calibration the named levels use; default: the
        wrapped ``DMCPixels``' own task (``LEVELS`` for an env that is not one).
    :param env: the pixel environment (uint8 frames) to perturb.
    """

    LEVELS = {"low": (0.5, 0.75), "medium": (9.0, 9.0), "high": (50.0, 90.0)}
    TASK_LEVELS = {
        "cartpole-swingup": LEVELS,
        "reacher-easy": {"low": (0.5, 0.75), "medium": (30.0, 60.0), "high": (80.0, 180.0)},
        "reacher-hard": {"low": (0.5, 0.75), "medium": (36.0, 72.0), "high": (80.0, 180.0)},
        "walker-walk": {"low": (0.5, 0.75), "medium": (10.0, 10.0), "high": (40.0, 90.0)},
        "ball_in_cup-catch": {"low": (0.5, 0.75), "medium": (18.0, 36.0), "high": (60.0, 180.0)},
        "cheetah-run": {"low": (0.5, 0.75), "medium": (12.0, 24.0), "high": (50.0, 90.0)},
    }

    def __init__(self, env: gym.Env, level: str | tuple[float, float] = "medium", task: str | None = None) -> None:
        if task is None:
            inner = env.unwrapped
            task = f"{inner.domain}-{inner.task}" if isinstance(getattr(inner, "domain", None), str) else None
            levels = self.TASK_LEVELS.get(task, self.LEVELS)
        elif task in self.TASK_LEVELS:
            levels = self.TASK_LEVELS[task]
        else:
            raise ValueError(f"task must be one of {sorted(self.TASK_LEVELS)} or None, got {task!r}")
        if isinstance(level, str):
            if level not in levels:
                raise ValueError(f"level must be one of {sorted(levels)} or a (shift, rotation) pair, got {level!r}")
            level = levels[level]
        self.task = task
        shift, rotation = level
        if not (0.0 <= shift <= 100.0 and 0.0 <= rotation <= 180.0):
            raise ValueError(f"level must be (max_shift_px in [0, 100], max_rotation_deg in [0, 180]), got {level!r}")
        super().__init__(env)
        self.max_shift, self.max_rotation = float(shift), float(rotation)

    def observation(self, observation: np.ndarray) -> np.ndarray:
        """The frame shifted and rotated by this step's random draw.

        :param observation: the uint8 frame.
        """
        height, width = observation.shape[:2]
        scale = height / 100.0
        dy, dx = self.rng.uniform(-self.max_shift, self.max_shift, 2) * scale
        angle = np.deg2rad(self.rng.uniform(-self.max_rotation, self.max_rotation))
        cos, sin = np.cos(angle), np.sin(angle)
        rotation = np.array([[cos, -sin], [sin, cos]])
        centre = np.array([(height - 1) / 2, (width - 1) / 2])
        offset = centre - rotation @ (centre + np.array([dy, dx]))
        out = np.empty_like(observation)
        for channel in range(observation.shape[2]):
            out[..., channel] = ndimage.affine_transform(observation[..., channel], rotation, offset=offset, order=1,
                                                         mode="constant", cval=0.0)
        return out


class ExternalForce(gym.ActionWrapper):
    """With probability ``p`` per step, a uniform random action in the bounds replaces the agent's.

    The paper's external disturbance ``F ~ Uniform(a_min, a_max)`` applied with probability p.

    :param p: probability in [0, 1].
    :param env: the environment whose actions are replaced.
    """

    def __init__(self, env: gym.Env, p: float = 0.1) -> None:
        if not 0.0 <= p <= 1.0:
            raise ValueError(f"p must be a probability in [0, 1], got {p!r}")
        if not isinstance(env.action_space, gym.spaces.Box):
            raise ValueError(f"ExternalForce needs a Box action space, got {env.action_space}")
        super().__init__(env)
        self.p = float(p)
        self.rng = np.random.default_rng()
        self.forced_steps = 0

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        """Reset the env and, on a seeded reset, the draw of replacements.

        :param seed: as in Gymnasium's ``reset``.
        :param options: as in Gymnasium's ``reset``.
        """
        if seed is not None:
            self.rng = np.random.default_rng(seed)
        return super().reset(seed=seed, options=options)

    def action(self, action: np.ndarray) -> np.ndarray:
        """The agent's action, or with probability ``p`` a uniform random one in the bounds.

        :param action: the agent's action.
        """
        if self.rng.random() < self.p:
            self.forced_steps += 1
            space = self.action_space
            return self.rng.uniform(space.low, space.high).astype(space.dtype)
        return action
