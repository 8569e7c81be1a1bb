"""How tracks shorter than 8 observations are best padded (`learned.features.tracks`, ``padding``), measured on ZARA1.

Every ZARA1 test window is rebuilt from the raw frames as a tracked scene (9 frames: the 8 observed and
the one before; everybody present is context), then each window pedestrian keeps only its last ``n``
observations (the other people keep theirs). The pedestrians are predicted with the shipped ZARA1 weights
(20 direct samples, fp32, seed 0) for ``padding="cv"`` and ``"still"``, and scored against the ground truth
(mADE/mFDE, scene mode, SPEC 5). ``n = 8`` is the full history (no padding: both agree).

Usage: ``python -m bench.padding`` (about a minute); writes ``bench/results/padding.md``.
"""
from __future__ import annotations

import time

import numpy as np

from bench._common import RESULTS


def main() -> None:
    import torch

    from learned.features.dataset import load_obstacles, obstacle_paths
    from learned.features.tracks import scene_features
    from learned.protocol.data import load_split
    from learned.protocol.metrics import ade_fde
    from learned.model.options import SamplingOptions
    from learned.runtime.inference import FastGenerator, sample_fast
    from learned.model.batching import Batch
    from learned.runtime.predictor import Predictor

    torch.set_num_threads(1)
    w = load_split("zara1", "test")
    obstacles = load_obstacles(obstacle_paths(w.files, "mask"))[0]
    model = Predictor.from_pretrained("zara1").model
    fast = FastGenerator(model, "fp32")
    table = w.tables[0]
    scenes = []
    for win in range(w.num_windows):
        s0 = int(w.start_index[win])
        frames = [table.at_index(i) for i in range(max(0, s0 - 1), s0 + 8)]
        ids = np.unique(np.concatenate([f[0] for f in frames]))
        pos = np.zeros((len(ids), 9, 2))
        mask = np.zeros((len(ids), 9), bool)
        off = 9 - len(frames)
        for j, (pid, p) in enumerate(frames):
            r = np.searchsorted(ids, pid)
            pos[r, off + j], mask[r, off + j] = p, True
        a, b = w.seq_start_end[win]
        scenes.append((pos, mask, np.isin(ids, w.ped_ids[a:b])))
    rows = []
    t0 = time.perf_counter()
    for n in (2, 3, 4, 6, 8):
        for padding in ("cv", "still"):
            last, trajs, ftrajs = [], [], []
            for pos, mask, tgt in scenes:
                m = mask.copy()
                m[tgt, : 9 - n] = False  # the window's pedestrians keep their last n observations
                sf = scene_features(pos, m, targets=tgt, obstacles=obstacles, padding=padding)
                s = sample_fast(fast, Batch.from_features(sf.features, sf.last_pos), SamplingOptions(20), generator=torch.Generator().manual_seed(0))
                last.append(sf.last_pos)
                trajs.append(s.traj)
                ftrajs.append(s.ftraj)
            last = np.concatenate(last)
            pred = last[None, :, None] + np.concatenate(trajs, 1)
            fpred = last[None, :, None] + np.concatenate(ftrajs, 1)
            rows.append((n, padding, *ade_fde(pred, w.pred, w.seq_start_end), *ade_fde(fpred, w.pred, w.seq_start_end)))
            print(rows[-1], f"{time.perf_counter() - t0:.0f} s", flush=True)
    lines = [
        "Padding of short tracks (`learned.features.tracks`), ZARA1 test set, shipped weights, 20 direct samples, "
        "seed 0;",
        "the window pedestrians keep their last n observations, everybody else keeps the full context.",
        "Command: `python -m bench.padding`. mADE/mFDE in metres, scene mode.",
        "",
        "| observations n | padding | SoFGAN mADE/mFDE | fSoFGAN mADE/mFDE |",
        "|---:|:---|---|---|",
    ]
    for n, padding, a, f, fa, ff in rows:
        lines.append(f"| {n} | {padding} | {a:.3f}/{f:.3f} | {fa:.3f}/{ff:.3f} |")
    RESULTS.mkdir(parents=True, exist_ok=True)
    (RESULTS / "padding.md").write_text("\n".join(lines) + "\n")
    print(f"wrote {RESULTS / 'padding.md'}")


if __name__ == "__main__":
    main()
