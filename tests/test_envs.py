"""Pixel environments, goal images, the linear env's LQR reference, and the perturbations."""

import pickle

import gymnasium as gym
import numpy as np
import pytest
from scipy import stats
from skimage.metrics import structural_similarity as skimage_ssim
from stable_baselines3.common.env_checker import check_env

import sb3_robokoop  # noqa: F401  (registers the ids)
from sb3_robokoop.envs import PAPER_TASKS, CameraJerk, DMCPixels, ExternalForce, GaussianPixelNoise, LinearPointMass, Rain

SMALL = {"height": 48, "width": 48}


@pytest.mark.parametrize("name", sorted(PAPER_TASKS))
def test_registered_ids_reset_and_step(name):
    env = gym.make(f"RoboKoop/{name}-v0", **SMALL)
    obs, _ = env.reset(seed=0)
    assert obs.shape == (48, 48, 3) and obs.dtype == np.uint8 and env.observation_space.contains(obs)
    obs, reward, terminated, truncated, _ = env.step(env.action_space.sample())
    assert obs.shape == (48, 48, 3) and np.isfinite(reward) and not terminated and not truncated
    assert env.unwrapped.action_repeat == PAPER_TASKS[name]
    env.close()


@pytest.mark.parametrize("name", sorted(PAPER_TASKS))
def test_state_ids_observe_dm_controls_flattened_observation(name):
    """The state id's vector is dm-control's own ``flatten_observation`` of the task's observation, same physics as pixels."""
    from dm_control.rl.control import flatten_observation

    env = gym.make(f"RoboKoop/{name}-state-v0")
    pixels = gym.make(f"RoboKoop/{name}-v0", **SMALL)
    obs, _ = env.reset(seed=4)
    pixels.reset(seed=4)
    base = env.unwrapped
    expected = flatten_observation(base._env._env.task.get_observation(base.physics))["observations"]
    assert obs.dtype == np.float32 and env.observation_space.contains(obs) and obs.shape == expected.shape
    np.testing.assert_allclose(obs, expected, rtol=1e-6)
    np.testing.assert_array_equal(base.physics.get_state(), pixels.unwrapped.physics.get_state())  # same start
    action = np.full(env.action_space.shape, 0.4, dtype=np.float32)
    assert env.step(action)[1] == pixels.step(action)[1]  # same physics and reward
    assert base.action_repeat == PAPER_TASKS[name] and base.goal_image() is None
    assert base.render().shape == (100, 100, 3)  # still renders the camera for videos


def test_default_frame_size_is_100():
    env = gym.make("RoboKoop/cartpole-swingup-v0")
    assert env.observation_space.shape == (100, 100, 3)


def test_action_repeat_sums_physics_rewards():
    repeated = DMCPixels("cartpole", "swingup", action_repeat=4, **SMALL)
    single = DMCPixels("cartpole", "swingup", action_repeat=1, **SMALL)
    repeated.reset(seed=3)
    single.reset(seed=3)
    action = np.array([0.7], dtype=np.float32)
    _, total, *_ = repeated.step(action)
    expected = sum(single.step(action)[1] for _ in range(4))
    assert total == pytest.approx(expected, rel=1e-9, abs=1e-12)
    np.testing.assert_array_equal(repeated.physics.data.qpos, single.physics.data.qpos)


def test_episode_truncates_at_1000_physics_steps():
    env = DMCPixels("cartpole", "swingup", action_repeat=8, height=16, width=16)
    env.reset(seed=0)
    for step in range(1, 200):  # noqa: B007  (read after the loop)
        _, _, terminated, truncated, _ = env.step(np.zeros(1, dtype=np.float32))
        if truncated:
            break
    assert truncated and not terminated and step == 125


def test_seeding_is_reproducible():
    def frames(seed):
        env = DMCPixels("reacher", "easy", **SMALL)
        out = [env.reset(seed=seed)[0]]
        out += [env.step(np.full(2, 0.3, dtype=np.float32))[0] for _ in range(3)]
        return np.stack(out)

    np.testing.assert_array_equal(frames(1), frames(1))
    assert not np.array_equal(frames(1), frames(2))


@pytest.mark.parametrize("domain,task", [("cartpole", "swingup"), ("ball_in_cup", "catch")])
def test_goal_image_is_a_render_of_the_goal_state(domain, task):
    env = DMCPixels(domain, task, **SMALL)
    start, _ = env.reset(seed=0)
    state = env.physics.get_state().copy()
    goal = env.goal_image()
    np.testing.assert_array_equal(env.physics.get_state(), state)  # the episode is untouched
    with env.physics.reset_context():
        env._set_goal_state()
    np.testing.assert_array_equal(goal, env.physics.render(48, 48, camera_id=0))
    if domain == "ball_in_cup":
        assert env.physics.in_target()
    else:
        assert env.physics.pole_angle_cosine()[0] == pytest.approx(1.0)
    assert (goal != start).any(axis=-1).sum() > 20  # differs from a random start


@pytest.mark.parametrize("build", [lambda: DMCPixels("cartpole", "swingup", height=32, width=32, action_repeat=8),
                                   lambda: DMCPixels("cartpole", "swingup", action_repeat=8, observation="state"),
                                   lambda: LinearPointMass(image_size=16, max_steps=30)])
def test_state_snapshot_continues_the_episode_exactly(build):
    """get_state/set_state (used by exact resume) carry an episode, and the reset after it, into a fresh env."""
    rng = np.random.default_rng(0)
    first = build()
    actions = [rng.uniform(-1, 1, first.action_space.shape) for _ in range(160)]
    first.reset(seed=1)
    for action in actions[:37]:
        first.step(action)
    snapshot = pickle.loads(pickle.dumps(first.get_state()))
    second = build()
    second.reset(seed=2)
    second.set_state(snapshot)
    for action in actions[37:]:  # through the truncation at 125 agent steps and into the next episode
        a, b = first.step(action), second.step(action)
        assert np.array_equal(a[0], b[0]) and a[1:4] == b[1:4]
        if a[3]:
            assert np.array_equal(first.reset()[0], second.reset()[0])


@pytest.mark.parametrize("camera_id", [0, -1])
def test_frames_are_dm_controls_physics_render_and_each_its_own_array(camera_id):
    """The env's one camera draws what dm-control's ``physics.render`` draws, pixel for pixel, on every
    step; a frame handed out earlier is not overwritten by the next."""
    env = DMCPixels("cartpole", "swingup", height=40, width=56, action_repeat=8, camera_id=camera_id)
    frames = [env.reset(seed=3)[0]]
    expected = [env.physics.render(40, 56, camera_id=camera_id)]
    for action in np.random.default_rng(0).uniform(-1, 1, (15, 1)):
        frames.append(env.step(action)[0])
        expected.append(env.physics.render(40, 56, camera_id=camera_id))
    for frame, reference in zip(frames, expected):
        assert frame.shape == (40, 56, 3) and frame.dtype == np.uint8
        np.testing.assert_array_equal(frame, reference)
    assert len({frame.tobytes() for frame in frames}) > 10  # the pole moves: the frames differ
    env.close()


def test_goal_image_reachable_through_wrappers():
    env = GaussianPixelNoise(gym.make("RoboKoop/cartpole-swingup-v0", **SMALL), std=0.1)
    assert env.get_wrapper_attr("goal_image")().shape == (48, 48, 3)
    assert DMCPixels("walker", "walk", **SMALL).goal_image() is None


def test_fast_render_changes_little():
    slow, fast = DMCPixels("cartpole", "swingup", **SMALL), DMCPixels("cartpole", "swingup", fast_render=True, **SMALL)
    a, b = slow.reset(seed=0)[0], fast.reset(seed=0)[0]
    assert ssim(a, b) > 0.7


def test_shadow_size_sets_mujocos_shadow_map_and_changes_only_shadow_edges():
    standard = DMCPixels("cartpole", "swingup", height=72, width=72)
    smaller = DMCPixels("cartpole", "swingup", height=72, width=72, shadow_size=1024)
    frames = {env: [env.reset(seed=0)[0]] for env in (standard, smaller)}
    actions = np.random.default_rng(0).uniform(-1, 1, (20, 1)).astype(np.float32)
    for env, out in frames.items():
        out += [env.step(a)[0] for a in actions]
    assert smaller.physics.contexts.mujoco.ptr.shadowSize == 1024  # MuJoCo's own rendering context
    assert standard.physics.contexts.mujoco.ptr.shadowSize == 2048
    a, b = np.array(frames[standard]), np.array(frames[smaller])
    assert np.mean(a != b) < 0.005
    assert min(ssim(x, y) for x, y in zip(a, b)) > 0.99


@pytest.mark.parametrize("env_fn", [lambda: DMCPixels("cartpole", "swingup", **SMALL), lambda: LinearPointMass()])
def test_sb3_check_env(env_fn):
    check_env(env_fn(), warn=True)


def test_linear_env_lqr_beats_random_by_far():
    env = LinearPointMass()

    def episode_return(policy, seed):
        env.reset(seed=seed)
        total, done = 0.0, False
        while not done:
            _, r, term, trunc, _ = env.step(policy())
            total, done = total + r, term or trunc
        return total

    rng = np.random.default_rng(0)
    lqr = np.mean([episode_return(env.optimal_action, s) for s in range(10)])
    rand = np.mean([episode_return(lambda: rng.uniform(-1, 1, 2), s) for s in range(10)])
    assert lqr > 2.0 * rand and lqr > 0.6 * env.max_steps


def test_gaussian_noise_has_the_documented_std():
    env = GaussianPixelNoise(LinearPointMass(image_size=64), std=0.05)
    clean = np.full((64, 64, 3), 128, dtype=np.uint8)
    env.reset(seed=0)
    diff = env.observation(clean).astype(float) - 128
    assert diff.mean() == pytest.approx(0.0, abs=0.5)
    assert diff.std() == pytest.approx(0.05 * 255, rel=0.05)


@pytest.mark.parametrize("seed", range(5))
def test_gaussian_noise_rounds_to_the_nearest_grey_level(seed):
    """On a 256x256x3 frame away from the clipping bounds, the noise's mean shift is below 0.1 grey level: a cast that
    rounds down would shift it by -0.5."""
    env = GaussianPixelNoise(LinearPointMass(image_size=64), std=0.05)
    env.reset(seed=seed)
    frame = np.full((256, 256, 3), 128, dtype=np.uint8)
    assert abs((env.observation(frame).astype(float) - 128).mean()) < 0.1


def test_rain_blends_streaks_to_the_nearest_grey_level():
    """A streak pixel is (1 - w) x + w 220, rounded to nearest (checked by hand on every streak pixel of a frame)."""
    env = Rain(LinearPointMass(), density="high", intensity=0.7)
    env.reset(seed=0)
    frame = np.full((256, 256, 3), 102, dtype=np.uint8)
    out = env.observation(frame).astype(int)
    streak = out[..., 0] != 102
    assert streak.mean() > 0.05
    assert np.all(out[streak] == 185)  # 0.3 x 102 + 0.7 x 220 = 184.6: 185 to nearest, 184 when rounded down


def test_rain_density_orders_the_changed_pixels():
    frame = np.zeros((100, 100, 3), dtype=np.uint8)
    fractions = []
    for level in ("low", "medium", "high"):
        env = Rain(DMCPixels("cartpole", "swingup", height=100, width=100), density=level)
        env.reset(seed=0)
        fractions.append((env.observation(frame).max(axis=-1) > 0).mean())
    assert fractions[0] < fractions[1] < fractions[2]
    # each streak start covers at most `length` pixels
    assert fractions[0] <= Rain.LEVELS["low"] * 8 + 0.01


def ssim(a, b):
    """scikit-image's SSIM of two uint8 RGB frames: the reference implementation."""
    return skimage_ssim(a, b, channel_axis=-1, data_range=255)


@pytest.mark.parametrize("size", [100, 72])
@pytest.mark.parametrize("task", sorted(PAPER_TASKS))
def test_camera_jerk_levels_land_in_the_papers_ssim_bands_on_every_task(task, size):
    """At the paper profile's 100 px and the CPU profile's 72 px, on seeds the calibration did not see (it used
    episodes 0-4, draws seeded 1)."""
    domain, name = task.split("-")
    env = DMCPixels(domain, name, height=size, width=size)
    env.action_space.seed(5)
    frames = []
    for seed in (20, 21, 22):
        frames += [env.reset(seed=seed)[0]] + [env.step(env.action_space.sample())[0] for _ in range(5)]
    bands = {"low": (0.8, 1.0), "medium": (0.4, 0.5), "high": (0.0, 0.3)}
    for level, (lo, hi) in bands.items():
        jerk = CameraJerk(env, level)
        assert jerk.task == task
        jerk.reset(seed=11)
        mean_ssim = np.mean([ssim(f, jerk.observation(f)) for f in frames for _ in range(3)])
        assert lo < mean_ssim < hi, (level, mean_ssim)


def test_camera_jerk_task_is_checked_and_other_envs_use_the_default_levels():
    assert CameraJerk(LinearPointMass(), "high").max_shift == CameraJerk.LEVELS["high"][0]
    assert CameraJerk(LinearPointMass(), "medium", task="reacher-easy").max_shift == 30.0
    with pytest.raises(ValueError, match="task must be one of"):
        CameraJerk(LinearPointMass(), task="reacher-impossible")


def test_external_force_replaces_actions_with_probability_p():
    env = ExternalForce(LinearPointMass(), p=0.25)
    env.reset(seed=0)
    zero = np.zeros(2, dtype=np.float32)
    replaced = [not np.array_equal(env.action(zero), zero) for _ in range(4000)]
    assert np.mean(replaced) == pytest.approx(0.25, abs=0.03)
    assert ExternalForce(LinearPointMass(), p=0.0).action(zero) is zero


@pytest.mark.parametrize(
    "build,match",
    [
        (lambda: DMCPixels("cartpole", "flip"), "domain/task"),
        (lambda: DMCPixels("nodomain", "run"), "domain/task"),
        (lambda: DMCPixels(height=0), "height"),
        (lambda: DMCPixels(width=-3), "width"),
        (lambda: DMCPixels(action_repeat=0), "action_repeat"),
        (lambda: DMCPixels(camera_id=7), "camera_id"),
        (lambda: DMCPixels(shadow_size=0), "shadow_size"),
        (lambda: GaussianPixelNoise(LinearPointMass(), std=2.0), "std"),
        (lambda: Rain(LinearPointMass(), density=0.9), "density"),
        (lambda: Rain(LinearPointMass(), density="storm"), "density"),
        (lambda: CameraJerk(LinearPointMass(), level="extreme"), "level"),
        (lambda: ExternalForce(LinearPointMass(), p=1.5), "p must"),
        (lambda: LinearPointMass(image_size=2), "image_size"),
    ],
)
def test_bad_input_raises_value_error_naming_the_parameter(build, match):
    with pytest.raises(ValueError, match=match):
        build()


def _brightest(channel):
    """(x, y) in the env's coordinates of the brightest pixel of a channel (the image spans [-1.5, 1.5], y up)."""
    row, col = np.unravel_index(np.argmax(channel), channel.shape)
    size = channel.shape[0]
    return np.array([(col + 0.5) / size * 3.0 - 1.5, 1.5 - (row + 0.5) / size * 3.0])


def test_point_mass_goal_sets_reward_optimal_action_and_goal_image():
    goal = (0.6, -0.9)
    env = LinearPointMass(image_size=64, goal=goal)
    env.reset(seed=3)
    start = env.state.copy()
    # reward: the exponential of minus the stage cost of the error from the goal at rest, by hand
    u = np.array([0.25, -0.5])  # exact in float32
    error = start - np.array([0.6, -0.9, 0.0, 0.0])
    expected = np.exp(-(error @ np.diag([1.0, 1.0, 0.1, 0.1]) @ error + 0.1 * u @ u))
    assert env.step(u.astype(np.float32))[1] == pytest.approx(expected, rel=1e-12)
    # the LQR from the true state drives the mass onto the goal; the origin's controller does not
    env.reset(seed=3)
    for _ in range(env.max_steps):
        env.step(env.optimal_action())
    assert env.distance_to_goal() < 0.02
    origin = LinearPointMass(image_size=64)
    origin.reset(seed=3)
    for _ in range(origin.max_steps):
        origin.step(origin.optimal_action())
    assert np.linalg.norm(origin.state[:2] - np.array(goal)) > 1.0
    # the goal image shows the mass (red) resting on the goal, the marker (green) on the goal too
    image = env.goal_image()
    np.testing.assert_allclose(_brightest(image[..., 0]), goal, atol=3.0 / 64)
    np.testing.assert_allclose(_brightest(image[..., 1]), goal, atol=3.0 / 64)
    # goal_image(g): the mass at g, the marker where the env draws it
    other = env.goal_image((-1.0, 1.0))
    np.testing.assert_allclose(_brightest(other[..., 0]), (-1.0, 1.0), atol=3.0 / 64)
    np.testing.assert_allclose(_brightest(other[..., 1]), goal, atol=3.0 / 64)


def test_point_mass_without_goal_marker_renders_the_mass_alone():
    shown, hidden = LinearPointMass(goal=(1.0, 1.0)), LinearPointMass(goal=(1.0, 1.0), show_goal=False)
    for env in (shown, hidden):
        env.reset(seed=0)
    assert shown._obs()[..., 1:].max() > 100 and hidden._obs()[..., 1:].max() == 0
    np.testing.assert_array_equal(shown._obs()[..., 0], hidden._obs()[..., 0])
    # without the marker the frames do not depend on the goal: only goal_image() carries it
    np.testing.assert_array_equal(hidden._obs(), LinearPointMass(show_goal=False)._render_state(hidden.state))


@pytest.mark.parametrize("goal", [(2.0, 0.0), (0.0,), (np.nan, 0.0)])
def test_point_mass_goal_outside_the_square_is_refused(goal):
    with pytest.raises(ValueError, match="goal must be an \\(x, y\\) pair inside"):
        LinearPointMass(goal=goal)


@pytest.mark.parametrize("level,density", [("low", 0.0125), ("medium", 0.03), ("high", 0.075)])
def test_rain_levels_draw_the_documented_streak_densities(level, density):
    """With one-pixel streaks, a pixel is hit by at least one of the Binomial(HW, d) drops, each uniform over the
    (H + 1) W start positions (rows from -length), with probability 1 - (1 - 1 / ((H + 1) W))^(d H W)."""
    env = Rain(LinearPointMass(), density=level, length=1, slant=0.0)
    assert env.density == density  # the README's documented levels
    env.reset(seed=0)
    height = width = 100
    covered = np.mean([env.rain_mask(height, width).mean() for _ in range(200)])
    expected = 1 - (1 - 1 / ((height + 1) * width)) ** (density * height * width)
    assert covered == pytest.approx(expected, rel=0.03)


def test_external_force_draws_uniform_actions_in_the_bounds():
    env = ExternalForce(LinearPointMass(), p=0.5)
    env.reset(seed=0)
    marker = np.full(2, 5.0, dtype=np.float32)  # outside the bounds: every replaced action differs from it
    forced = np.array([a for a in (env.action(marker) for _ in range(4000)) if not np.array_equal(a, marker)])
    low, high = env.action_space.low, env.action_space.high
    for dim in range(2):
        result = stats.kstest(forced[:, dim], stats.uniform(loc=low[dim], scale=high[dim] - low[dim]).cdf)
        assert result.pvalue > 0.01, (dim, result)
    assert abs(np.corrcoef(forced.T)[0, 1]) < 0.06  # dimensions drawn independently


@pytest.mark.parametrize("wrap", [lambda e: GaussianPixelNoise(e, std=0.1), lambda e: Rain(e, density="high"),
                                  lambda e: CameraJerk(e, "medium"), lambda e: ExternalForce(e, p=0.5)])
def test_each_perturbation_is_reproducible_from_reset_seed(wrap):
    """Two wrappers reset with one seed perturb the same inputs identically; another seed differs."""
    def run(seed):
        env = wrap(LinearPointMass(image_size=32))
        env.reset(seed=seed)
        outputs = []
        for step in range(6):
            if isinstance(env, ExternalForce):
                outputs.append(env.action(np.full(2, 0.1 * step, dtype=np.float32)))
            else:
                outputs.append(env.observation(np.full((32, 32, 3), 20 * step + 30, dtype=np.uint8)))
        return np.stack(outputs)

    np.testing.assert_array_equal(run(3), run(3))
    assert not np.array_equal(run(3), run(4))


def test_reacher_goal_image_puts_the_fingertip_on_the_target_and_restores_the_episode():
    env = DMCPixels("reacher", "easy", **SMALL)
    env.reset(seed=0)
    state, target_before = env.physics.get_state().copy(), env.physics.named.model.geom_pos["target"].copy()
    frame = env.goal_image(target=(0.1, -0.15))
    assert frame.shape == (48, 48, 3)
    np.testing.assert_array_equal(env.physics.get_state(), state)  # the episode is untouched
    np.testing.assert_array_equal(env.physics.named.model.geom_pos["target"], target_before)
    # the frame is a render of the arm resting with its fingertip (forward kinematics of MuJoCo) on the target
    with env.physics.reset_context():
        env._place_fingertip(np.array([0.1, -0.15]))
    np.testing.assert_allclose(env.physics.named.data.geom_xpos["finger", ["x", "y"]], [0.1, -0.15], atol=1e-9)
    assert env.physics.finger_to_target_dist() < 1e-9
    np.testing.assert_array_equal(frame, env.physics.render(48, 48, camera_id=0))
    assert not np.array_equal(frame, env.goal_image(target=(-0.1, 0.15)))
    assert env.goal_image() is None  # the target moves every episode: no fixed goal image
    with pytest.raises(ValueError, match="within the arm's reach"):
        env.goal_image(target=(0.3, 0.0))
    with pytest.raises(ValueError, match="target is for reacher"):
        DMCPixels("cartpole", "swingup", **SMALL).goal_image(target=(0.0, 0.0))


def test_reacher_reset_option_moves_the_target_for_frames_state_and_reward():
    """``reset(options={"target": p})`` keeps the task's random arm start and puts the target on p: the frame, the
    state observation (dm-control's own ``to_target``) and the reward (dm-control's tolerance of the fingertip's
    distance) all see the target at p."""
    from dm_control.utils import rewards

    moved, drawn = DMCPixels("reacher", "easy", **SMALL), DMCPixels("reacher", "easy", **SMALL)
    frame, _ = moved.reset(seed=5, options={"target": (0.12, -0.08)})
    drawn_frame, _ = drawn.reset(seed=5)
    np.testing.assert_array_equal(moved.physics.data.qpos, drawn.physics.data.qpos)  # the arm starts where the task put it
    np.testing.assert_allclose(moved.physics.named.data.geom_xpos["target", ["x", "y"]], [0.12, -0.08], atol=1e-12)
    assert not np.allclose(drawn.physics.named.data.geom_xpos["target", ["x", "y"]], [0.12, -0.08], atol=1e-3)
    np.testing.assert_array_equal(frame, moved.physics.render(48, 48, camera_id=0))  # the frame shows the moved target
    assert not np.array_equal(frame, drawn_frame)
    fingertip = moved.physics.named.data.geom_xpos["finger", ["x", "y"]]
    states = DMCPixels("reacher", "easy", observation="state")
    state, _ = states.reset(seed=5, options={"target": (0.12, -0.08)})
    np.testing.assert_allclose(state[2:4], np.array([0.12, -0.08]) - fingertip, atol=1e-6)  # position(2), to_target(2)
    _, reward, *_ = moved.step(np.zeros(2, dtype=np.float32))
    radius = moved.physics.named.model.geom_size[["target", "finger"], 0].sum()
    distance = np.linalg.norm(moved.physics.named.data.geom_xpos["finger", ["x", "y"]] - [0.12, -0.08])
    assert reward == pytest.approx(float(rewards.tolerance(distance, (0, radius))), abs=1e-9)
    with pytest.raises(ValueError, match=r"options\['target'\] must be an \(x, y\) pair within the arm's reach"):
        moved.reset(seed=0, options={"target": (0.3, 0.0)})
    with pytest.raises(ValueError, match="unknown key"):
        moved.reset(seed=0, options={"goal": (0.1, 0.0)})
    with pytest.raises(ValueError, match=r"options\['target'\] is for reacher only"):
        DMCPixels("cartpole", "swingup", **SMALL).reset(seed=0, options={"target": (0.0, 0.0)})
