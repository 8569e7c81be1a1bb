"""``python -m bench.peers``: a quick markdown table of every peer's ms per step."""

from __future__ import annotations

import argparse

from bench.peers import PEERS, run_all
from bench.peers._base import DEFAULT_DT, DEFAULT_WARMUP
from sfm.benchmark_room import counterflow_scene


def main(argv: list[str] | None = None) -> None:
    """Print a markdown table of ms per step for each peer, N and obstacle variant."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, nargs="+", default=[10, 100, 1000, 10000])
    ap.add_argument("--steps", type=int, default=20)
    ap.add_argument("--warmup", type=int, default=DEFAULT_WARMUP)
    ap.add_argument("--dt", type=float, default=DEFAULT_DT)
    ap.add_argument("--peers", nargs="+", choices=list(PEERS), default=list(PEERS))
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)

    print("| peer | version | N | obstacles | ms/step | steps | setup s | cpu/wall | extra |")
    print("|---|---|---:|---|---:|---:|---:|---:|---|")
    for n in args.n:
        for obstacles in (False, True):
            scene = counterflow_scene(n, obstacles=obstacles, seed=args.seed)
            for r in run_all(scene, args.steps, args.dt, warmup=args.warmup, peers=args.peers):
                setup = "" if r.setup_s is None else f"{r.setup_s:.3f}"
                cpu = r.extra.get("cpu_per_wall")
                cpu_s = "" if cpu is None else f"{cpu:.2f}"
                extra = ", ".join(f"{k}={v:.3g}" for k, v in r.extra.items() if k != "cpu_per_wall")
                print(
                    f"| {r.name} | {r.version or '-'} | {n} | {'yes' if obstacles else 'no'} | "
                    f"{r.summary()} | {r.steps} | {setup} | {cpu_s} | {extra} |",
                    flush=True,
                )


if __name__ == "__main__":
    main()
