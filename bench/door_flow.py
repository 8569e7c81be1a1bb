"""Door flow across door widths, room shapes, crowd sizes and time steps, against the literature and JuPedSim.

Usage::

    python -m bench.door_flow                  # the whole sweep, two processes; about 15 min on two cores
    python -m bench.door_flow --dts 0.05 --agents 100 --widths 1.0
    python -m bench.door_flow --headway-grid   # the crowd preset's headway rule against FD and door flow
    python -m bench.door_flow --grid body_friction=0,3000 body_stiffness=1500,3000   # any Params.crowd fields

The sweep: `sfm.verification.door_room` (a closed room, one door in its top wall, routing on) for every room
of `sfm.verification.ROOMS` and the open wall of `sfm.verification.bottleneck` ("open"), door widths
0.8-2.4 m, 50/100/200 people, dt 0.01/0.05/0.1 s, with `sfm.Params.crowd()`. JuPedSim's collision-free speed
model (`bench.peers.jupedsim_door`) runs the closed rooms at its dt 0.01 s in the same invocation. The
specific flow is measured between the passages at 10 % and 70 % of the crowd; the literature's band for
it is 1.3-1.9 P/(m s) (Seyfried et al. 2009, Kretz et al. 2006).

Writes ``bench/results/door_flow/``: ``table.md``, ``results.json``, ``door_flow.png``; with
``--headway-grid``, ``headway_grid.md`` (``--grid``: ``grid_<fields>.md``).
"""
from __future__ import annotations

import argparse
import itertools
import json
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

from bench._common import RESULTS, machine

WIDTHS = (0.8, 1.0, 1.2, 1.6, 2.0, 2.4)
AGENTS = (50, 100, 200)
DTS = (0.01, 0.05, 0.1)
OUT = RESULTS / "door_flow"
BAND = (1.3, 1.9)


def _ours(job: tuple) -> tuple:
    import sfm
    from sfm.verification import bottleneck, door_room

    (room, width, agents, dt), seed, overrides = job
    params = sfm.Params.crowd(**overrides)
    if room == "open":
        check = bottleneck(params, dt, seed, width, agents=agents, seconds=300.0)
        return job[0], {"flow": check.numbers["flow"], "through": check.numbers["through"]}
    out = door_room(params, dt, seed, room=room, width=width, agents=agents)
    return job[0], {"flow": out["flow"], "through": out["through"]}


def _jupedsim(job: tuple) -> tuple:
    from bench.peers.jupedsim_door import door_flow

    (room, width, agents), seed = job
    out = door_flow(room, width, agents, seed=seed)
    return job[0], {"flow": out["flow"], "through": out["through"]}


def sweep(rooms, widths, agents, dts, jupedsim: bool, workers: int, seed: int = 0, overrides: dict | None = None
          ) -> dict:
    jobs = list(itertools.product(rooms, widths, agents, dts))
    jobs.sort(key=lambda j: -j[2] / j[3])  # the longest first: the two processes end together
    overrides = overrides or {}
    results: dict = {"seed": seed, "overrides": overrides, "ours": {}, "jupedsim": {}}
    t0 = time.perf_counter()
    with ProcessPoolExecutor(workers) as pool:
        for k, (job, out) in enumerate(pool.map(_ours, [(j, seed, overrides) for j in jobs]), 1):
            results["ours"][json.dumps(job)] = out
            print(f"[{k}/{len(jobs)} {time.perf_counter() - t0:.0f} s] ours {job}: {out['flow']:.2f}", flush=True)
        if jupedsim:
            peer_jobs = [(r, w, n) for r, w, n in itertools.product(rooms, widths, agents) if r != "open"]
            for job, out in pool.map(_jupedsim, [(j, seed) for j in peer_jobs]):
                results["jupedsim"][json.dumps(job)] = out
                print(f"JuPedSim {job}: {out['flow']:.2f}", flush=True)
    results["seconds"] = time.perf_counter() - t0
    return results


def table(results: dict, rooms, widths, agents, dts) -> str:
    ours = {tuple(json.loads(k)): v for k, v in results["ours"].items()}
    peer = {tuple(json.loads(k)): v for k, v in results["jupedsim"].items()}
    lines = ["| room | people | dt s | " + " | ".join(f"{w:g} m" for w in widths) + " |",
             "|---|---:|---:|" + "---:|" * len(widths)]
    for room, n, dt in itertools.product(rooms, agents, dts):
        cells = []
        for w in widths:
            r = ours.get((room, w, n, dt))
            if r is None:
                cells.append("")
                continue
            inside = BAND[0] <= r["flow"] <= BAND[1]
            mark = "" if inside else "**"
            cells.append(f"{mark}{r['flow']:.2f}{mark}" + ("" if r["through"] == n else f" ({r['through']} out)"))
        lines.append(f"| {room} | {n} | {dt:g} | " + " | ".join(cells) + " |")
    for room, n in itertools.product(rooms, agents):
        if room == "open" or not peer:
            continue
        cells = [f"{peer[(room, w, n)]['flow']:.2f}" if (room, w, n) in peer else "" for w in widths]
        lines.append(f"| {room} (JuPedSim CFSM) | {n} | 0.01 | " + " | ".join(cells) + " |")
    one = [v["flow"] for k, v in ours.items() if k[1] == 1.0]
    share = np.mean([BAND[0] <= f <= BAND[1] for f in one]) if one else float("nan")
    overrides = results.get("overrides") or {}
    preset = "sfm.Params.crowd(" + ", ".join(f"{k}={v:g}" for k, v in overrides.items()) + ")"
    return (f"Specific flow, P/(m s), ours with `{preset}`; **bold**: outside the literature's "
            f"{BAND[0]}-{BAND[1]}. Machine: {machine()}. Command: `python -m bench.door_flow` "
            f"({results['seconds']:.0f} s; seed {results.get('seed', 0)}).\n\n" + "\n".join(lines) +
            f"\n\n1 m door: {100 * share:.0f} % of {len(one)} runs of ours inside the band.\n")


def picture(results: dict, rooms, widths, out: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ours = {tuple(json.loads(k)): v for k, v in results["ours"].items()}
    peer = {tuple(json.loads(k)): v for k, v in results["jupedsim"].items()}
    fig, ax = plt.subplots(figsize=(7.5, 4.6))
    ax.axhspan(*BAND, color="0.9", label="literature 1.3-1.9")
    for room, color in zip(rooms, ("C0", "C1", "C2", "C3", "C4")):
        v = [ours.get((room, w, 100, 0.05), {}).get("flow", np.nan) for w in widths]
        ax.plot(widths, v, "o-", color=color, label=f"ours, {room}, 100 people, dt 0.05")
        if room != "open" and peer:
            v = [peer.get((room, w, 100), {}).get("flow", np.nan) for w in widths]
            ax.plot(widths, v, "x:", color=color, label=f"JuPedSim CFSM, {room}")
    ax.set_xlabel("door width (m)")
    ax.set_ylabel("specific flow (P / (m s))")
    ax.set_title("Door flow: closed rooms and the open wall", fontsize=10)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=6, ncol=2)
    fig.tight_layout()
    fig.savefig(out / "door_flow.png", dpi=110)
    plt.close(fig)


def _grid_row(job: tuple) -> str:
    import sfm
    from sfm.verification import corridor_speed, door_room, weidmann

    overrides, agents, seed = job
    params = sfm.Params.crowd(**overrides)
    dens = (0.5, 1.0, 1.5, 2.0, 2.5, 3.0)
    v = np.array([corridor_speed(r, params, 0.05) for r in dens])
    rms = float(np.sqrt(np.mean((v - weidmann(dens)) ** 2)))
    flows = [door_room(params, 0.05, seed, room=room, agents=n)["flow"] for n in agents
             for room in ("square", "corner", "wide", "deep")]
    return (" | ".join(f"{x:g}" for x in overrides.values()) + f" | {rms:.3f} | " + " ".join(f"{x:.2f}" for x in v)
            + " | " + " ".join(f"{x:.2f}" for x in flows) + f" | {min(flows):.2f}-{max(flows):.2f} |")


HEADWAY_GRID = {"headway_gap": (0.3, 0.4, 0.45, 0.5), "headway_time": (0.2, 0.3, 0.4)}


def grid(axes: dict, out: Path, workers: int, name: str, agents=(100, 200), seed: int = 0) -> str:
    """Every combination of the `sfm.Params.crowd` overrides in ``axes`` (``{field: values}``) against the
    fundamental diagram and the 1 m door (the four closed rooms with each of ``agents``, start positions of
    ``seed``); writes ``{name}.md``."""
    jobs = [(dict(zip(axes, values)), tuple(agents), seed) for values in itertools.product(*axes.values())]
    with ProcessPoolExecutor(workers) as pool:
        rows = list(pool.map(_grid_row, jobs))
    command = ("--headway-grid" if axes == HEADWAY_GRID else
               "--grid " + " ".join(f"{k}={','.join(f'{v:g}' for v in vs)}" for k, vs in axes.items()))
    command += f" --grid-agents {' '.join(map(str, agents))} --seed {seed}"
    text = (f"The crowd preset (`sfm.Params.crowd()`) with {', '.join(f'`{k}`' for k in axes)} varied, against the "
            "fundamental diagram (periodic corridor, dt 0.05 s) and the 1 m door (dt 0.05 s; square, corner, "
            f"wide, deep rooms with {', then '.join(map(str, agents))} people; seed {seed}). Machine: {machine()}. "
            f"Command: `python -m bench.door_flow {command}`.\n\n"
            "| " + " | ".join(axes) + " | FD RMS m/s | FD speeds at 0.5-3 P/m² | door flows | door range |\n|"
            + "---:|" * len(axes) + "---:|---|---|---|\n" + "\n".join("| " + r for r in rows) + "\n")
    (out / f"{name}.md").write_text(text, encoding="utf-8")
    return text


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--rooms", nargs="+", default=["open", "square", "corner", "wide", "deep"])
    parser.add_argument("--widths", type=float, nargs="+", default=list(WIDTHS))
    parser.add_argument("--agents", type=int, nargs="+", default=list(AGENTS))
    parser.add_argument("--dts", type=float, nargs="+", default=list(DTS))
    parser.add_argument("--no-jupedsim", action="store_true", help="ours only")
    parser.add_argument("--headway-grid", action="store_true", help="the headway rule's grid instead of the sweep")
    parser.add_argument("--grid", nargs="+", metavar="FIELD=V1,V2", help="a grid of Params.crowd overrides instead")
    parser.add_argument("--grid-agents", type=int, nargs="+", default=[100, 200],
                        help="the grid's crowd sizes (default 100 200)")
    parser.add_argument("--set", nargs="+", default=[], metavar="FIELD=V",
                        help="the sweep with these Params.crowd overrides (default none: the preset)")
    parser.add_argument("--workers", type=int, default=2, help="processes (default 2)")
    parser.add_argument("--seed", type=int, default=0, help="the start positions' seed (default 0)")
    parser.add_argument("--out", type=Path, default=OUT)
    args = parser.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    if args.headway_grid:
        print(grid(HEADWAY_GRID, args.out, args.workers, "headway_grid", args.grid_agents, args.seed))
        return
    if args.grid:
        axes = {k: tuple(float(v) for v in vs.split(",")) for k, vs in (a.split("=", 1) for a in args.grid)}
        print(grid(axes, args.out, args.workers, "grid_" + "_".join(axes), args.grid_agents, args.seed))
        return
    overrides = {k: float(v) for k, v in (a.split("=", 1) for a in args.set)}
    results = sweep(args.rooms, args.widths, args.agents, args.dts, not args.no_jupedsim, args.workers, args.seed,
                    overrides)
    (args.out / "results.json").write_text(json.dumps(results, indent=1) + "\n", encoding="utf-8")
    text = table(results, args.rooms, args.widths, args.agents, args.dts)
    (args.out / "table.md").write_text(text, encoding="utf-8")
    picture(results, args.rooms, args.widths, args.out)
    print(text)


if __name__ == "__main__":
    main()
