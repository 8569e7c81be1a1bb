"""Environment steps per second: our crowd-navigation environments and a peer, in one run.

Rows (random actions drawn beforehand, ``--seconds`` of stepping after a warm-up episode; an episode that ends
is reset inside the timed loop, as training does):

* ``sofgan/CircleCrossing-v0`` through ``gymnasium.make`` (with Gymnasium's wrappers): 1 env × 5 humans;
* ``sofgan/Univ-v0`` (the UNIV scene and its map, recorded walks): 1 env × 100 humans;
* the native vector env (`learned.envs.vector.CrowdNavVectorEnv`): 64 envs × 10 humans (circle crossing),
  counted as env-steps (64 per call);
* the same with SoFGAN's predictions in the observation (``predictions=20``: 20 samples of every observed
  person, the shipped ZARA1 weights, the predictor fed every step): 1 × 5 and 8 × 10;
* the peer: navground's Gymnasium environment (``navground_learning``, PyPI) on its ``Cross`` scenario
  (agents crossing between way-points, one of them learning, its default ``HL`` behaviour, time step 0.1 s)
  with 6 and 101 agents, and SocNavGym and robot_sf where they run (robot_sf is not on PyPI; SocNavGym's
  wheel ships no configuration, which its constructor requires).

With ``--repeats R`` the rows run R times in turn (all rows, then all again), and each is reported as the median
of its runs with the smallest and the largest: this project's VMs drift by up to 2x within minutes, and a
row timed once reports the phase it fell in. Each run also records `bench._common.speed_check_ms` (a fixed
Python loop, ms) before and after, so that a reader can tell a slow phase from a slow environment.

It writes ``bench/results/envs.json`` and ``bench/results/envs.md`` with the machine and thread count.

    python -m bench.envs [--seconds 5] [--threads 2] [--repeats 3]
"""
from __future__ import annotations

import argparse
import json
import os
import time

import statistics

from bench._common import RESULTS, machine, speed_check_ms

THREADS_DEFAULT = 2


def _rate(step, reset, seconds: float, per_call: int = 1) -> dict:
    check_before = speed_check_ms()
    reset()
    for _ in range(20):
        step()
    n = 0
    start = time.perf_counter()
    while time.perf_counter() - start < seconds:
        step()
        n += 1
    wall = time.perf_counter() - start
    return {"steps_per_s": n * per_call / wall, "calls": n, "seconds": wall,
            "speed_check_ms": [round(check_before, 2), round(speed_check_ms(), 2)]}


def _single(env_id: str, seconds: float, **kwargs) -> dict:
    import gymnasium
    import numpy as np

    env = gymnasium.make(env_id, **kwargs)
    actions = np.random.default_rng(0).uniform(-1, 1, (100_000, 2)).astype(np.float32)
    count = [0]

    def step():
        _, _, term, trunc, _ = env.step(actions[count[0] % len(actions)])
        count[0] += 1
        if term or trunc:
            env.reset()

    return _rate(step, lambda: env.reset(seed=0), seconds)


def _vector(num_envs: int, seconds: float, **kwargs) -> dict:
    import numpy as np

    from learned.envs.vector import CrowdNavVectorEnv

    vec = CrowdNavVectorEnv(num_envs, **kwargs)
    actions = np.random.default_rng(0).uniform(-1, 1, (1000, num_envs, 2)).astype(np.float32)
    count = [0]

    def step():
        vec.step(actions[count[0] % len(actions)])
        count[0] += 1

    return _rate(step, lambda: vec.reset(seed=0), seconds, per_call=num_envs)


def _navground(agents: int, seconds: float) -> dict | None:
    try:
        from navground import sim
        from navground.learning import ControlActionConfig, DefaultObservationConfig
        from navground.learning.rewards import SocialReward
    except ImportError:
        return None
    import gymnasium

    scenario = sim.load_scenario(f"""
type: Cross
agent_margin: 0.1
side: {4 if agents < 30 else 12}
target_margin: 0.1
tolerance: 0.5
groups:
  -
    type: thymio
    number: {agents}
    radius: 0.1
    control_period: 0.1
    speed_tolerance: 0.02
    kinematics:
      type: 2WDiff
      wheel_axis: 0.094
      max_speed: 0.12
    behavior:
      type: HL
      optimal_speed: 0.12
      horizon: 5.0
      tau: 0.25
      eta: 0.5
      safety_margin: 0.1
    state_estimation:
      type: Bounded
      range: 5.0
""")
    sensor = sim.load_state_estimation("type: Discs\nnumber: 5\nrange: 5.0\nmax_speed: 0.12\nmax_radius: 0.1\n")
    env = gymnasium.make("navground", scenario=scenario, sensor=sensor,
                         action=ControlActionConfig(use_acceleration_action=False),
                         observation=DefaultObservationConfig(flat=True, include_target_direction=True,
                                                              include_target_distance=True),
                         reward=SocialReward(), time_step=0.1)
    env.action_space.seed(0)

    def step():
        _, _, term, trunc, _ = env.step(env.action_space.sample())
        if term or trunc:
            env.reset()

    return _rate(step, lambda: env.reset(seed=0), seconds)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seconds", type=float, default=5.0)
    ap.add_argument("--threads", type=int, default=THREADS_DEFAULT, help="Numba threads (set before it loads)")
    ap.add_argument("--no-predictions", action="store_true", help="skip the rows with the predictor")
    ap.add_argument("--repeats", type=int, default=1, help="runs of every row, in turn (median reported)")
    args = ap.parse_args()
    os.environ["NUMBA_NUM_THREADS"] = str(args.threads)  # this process's own: before Numba loads
    os.environ.setdefault("OMP_NUM_THREADS", str(args.threads))

    import learned.envs  # noqa: F401  (registers the ids)

    s = args.seconds
    runs = {
        "sofgan 1 env x 5 humans": lambda: _single("sofgan/CircleCrossing-v0", s),
        "sofgan 1 env x 100 humans (UNIV)": lambda: _single("sofgan/Univ-v0", s, humans=100),
        "sofgan 64 envs x 10 humans (vector)": lambda: _vector(64, s, humans=10),
    }
    if not args.no_predictions:
        runs["sofgan 1 env x 5 humans + predictions"] = lambda: _single("sofgan/CircleCrossing-v0", s, predictions=20)
        runs["sofgan 8 envs x 10 humans + predictions (vector)"] = lambda: _vector(8, s, humans=10, predictions=20)
    for agents in (6, 101):
        runs[f"navground Cross, {agents} agents"] = lambda agents=agents: _navground(agents, s)
    timed: dict[str, list] = {name: [] for name in runs}
    for _ in range(args.repeats):
        for name, run in runs.items():
            row = run()
            if row is not None:
                timed[name].append(row)
    rows = {name: {"steps_per_s": statistics.median(r["steps_per_s"] for r in each),
                   "min": min(r["steps_per_s"] for r in each), "max": max(r["steps_per_s"] for r in each),
                   "speed_check_ms": [min(min(r["speed_check_ms"]) for r in each),
                                      max(max(r["speed_check_ms"]) for r in each)],
                   "runs": each}
            for name, each in timed.items() if each}
    result = {"machine": machine(), "threads": args.threads, "seconds_per_row": s, "repeats": args.repeats,
              "rows": rows,
              "not_run": {"robot_sf": "not on PyPI",
                          "socnavgym 0.1.1": "its constructor requires a config file the PyPI wheel does not ship"}}
    (RESULTS / "envs.json").write_text(json.dumps(result, indent=1))
    lines = [f"# Environment steps per second\n\n{result['machine']}; {args.threads} threads; "
             f"`python -m bench.envs --seconds {s:g} --threads {args.threads} --repeats {args.repeats}` "
             f"(median of the runs, their range, and the speed check before and after them: ms of a fixed "
             f"Python loop)\n",
             "| environment | steps/s | runs' range | speed check ms |", "|---|---:|---:|---:|"]
    lines += [f"| {name} | {row['steps_per_s']:,.0f} | {row['min']:,.0f}-{row['max']:,.0f} | "
              f"{row['speed_check_ms'][0]:.1f}-{row['speed_check_ms'][1]:.1f} |" for name, row in rows.items()]
    lines += ["", *(f"* {k}: {v}" for k, v in result["not_run"].items())]
    (RESULTS / "envs.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
