"""How many CVAE goal candidates k-means needs (issue 14): accuracy and latency against the candidate count.

Usage::

    python -m bench.candidates                        # both parts, counts 50 .. 2000
    python -m bench.candidates --part accuracy --scenes zara1 --counts 100 1000
    python -m bench.candidates --part latency --reps 20

* **accuracy**: the shipped SoFGAN weights of each scene on that scene's *validation* split (the windows
  its training picked its epoch on; the test sets fill only the results table), 1000 → 20 replaced by
  ``n`` → 20, with the benchmark's k-means mode (`learned.model.options.EVALUATION_KMEANS_MODE`) and the
  model's own sampling (`learned.model.sampling.sample`, float32). Agent- and scene-mode ADE/FDE averaged
  over the scenes, and 20 direct samples as the floor.
* **latency**: `Predictor.predict` with ``sampling="kmeans", n_candidates=n`` on the benchmark room of
  `bench.pipeline` at N = 20 and 100 (2 threads, the shipped ZARA1 weights): p50/p95 over ``reps`` frames.

Writes ``bench/results/candidates.md``, ``.json`` and ``.png`` (both curves against the count).
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

from bench._common import RESULTS, machine

COUNTS = (50, 100, 200, 500, 1000, 2000)
SCENES = ("eth", "hotel", "univ", "zara1", "zara2")
LATENCY_SIZES = (20, 100)


def accuracy(counts, scenes, seed: int, threads: int) -> list[dict]:
    """Validation ADE/FDE per candidate count (and ``"direct"``), per scene and averaged."""
    from dataclasses import replace

    from learned.model.forecast import make_forecast
    from learned.model.options import EVALUATION_OPTIONS
    from learned.protocol.data import load_split
    from learned.protocol.evaluate import evaluate_windows

    rows = []
    windows = {s: load_split(s, "val") for s in scenes}
    for count in [*counts, "direct"]:
        direct = count == "direct"
        options = replace(EVALUATION_OPTIONS, method="direct") if direct else replace(EVALUATION_OPTIONS,
                                                                                       n_candidates=int(count))
        forecast = make_forecast("traj", options=options, threads=threads)
        per_scene = {}
        for s in scenes:
            t0 = time.perf_counter()
            r = evaluate_windows(windows[s], forecast, 20, np.random.default_rng(seed), name="sofgan")
            per_scene[s] = {"agent": [r["agent_mode"]["ade"], r["agent_mode"]["fde"]],
                            "scene": [r["scene_mode"]["ade"], r["scene_mode"]["fde"]],
                            "pedestrians": r["num_pedestrians"], "seconds": time.perf_counter() - t0}
        avg = {m: [float(np.mean([per_scene[s][m][i] for s in scenes])) for i in (0, 1)]
               for m in ("agent", "scene")}
        rows.append({"candidates": count, "scenes": per_scene, "avg": avg})
        print(f"{count!s:>6} candidates: agent {avg['agent'][0]:.3f}/{avg['agent'][1]:.3f}  "
              f"scene {avg['scene'][0]:.3f}/{avg['scene'][1]:.3f}", flush=True)
    return rows


def latency(counts, sizes, reps: int, threads: int) -> list[dict]:
    """p50/p95 ms of a k-means frame per candidate count and number of people."""
    from bench.pipeline import scene_history
    from learned import Predictor

    predictor = Predictor.from_pretrained("zara1", threads=threads)
    predictor.warmup(large_scenes=True)  # the large rows run the parallel kernels: compile them untimed
    rows = []
    for n in sizes:
        history, obstacles = scene_history(n)
        for count in counts:
            predictor.predict(history, obstacles=obstacles, sampling="kmeans", n_candidates=count, seed=0)  # untimed
            ms = []
            for r in range(reps):
                t0 = time.perf_counter()
                predictor.predict(history, obstacles=obstacles, sampling="kmeans", n_candidates=count, seed=1 + r)
                ms.append(1e3 * (time.perf_counter() - t0))
            rows.append({"n": n, "candidates": count, "p50_ms": float(np.percentile(ms, 50)),
                         "p95_ms": float(np.percentile(ms, 95))})
            print(f"N = {n:>4}, {count:>5} candidates: p50 {rows[-1]['p50_ms']:.1f} ms, "
                  f"p95 {rows[-1]['p95_ms']:.1f} ms", flush=True)
    predictor.close()
    return rows


def markdown(acc: list[dict], lat: list[dict], meta: dict) -> str:
    lines = [f"Machine: {meta['machine']}; {meta['date']}. Command: `{meta['command']}`.", ""]
    if acc:
        scenes = list(acc[0]["scenes"])
        lines += [
            "**Accuracy** on the validation splits (shipped SoFGAN weights of each scene, 20 samples, seed "
            f"{meta['seed']}; mean over {', '.join(scenes)}). ADE/FDE in metres.",
            "",
            "| candidates | agent mode ADE/FDE | scene mode ADE/FDE | "
            + " | ".join(f"{s} agent" for s in scenes) + " |",
            "|---:|---|---|" + "---|" * len(scenes),
        ]
        for r in acc:
            cells = [f"{r['scenes'][s]['agent'][0]:.3f}/{r['scenes'][s]['agent'][1]:.3f}" for s in scenes]
            name = "20 direct" if r["candidates"] == "direct" else f"{r['candidates']} → 20"
            lines.append(f"| {name} | {r['avg']['agent'][0]:.3f}/{r['avg']['agent'][1]:.3f} | "
                         f"{r['avg']['scene'][0]:.3f}/{r['avg']['scene'][1]:.3f} | " + " | ".join(cells) + " |")
        lines.append("")
    if lat:
        sizes = sorted({r["n"] for r in lat})
        lines += [
            f"**Latency** of `Predictor.predict(sampling=\"kmeans\", n_candidates=n)`, {meta['threads']} threads, "
            f"shipped ZARA1 weights, benchmark room of `bench.pipeline`, {meta['reps']} frames: p50 / p95 ms.",
            "",
            "| candidates | " + " | ".join(f"N = {n}" for n in sizes) + " |",
            "|---:|" + "---|" * len(sizes),
        ]
        for count in sorted({r["candidates"] for r in lat}):
            cells = [next(f"{r['p50_ms']:.1f} / {r['p95_ms']:.1f}" for r in lat
                          if r["n"] == n and r["candidates"] == count) for n in sizes]
            lines.append(f"| {count} | " + " | ".join(cells) + " |")
        lines.append("")
    return "\n".join(lines)


def _finish(ax, ylabel: str, title: str) -> None:
    """The axes both panels share: candidates on a log x axis, grid, legend."""
    ax.set_xscale("log")
    ax.set_xlabel("CVAE goal candidates clustered into 20")
    ax.set_ylabel(ylabel)
    ax.set_title(title, fontsize=9)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7)


def plot(acc: list[dict], lat: list[dict], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(10, 3.8))
    if acc:
        ax = axes[0]
        rows = [r for r in acc if r["candidates"] != "direct"]
        x = [r["candidates"] for r in rows]
        for mode, style in (("agent", "o-"), ("scene", "s-")):
            for i, what in enumerate(("ADE", "FDE")):
                line, = ax.plot(x, [r["avg"][mode][i] for r in rows], style, ms=4, label=f"{mode} mode {what}",
                                alpha=1.0 if i else 0.6)
                direct = next(r for r in acc if r["candidates"] == "direct")["avg"][mode][i]
                ax.axhline(direct, color=line.get_color(), ls=":", lw=1)
        _finish(ax, "validation error (m); dotted: 20 direct",
                f"Accuracy (mean of the {len(acc[0]['scenes'])} validation splits)")
    if lat:
        ax = axes[1]
        for n in sorted({r["n"] for r in lat}):
            rows = sorted((r for r in lat if r["n"] == n), key=lambda r: r["candidates"])
            line, = ax.plot([r["candidates"] for r in rows], [r["p95_ms"] for r in rows], "o-", ms=4,
                            label=f"N = {n}, p95")
            ax.plot([r["candidates"] for r in rows], [r["p50_ms"] for r in rows], "o:", ms=3, color=line.get_color(),
                    label=f"N = {n}, p50")
        ax.set_yscale("log")
        _finish(ax, "ms per frame", "Latency of Predictor.predict, k-means")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--part", choices=("accuracy", "latency", "both"), default="both")
    parser.add_argument("--counts", type=int, nargs="+", default=list(COUNTS), help="candidate counts")
    parser.add_argument("--scenes", nargs="+", default=list(SCENES), help="validation splits (accuracy)")
    parser.add_argument("--sizes", type=int, nargs="+", default=list(LATENCY_SIZES), help="people (latency)")
    parser.add_argument("--reps", type=int, default=20, help="timed frames per point (latency)")
    parser.add_argument("--threads", type=int, default=2, help="threads (default 2)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path, default=RESULTS, help="output folder (default bench/results)")
    parser.add_argument("--merge", action="store_true",
                        help="keep the other part's rows from an earlier candidates.json in --out")
    parser.add_argument("--replot", action="store_true", help="only rewrite the table and the figure from --out's JSON")
    args = parser.parse_args(argv)
    if args.replot:
        saved = json.loads((args.out / "candidates.json").read_text())
        (args.out / "candidates.md").write_text(markdown(saved["accuracy"], saved["latency"], saved["meta"]) + "\n")
        plot(saved["accuracy"], saved["latency"], args.out / "candidates.png")
        return
    if min(args.counts) < 20:
        parser.error("every count must be at least the 20 centres")
    old = {}
    if args.merge and (args.out / "candidates.json").is_file():
        old = json.loads((args.out / "candidates.json").read_text())
    acc = (accuracy(args.counts, args.scenes, args.seed, args.threads) if args.part != "latency"
           else old.get("accuracy", []))
    lat = (latency(args.counts, args.sizes, args.reps, args.threads) if args.part != "accuracy"
           else old.get("latency", []))
    command = "python -m bench.candidates " + " ".join(sys.argv[1:] if argv is None else argv)
    if old:  # the other part's rows came from this earlier command
        command = f"{old['meta']['command'].strip()}`, then `{command.strip()}"
    meta = {"machine": machine(), "date": time.strftime("%Y-%m-%d"), "seed": args.seed, "threads": args.threads,
            "reps": args.reps, "command": command.strip()}
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "candidates.json").write_text(json.dumps({"meta": meta, "accuracy": acc, "latency": lat}, indent=1))
    text = markdown(acc, lat, meta)
    (args.out / "candidates.md").write_text(text + "\n")
    plot(acc, lat, args.out / "candidates.png")
    print(text)
    print(f"wrote {args.out}/candidates.md, .json and .png")


if __name__ == "__main__":
    main()
