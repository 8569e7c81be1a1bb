"""``sofgan simulate``: the engine alone, the hall demo (`learned.apps.engine_demo`) or a verification
scenario of the crowd preset (`sfm.verification`)."""
from __future__ import annotations

import argparse
import time


def add_parser(sub) -> argparse.ArgumentParser:
    from sfm.scenes import DT
    from sfm.verification import SCENARIOS  # the engine only (no torch), so --help stays quick

    sim = sub.add_parser("simulate", help="the engine alone: a crowd and a robot crossing a hall with pillars, or "
                                          "a verification scenario of the crowd preset (--scenario)")
    sim.add_argument("--scenario", choices=[*SCENARIOS, "all"],
                     help="run a verification scenario (docs/verification.md) with the crowd preset, print what it "
                          "measured and PASS/FAIL; exit status 1 if one fails")
    sim.add_argument("--dt", type=float, default=DT, help=f"--scenario: time step in s (default: {DT})")
    sim.add_argument("--paper", action="store_true", help="--scenario: the paper's parameters instead of the crowd "
                                                          "preset (to see what the preset changes)")
    sim.add_argument("--out", default="demo_output", help="output folder (default: demo_output)")
    sim.add_argument("--agents", type=int, default=60, help="number of agents (default: 60)")
    sim.add_argument("--seconds", type=float, default=20.0, help="simulated time in s (default: 20)")
    sim.add_argument("--seed", type=int, default=0, help="random seed (default: 0)")
    return sim


def run(args: argparse.Namespace) -> int:
    if args.scenario is None:
        from learned.apps.engine_demo import run_demo

        run_demo(out_dir=args.out, n_agents=args.agents, seconds=args.seconds, seed=args.seed)
        return 0
    import sfm
    from sfm.verification import SCENARIOS

    names = list(SCENARIOS) if args.scenario == "all" else [args.scenario]
    params = sfm.Params() if args.paper else sfm.Params.crowd()
    failed = 0
    for name in names:
        t0 = time.perf_counter()
        check = SCENARIOS[name](params, args.dt, args.seed)
        print(f"{check.line()}  [{time.perf_counter() - t0:.1f} s]", flush=True)
        failed += not check.passed
    return 1 if failed else 0
