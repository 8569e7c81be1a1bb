"""PPO (stable-baselines3) learning CrowdNav's circle crossing, against the two scripted robots.

Trains ``MultiInputPolicy`` PPO on ``sofgan/CircleCrossing-v0`` (holonomic, box actions, 5 visible humans,
CrowdNav's reward plus ``--progress`` × the metres of approach to the goal per step: with CrowdNav's sparse
reward alone, ``--progress 0``, PPO from scratch learns to stand still) and, every ``--eval-every`` steps, runs the deterministic policy on the same
``--episodes`` evaluation episodes (seeds 10 000 on) as `learned.envs.policies.social_force` and
`learned.envs.policies.cautious`; it writes the success, collision and time-out rates, time to goal and
personal-space intrusions to ``bench/results/envs_ppo/<tag>.json`` and the learning curve to
``<tag>.png`` (tag: ``progress_<p>``, or ``sparse`` for 0). The checkpoint goes beside them: a rerun resumes
from it.

    python -m bench.envs_ppo [--steps 200000] [--eval-every 20000] [--episodes 100] [--progress 0.25]
"""
from __future__ import annotations

import argparse
import json
import os
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")  # before torch loads: one thread trains a small MLP fastest

import numpy as np  # noqa: E402

from bench._common import RESULTS, machine  # noqa: E402

OUT = RESULTS / "envs_ppo"
ENV_ID = "sofgan/CircleCrossing-v0"
EVAL_SEED = 10_000


def evaluate(policy, episodes: int) -> dict:
    """The first episode of each of ``episodes`` seeded environments under ``policy(obs) -> actions``."""
    from learned.envs.vector import CrowdNavVectorEnv

    vec = CrowdNavVectorEnv(episodes, scenario="circle_crossing")
    obs, _ = vec.reset(seed=EVAL_SEED)
    done = np.zeros(episodes, bool)
    final: dict[str, np.ndarray] = {}
    while not done.all():
        obs, _, term, trunc, info = vec.step(policy(obs))
        ended = (term | trunc) & ~done
        for k, v in info.items():
            if not k.startswith("_"):
                final.setdefault(k, np.zeros(episodes, dtype=np.asarray(v).dtype))[ended] = np.asarray(v)[ended]
        done |= ended
    success = final["success"]
    return {
        "success": float(success.mean()), "collision": float(final["collision"].mean()),
        "timeout": float(final["timeout"].mean()),
        "time_to_goal_s": float(np.nanmean(final["time_to_goal"])) if success.any() else None,
        "intrusion_fraction": float(final["intrusion_fraction"].mean()),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--steps", type=int, default=200_000)
    ap.add_argument("--eval-every", type=int, default=20_000)
    ap.add_argument("--progress", type=float, default=0.25, help="reward per m of approach to the goal")
    ap.add_argument("--episodes", type=int, default=100)
    ap.add_argument("--envs", type=int, default=8, help="training environments (SB3 DummyVecEnv)")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()

    import gymnasium
    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.env_util import make_vec_env

    from learned.envs import Reward, policies

    torch.set_num_threads(1)
    OUT.mkdir(parents=True, exist_ok=True)
    tag = f"progress_{args.progress:g}" if args.progress else "sparse"
    curve_path = OUT / f"{tag}.json"
    curve = json.loads(curve_path.read_text()) if curve_path.is_file() else {"ppo": [], "baselines": {}}
    curve["reward"] = {"crowdnav": True, "progress": args.progress}
    if not curve["baselines"]:
        curve["baselines"] = {"social_force": evaluate(policies.social_force, args.episodes),
                              "cautious": evaluate(policies.cautious, args.episodes)}
    reward = Reward(progress=args.progress)
    venv = make_vec_env(lambda: gymnasium.make(ENV_ID, reward=reward), n_envs=args.envs, seed=args.seed)
    done_steps = curve["ppo"][-1]["steps"] if curve["ppo"] else 0
    checkpoint = OUT / f"{tag}.zip"
    if done_steps and checkpoint.is_file():
        model = PPO.load(checkpoint, env=venv, device="cpu")
    else:
        model, done_steps, curve["ppo"] = PPO("MultiInputPolicy", venv, seed=args.seed, device="cpu", verbose=0), 0, []

    def ppo_policy(obs):
        return model.predict(obs, deterministic=True)[0]

    start = time.perf_counter()
    if not curve["ppo"]:
        curve["ppo"].append({"steps": 0, **evaluate(ppo_policy, args.episodes)})
    while done_steps < args.steps:
        model.learn(args.eval_every, reset_num_timesteps=False, progress_bar=False)
        done_steps += args.eval_every
        row = {"steps": done_steps, **evaluate(ppo_policy, args.episodes)}
        curve["ppo"].append(row)
        model.save(checkpoint)
        curve["machine"] = machine()
        curve["train_seconds"] = curve.get("train_seconds", 0.0) + time.perf_counter() - start
        start = time.perf_counter()
        curve_path.write_text(json.dumps(curve, indent=1))
        print(f"{done_steps:>8d} steps: success {row['success']:.2f}, collision {row['collision']:.2f}, "
              f"timeout {row['timeout']:.2f}", flush=True)
    curve_path.write_text(json.dumps(curve, indent=1))
    _picture(curve, OUT / f"{tag}.png")


def _picture(curve: dict, path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    steps = [r["steps"] for r in curve["ppo"]]
    fig, ax = plt.subplots(figsize=(7, 4))
    ax.plot(steps, [r["success"] for r in curve["ppo"]], "o-", color="tab:red", label="PPO success")
    ax.plot(steps, [r["collision"] for r in curve["ppo"]], "o--", color="tab:red", alpha=0.5, label="PPO collision")
    for (name, row), color in zip(curve["baselines"].items(), ("tab:blue", "tab:green")):
        ax.axhline(row["success"], color=color, label=f"{name.replace('_', ' ')} robot: success")
        ax.axhline(row["collision"], color=color, linestyle="--", alpha=0.5, label=f"{name.replace('_', ' ')}: collision")
    ax.set_xlabel("PPO environment steps")
    ax.set_ylabel("rate over the evaluation episodes")
    ax.set_ylim(-0.02, 1.02)
    shaping = curve["reward"]["progress"]
    ax.set_title(f"CircleCrossing-v0 (5 humans, holonomic): PPO against scripted robots\n"
                 f"CrowdNav's reward{f' + {shaping:g} per m of progress' if shaping else ''}", fontsize=10)
    ax.legend(fontsize=7, loc="center right")
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)


if __name__ == "__main__":
    main()
