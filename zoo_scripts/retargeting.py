"""New goals at test time: train RoboKoop on the point mass, swap the goal image, no gradient step.

    python zoo_scripts/retargeting.py            # JSON + PNG under benchmarks/, then `experiments.py report`

RoboKoop is trained from pixels on ``LinearPointMass(show_goal=False)`` with its default goal (the
origin): the frames show the mass alone, so the goal reaches the agent only through the goal image
the LQR tracks. Then, with the trained weights frozen, ``model.set_goal(env.goal_image(g))`` for 8
goals spread over the square the mass starts in, 20 episodes each from the same starts. Beside it:

- ``lqr``: the true-state LQR tracking the same goal (``optimal_action``): the reference;
- ``not re-targeted``: the same trained model with its training goal image;
- ``trained on goal``: a model trained on that goal from the start (for ``--trained-goals`` goals).

For every goal: the mean final distance to the goal and the mean return under that goal's reward,
and what the latent did: the distance of the closed loop's last latent to the encoded goal latent,
against the distance between the encoded new and training goals.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
import torch as th
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.vec_env import VecFrameStack

from sb3_robokoop import RoboKoop
from sb3_robokoop.envs import LinearPointMass

ROOT = Path(__file__).resolve().parent.parent
BENCH = ROOT / "benchmarks"
#: 8 goals on a ring inside the square [-1, 1]^2 the mass starts in, none at the training goal (the origin).
GOALS = [(float(round(0.8 * np.cos(a), 3)) + 0.0, float(round(0.8 * np.sin(a), 3)) + 0.0) for a in np.arange(8) * np.pi / 4]
#: The point-mass learning check's configuration (tests/test_learning.py), the one the pixel checks measure.
MODEL_KWARGS = dict(buffer_size=6000, learning_starts=500, batch_size=64, device="cpu",
                    policy_kwargs=dict(net_arch=[256, 256],
                                       features_extractor_kwargs=dict(crop_size=28, features_dim=64, num_filters=16)))


def point_mass_env(goal, seed):
    """The frame-stacked pixel point mass for a goal, its marker hidden (the frames do not depend on the goal)."""
    return VecFrameStack(make_vec_env(LinearPointMass, n_envs=1, seed=seed, env_kwargs=dict(goal=goal, show_goal=False)), 3)


def train(goal, seed: int, steps: int) -> RoboKoop:
    model = RoboKoop("CnnPolicy", point_mass_env(goal, seed), seed=seed, **MODEL_KWARGS)
    return model.learn(steps, progress_bar=False)


def koopman_latent(model: RoboKoop, observation: np.ndarray) -> np.ndarray:
    """The latent the LQR acts on for one stacked observation (the actor's own head, or the encoder's)."""
    policy = model.policy
    obs, _ = policy.obs_to_tensor(observation)
    with th.no_grad():
        return policy.actor._latent(obs)[0].numpy()


def episodes(goal, starts, act, model: RoboKoop | None = None) -> dict:
    """Run one episode per start seed under ``act(obs, env) -> action`` on the goal's env; the final distance,
    the return, the trajectory, and (for a model) the last latent's distance to the current goal latent."""
    finals, returns, paths, latent_gaps = [], [], [], []
    for seed in starts:
        env = point_mass_env(goal, seed)
        obs, done, total = env.reset(), False, 0.0
        raw = env.envs[0].unwrapped
        path = [raw.state[:2].copy()]
        while not done:
            last_obs = obs
            obs, reward, dones, infos = env.step(act(obs, raw))
            total, done = total + float(reward[0]), bool(dones[0])
            path.append(np.asarray(infos[0]["position"]))
        finals.append(infos[0]["distance_to_goal"])
        returns.append(total)
        paths.append(np.stack(path).round(4).tolist())
        if model is not None:
            goal_latent = model.policy.actor.goal().detach().numpy()
            latent_gaps.append(float(np.linalg.norm(koopman_latent(model, last_obs) - goal_latent)))
    out = {"final_distance": float(np.mean(finals)), "final_distance_std": float(np.std(finals)),
           "return": float(np.mean(returns)), "paths": paths[:3]}
    if latent_gaps:
        out["latent_gap_to_goal"] = float(np.mean(latent_gaps))
    return out


def model_policy(model: RoboKoop):
    return lambda obs, _raw: model.predict(obs, deterministic=True)[0]


def lqr_policy(obs, raw):
    return raw.optimal_action()[None]


def run(args) -> dict:
    start = time.perf_counter()
    model = train((0.0, 0.0), args.seed, args.steps)
    train_minutes = (time.perf_counter() - start) / 60
    starts = list(range(10_000, 10_000 + args.episodes))
    origin_latent = model.policy.actor.goal().detach().numpy().copy()
    rows = {}
    for goal in GOALS:
        row = {"lqr": episodes(goal, starts, lqr_policy)}
        model.set_goal(None)
        row["not re-targeted"] = episodes(goal, starts, model_policy(model), model)
        model.set_goal(LinearPointMass(goal=goal, show_goal=False).goal_image())
        row["re-targeted"] = episodes(goal, starts, model_policy(model), model)
        row["goal_latent_shift"] = float(np.linalg.norm(model.policy.actor.goal().detach().numpy() - origin_latent))
        rows[str(goal)] = row
        print(goal, {k: round(v["final_distance"], 3) for k, v in row.items() if isinstance(v, dict)}, flush=True)
    model.set_goal(None)
    for goal in GOALS[: args.trained_goals]:
        own = train(goal, args.seed, args.steps)
        rows[str(goal)]["trained on goal"] = episodes(goal, starts, model_policy(own), own)
        print(goal, "trained on goal:", round(rows[str(goal)]["trained on goal"]["final_distance"], 3), flush=True)
    origin = {"lqr": episodes((0.0, 0.0), starts, lqr_policy), "trained": episodes((0.0, 0.0), starts, model_policy(model), model)}
    summary = {arm: float(np.mean([rows[str(g)][arm]["final_distance"] for g in GOALS]))
               for arm in ("lqr", "not re-targeted", "re-targeted")}
    return {"seed": args.seed, "agent_steps": args.steps, "episodes_per_goal": args.episodes, "train_minutes": train_minutes,
            "goals": [list(g) for g in GOALS], "training_goal": [0.0, 0.0], "model_kwargs": repr(MODEL_KWARGS),
            "results": rows, "training_goal_results": origin, "mean_final_distance": summary,
            "targets": {"re-targeted / lqr <= 2": summary["re-targeted"] / summary["lqr"],
                        "re-targeted / not re-targeted <= 0.25": summary["re-targeted"] / summary["not re-targeted"]}}


def plot(report: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(11, 5))
    colors = plt.cm.tab10(np.arange(len(report["goals"])))
    for arm, ax in zip(("re-targeted", "lqr"), axes):
        for color, goal in zip(colors, report["goals"]):
            for trajectory in report["results"][str(tuple(goal))][arm]["paths"]:
                xy = np.array(trajectory)
                ax.plot(xy[:, 0], xy[:, 1], color=color, alpha=0.7, lw=1)
                ax.plot(xy[0, 0], xy[0, 1], "o", color=color, ms=3)
            ax.plot(*goal, "*", color=color, ms=14, mec="k")
        ax.plot(0, 0, "kx", ms=10, label="training goal")
        ax.set(xlim=(-1.5, 1.5), ylim=(-1.5, 1.5), aspect="equal", title=f"{arm}: 3 episodes per goal (star)")
        ax.legend(loc="lower right")
    fig.suptitle("Point mass from pixels: new goal images, no gradient step")
    fig.tight_layout()
    fig.savefig(path, dpi=110)


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--steps", type=int, default=6000, help="agent steps of training (the learning check's)")
    parser.add_argument("--episodes", type=int, default=20, help="episodes per goal, from the same start seeds")
    parser.add_argument("--trained-goals", type=int, default=2, help="goals that also get a model trained on them")
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--out", type=Path, default=BENCH, help="folder of the JSON and PNG")
    args = parser.parse_args(argv)
    th.set_num_threads(args.threads)
    report = run(args)
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "retargeting_point_mass.json").write_text(json.dumps(report, indent=1))
    plot(report, args.out / "retargeting_point_mass.png")
    print(json.dumps(report["mean_final_distance"]), json.dumps(report["targets"]))


if __name__ == "__main__":
    main()
