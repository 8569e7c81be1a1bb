"""What the bfloat16 path costs in accuracy (issue 5: within 0.005 m of float32 on the test sets).

For each test set, the same samples are drawn (same seed: the same latents and noise) through the fast path
in float32 and in bfloat16 (`learned.runtime.inference`), and both are scored (mADE/mFDE, scene mode, SPEC 5) for
SoFGAN and fSoFGAN. ``direct`` compares like with like: only the arithmetic differs. ``kmeans`` re-clusters
1000 goals whose last bits differ, so a few clusters come out differently; it is compared over several seeds.
The weights are the shipped ZARA1 ones on every scene (only ZARA1 is trained so far: on the other scenes this
measures the arithmetic, not the model).

Usage: ``python -m bench.precision [--scenes zara1 eth ...] [--seeds 3]`` (minutes; k-means is run on ZARA1
only); writes ``bench/results/precision.md``.
"""
from __future__ import annotations

import argparse
import time

import numpy as np

from bench._common import RESULTS


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--scenes", nargs="+", default=["zara1", "eth", "hotel", "zara2", "univ"])
    parser.add_argument("--seeds", type=int, default=3, help="seeds per configuration (default 3)")
    parser.add_argument("--kmeans-scenes", nargs="*", default=["zara1"])
    args = parser.parse_args(argv)

    import torch

    from learned.model.batching import WindowSet
    from learned.protocol.metrics import ade_fde
    from learned.model.options import SamplingOptions
    from learned.runtime.inference import FastGenerator, bf16_native, sample_fast
    from learned.runtime.predictor import Predictor

    if not bf16_native():
        print("this CPU has no native bfloat16: nothing to compare (the predictor uses float32 here)")
        return
    torch.set_num_threads(1)  # OpenMP teams on a shared machine are slow (docs/predictor.md, Threads)
    model = Predictor.from_pretrained("zara1").model
    paths = {p: FastGenerator(model, p) for p in ("fp32", "bf16")}
    rows = []
    for scene in args.scenes:
        data = WindowSet.from_split(scene, "test")
        from learned.protocol.data import load_split

        w = load_split(scene, "test")
        batch = data.peds(0, data.num_peds)
        last = data.tensors["last_pos"].numpy()[None, :, None]
        for method in ("direct", "kmeans"):
            if method == "kmeans" and scene not in args.kmeans_scenes:
                continue
            res = {p: [] for p in paths}
            for seed in range(args.seeds):
                for p, fast in paths.items():
                    t = time.perf_counter()
                    s = sample_fast(fast, batch, SamplingOptions(20, method),
                                    generator=torch.Generator().manual_seed(seed))
                    res[p].append(ade_fde(last + s.traj, w.pred, w.seq_start_end)
                                  + ade_fde(last + s.ftraj, w.pred, w.seq_start_end))
                    print(scene, method, seed, p, np.round(res[p][-1], 4), f"{time.perf_counter() - t:.1f} s", flush=True)
            a, b = np.array(res["fp32"]), np.array(res["bf16"])
            rows.append((scene, method, data.num_peds, a.mean(0), b.mean(0), np.abs(b - a).max(0)))
    lines = [
        "bfloat16 against float32 (`python -m bench.precision`), shipped ZARA1 weights, 20 samples, "
        f"seeds 0..{args.seeds - 1}, the same draws in both.",
        "mADE/mFDE in metres, scene mode, mean over the seeds; 'largest |difference|' is over the seeds, per seed.",
        "",
        "| test set | sampling | pedestrians | SoFGAN fp32 | SoFGAN bf16 | fSoFGAN fp32 | fSoFGAN bf16 | largest per-seed difference (ADE, FDE, fADE, fFDE) |",
        "|---|---|---:|---|---|---|---|---|",
    ]
    for scene, method, n, a, b, d in rows:
        lines.append(f"| {scene} | {method} | {n} | {a[0]:.4f}/{a[1]:.4f} | {b[0]:.4f}/{b[1]:.4f} | "
                     f"{a[2]:.4f}/{a[3]:.4f} | {b[2]:.4f}/{b[3]:.4f} | {', '.join(f'{x:.4f}' for x in d)} |")
    RESULTS.mkdir(parents=True, exist_ok=True)
    (RESULTS / "precision.md").write_text("\n".join(lines) + "\n")
    print(f"wrote {RESULTS / 'precision.md'}")


if __name__ == "__main__":
    main()
