"""The main job, ``make demo`` / ``sofgan demo``: a test sequence replayed through `OnlinePredictor`.

With no arguments: the shipped ZARA1 weights, ZARA1's test sequence (``crowds_zara01.txt``, 872 frames) fed
one frame at a time at its own rate, 2.5 Hz (frame i at ``t = 0.4 i`` s), with the scene's mask obstacles,
20 direct samples, 2 threads. It prints the latency of every ``update`` (p50 / p95 / max and the frames over
the 100 ms deadline), then scores the predictions the replay made at the last observed frame of every test
window (SPEC 4) against the ground truth: mADE/mFDE in scene and agent mode and %c (SPEC 5), for SoFGAN and
fSoFGAN. Those numbers are the online pipeline's own; they agree with ``sofgan evaluate --model sofgan
--sampling direct`` up to sampling noise because the features are the same (tests/runtime/test_predictor.py).

It writes ``<out>/<scene>_predictions.png`` (four frames: observed tracks, the samples, the ground truth,
over the scene's reference image), ``<out>/<scene>_replay.gif`` (``gif_frames`` consecutive frames of the
busiest stretch, at the data's 2.5 Hz) and ``<out>/summary.json`` (every number printed).
"""
from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np

from learned.protocol.data import DT, load_split
from learned.protocol.metrics import ade_fde, collision_pct

DEADLINE_S = 0.1  # one frame period of real-time prediction on the paper's robot (SPEC 7)


WARM_CACHED_S = 6.0  # s: a warm-up longer than this compiled kernels (a cached one takes 1-3 s)
WARM_FIRST = "compiling the kernels: once after installation, then cached"


def run_replay(
    out_dir: str | Path = "demo_output",
    *,
    scene: str = "zara1",
    weights: str | Path | None = None,
    frames: int | None = None,
    samples: int = 20,
    sampling: str = "direct",
    threads: int = 2,
    precision: str = "auto",
    seed: int = 0,
    gif_frames: int = 60,
    progress: bool = False,
    data_root: str | Path | None = None,
) -> dict:
    """Replay ``scene``'s test sequence through `OnlinePredictor`; print a summary, write the pictures.

    Args:
        out_dir: output folder.
        scene: the test scene (its first test file is replayed).
        weights: a generator file or folder (default: the shipped ``learned/weights/<scene>``).
        frames: replay only the first ``frames`` frames (None: all).
        samples, sampling, threads, precision, seed: of the predictor.
        gif_frames: frames in the GIF (0: no GIF).
        progress: a progress bar.
        data_root: the ETH/UCY folder (default `learned.protocol.data.data_root`).

    Returns:
        The summary (as written to ``summary.json``).
    """
    from learned.protocol.scenes import scene_obstacles
    from learned.runtime.online import OnlinePredictor
    from learned.runtime.predictor import Predictor

    if frames is not None and frames < 1:
        raise ValueError(f"frames must be >= 1, got {frames}")
    windows = load_split(scene, "test", root=data_root)
    table = windows.tables[0]
    n_frames = len(table.frames) if frames is None else min(frames, len(table.frames))
    obstacles = scene_obstacles(scene, "mask")
    kw = dict(threads=threads, precision=precision, obstacles=obstacles)
    predictor = Predictor.from_checkpoint(weights, **kw) if weights is not None else Predictor.from_pretrained(scene, **kw)
    t0 = time.perf_counter()
    predictor.warmup(samplings=(sampling,))  # what this replay runs, nothing else
    warmup_s = time.perf_counter() - t0

    # The frames at which a test window's observation ends (its 8th frame): their predictions are scored.
    own = windows.source == 0
    end_index = windows.start_index + windows.obs_len - 1
    wanted = set(end_index[own & (end_index < n_frames)].tolist())
    online = OnlinePredictor(predictor, samples=samples, sampling=sampling, seed=seed)
    latency = np.empty(n_frames)
    people = np.empty(n_frames, np.int64)
    kept: dict[int, object] = {}
    gif_data: list[tuple] = []
    iterator = range(n_frames)
    if progress:
        from tqdm import tqdm

        iterator = tqdm(iterator, desc=f"replay {scene}", unit="frame")
    t1 = time.perf_counter()
    for i in iterator:
        ids, pos = table.at_index(i)
        detections = dict(zip(ids.tolist(), map(tuple, pos.tolist())))
        a = time.perf_counter()
        result = online.update(DT * i, detections)
        latency[i] = time.perf_counter() - a
        people[i] = len(ids)
        if i in wanted:
            kept[i] = result
        gif_data.append(result)
    replay_s = time.perf_counter() - t1
    predictor.close()

    metrics = _score(windows, kept, n_frames)
    summary = {
        "scene": scene,
        "file": Path(windows.files[0]).name,
        "frames": n_frames,
        "people_per_frame": {"max": int(people.max()), "mean": float(people.mean())},
        "samples": samples,
        "sampling": sampling,
        "decoder": predictor.path,
        "precision": predictor.precision,
        "threads": threads,
        "seed": seed,
        "warmup_s": warmup_s,
        "replay_s": replay_s,
        "latency_ms": {"p50": 1e3 * float(np.percentile(latency, 50)), "p95": 1e3 * float(np.percentile(latency, 95)),
                       "max": 1e3 * float(latency.max()), "mean": 1e3 * float(latency.mean())},
        "deadline_ms": 1e3 * DEADLINE_S,
        "deadline_misses": int((latency > DEADLINE_S).sum()),
        **metrics,
    }
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    t2 = time.perf_counter()
    png = out / f"{scene}_predictions.png"
    draw_frames(scene, table, gif_data, png, n_frames)
    gif = out / f"{scene}_replay.gif"
    if gif_frames > 0:
        draw_gif(scene, table, gif_data, gif, min(gif_frames, n_frames))
    summary["pictures_s"] = time.perf_counter() - t2
    summary["outputs"] = [str(png)] + ([str(gif)] if gif_frames > 0 else [])
    (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n", encoding="utf-8")
    _print(summary, out)
    return summary


def _score(windows, kept: dict, n_frames: int) -> dict:
    """mADE/mFDE (both modes) and %c of the replay's predictions at the end of every test window."""
    own = np.flatnonzero(windows.source == 0)
    end_index = windows.start_index + windows.obs_len - 1
    scored = [w for w in own if end_index[w] < n_frames]
    if not scored:
        return {"windows": 0, "pedestrians": 0}
    preds, fpreds, gts, sizes = [], [], [], []
    for w in scored:
        a, b = windows.seq_start_end[w]
        result = kept[int(end_index[w])]
        cols = [result.index(int(p)) for p in windows.ped_ids[a:b]]  # every complete pedestrian is predicted
        preds.append(result.samples[:, cols])
        fpreds.append(result.force_samples[:, cols])
        gts.append(windows.pred[a:b])
        sizes.append(b - a)
    pred, fpred, gt = np.concatenate(preds, 1), np.concatenate(fpreds, 1), np.concatenate(gts)
    ends = np.cumsum(sizes)
    sse = np.column_stack([ends - np.asarray(sizes), ends])
    out = {"windows": len(scored), "pedestrians": int(ends[-1])}
    for name, p in (("sofgan", pred), ("fsofgan", fpred)):
        s_ade, s_fde = ade_fde(p, gt, sse, "scene")
        a_ade, a_fde = ade_fde(p, gt, sse, "agent")
        out[name] = {"scene_mode": {"ade": s_ade, "fde": s_fde}, "agent_mode": {"ade": a_ade, "fde": a_fde},
                     "collision_pct": collision_pct(p, sse)}
    return out


def _print(s: dict, out: Path) -> None:
    lat = s["latency_ms"]
    lines = [
        f"sofgan demo: {s['scene']} test sequence ({s['file']}, {s['frames']} frames at 2.5 Hz, up to "
        f"{s['people_per_frame']['max']} people per frame, {s['people_per_frame']['mean']:.1f} on average) fed "
        f"frame by frame to OnlinePredictor with the shipped {s['scene']} weights ({s['sampling']} sampling, "
        f"{s['samples']} samples, decoder: {s['decoder']}, {s['precision']}, {s['threads']} threads).",
        f"  warm-up {s['warmup_s']:.1f} s ({WARM_FIRST if s['warmup_s'] > WARM_CACHED_S else 'once per process'}), "
        f"replay {s['replay_s']:.1f} s.",
        f"  latency per frame: p50 {lat['p50']:.1f} ms, p95 {lat['p95']:.1f} ms, max {lat['max']:.1f} ms; "
        f"{s['deadline_misses']} of {s['frames']} frames over the {s['deadline_ms']:.0f} ms deadline.",
    ]
    if s.get("windows"):
        for name, label in (("sofgan", "SoFGAN"), ("fsofgan", "fSoFGAN")):
            m = s[name]
            lines.append(
                f"  {label}: mADE/mFDE {m['scene_mode']['ade']:.3f}/{m['scene_mode']['fde']:.3f} m (scene mode), "
                f"{m['agent_mode']['ade']:.3f}/{m['agent_mode']['fde']:.3f} m (agent mode), %c {m['collision_pct']:.3f}"
                f" over {s['pedestrians']} pedestrian-windows in {s['windows']} windows.")
    else:
        lines.append("  no test window ends within the replayed frames: nothing to score.")
    lines.append(f"  pictures: {', '.join(s['outputs'])}; numbers: {out / 'summary.json'} "
                 f"(pictures took {s['pictures_s']:.1f} s)")
    print("\n".join(lines))


# ------------------------------------------------------------------------------------------------ drawing
def _background(scene: str):
    from PIL import Image

    from learned.protocol.scenes import read_homography, scene_dir

    with Image.open(scene_dir(scene) / "reference.png") as img:
        return np.asarray(img.convert("RGB")), read_homography(scene)


def _history(table, i: int, ids: np.ndarray, steps: int = 8) -> dict:
    """The last ``steps`` positions of each of ``ids`` up to frame index i: {id: [n, 2]}."""
    out: dict = {int(p): [] for p in ids}
    for j in range(max(0, i - steps + 1), i + 1):
        pid, pos = table.at_index(j)
        for p, x in zip(pid.tolist(), pos):
            if p in out:
                out[p].append(x)
    return {p: np.array(v) for p, v in out.items() if v}


def _future(table, i: int, ids, steps: int = 12) -> dict:
    out: dict = {int(p): [] for p in ids}
    for j in range(i + 1, min(len(table.frames), i + steps + 1)):
        pid, pos = table.at_index(j)
        for p, x in zip(pid.tolist(), pos):
            if p in out:
                out[p].append(x)
    return {p: np.array(v) for p, v in out.items() if v}


def _draw(ax, scene_img, H, table, i: int, result, *, legend: bool) -> None:
    from matplotlib import colormaps
    from matplotlib.collections import LineCollection

    from learned.apps.scene_pictures import world_to_pixel

    h, w = scene_img.shape[:2]
    ax.imshow(scene_img, extent=(-0.5, w - 0.5, h - 0.5, -0.5))
    ax.set_xlim(-0.5, w - 0.5)
    ax.set_ylim(h - 0.5, -0.5)
    ax.axis("off")
    if result is None:
        return
    cmap = colormaps["tab10"]
    segs, colours = [], []
    for n, pid in enumerate(result.ids):
        c = cmap(n % 10)
        for s in result.samples[:, n]:
            segs.append(world_to_pixel(H, np.vstack([result.last_positions[n], s])))
            colours.append((*c[:3], 0.35))
    ax.add_collection(LineCollection(segs, colors=colours, linewidths=0.8))
    hist = _history(table, i, table.at_index(i)[0])
    fut = _future(table, i, result.ids)
    for n, pid in enumerate(result.ids):
        c = cmap(n % 10)
        if pid in hist:
            px = world_to_pixel(H, hist[pid])
            ax.plot(px[:, 0], px[:, 1], "-", color=c, lw=2.2)
        if pid in fut:
            px = world_to_pixel(H, np.vstack([result.last_positions[n], fut[pid]]))
            ax.plot(px[:, 0], px[:, 1], "--", color="white", lw=1.2)
    for pid, track in hist.items():
        if pid not in result:  # seen, too short to predict: context only
            px = world_to_pixel(H, track)
            ax.plot(px[:, 0], px[:, 1], "-", color="0.8", lw=1.5)
    if len(result):  # where everybody is now (the people in the photograph are not the tracked ones)
        now = world_to_pixel(H, result.last_positions)
        ax.scatter(now[:, 0], now[:, 1], s=22, c=[cmap(n % 10) for n in range(len(result))], edgecolors="white",
                   linewidths=0.8, zorder=5)
    ax.text(8, 20, f"t = {result.time:.1f} s: {len(result)} predicted, {result.k} samples each",
            color="white", fontsize=8, bbox=dict(facecolor="black", alpha=0.6, lw=0))
    if legend:
        ax.text(8, h - 14, "dot: now; thick: observed 3.2 s; thin: 20 predicted 4.8 s; dashed white: what happened "
                "(the photograph is one frame of the video, not this instant)",
                color="white", fontsize=7, bbox=dict(facecolor="black", alpha=0.6, lw=0))


def draw_frames(scene: str, table, results: list, path: Path, n_frames: int, panels: int = 4) -> None:
    """Four frames of the replay (the busiest, spread over the sequence) in one PNG."""
    from matplotlib.figure import Figure  # not pyplot: no backend chosen for the whole process

    img, H = _background(scene)
    counts = np.array([len(r) if r is not None else 0 for r in results[:n_frames]])
    chosen = []
    for part in np.array_split(np.arange(n_frames), panels):
        if len(part):
            chosen.append(int(part[np.argmax(counts[part])]))
    rows = 2 if len(chosen) > 2 else 1
    cols = int(np.ceil(len(chosen) / rows))
    h, w = img.shape[:2]
    fig = Figure(figsize=(cols * w / 100, rows * h / 100), dpi=100)
    axes = fig.subplots(rows, cols, squeeze=False)
    for ax in axes.ravel():
        ax.axis("off")
    for k, (ax, i) in enumerate(zip(axes.ravel(), chosen)):
        _draw(ax, img, H, table, i, results[i], legend=k == 0)
    fig.subplots_adjust(0, 0, 1, 1, 0.01, 0.01)
    fig.savefig(path, dpi=100)


def draw_gif(scene: str, table, results: list, path: Path, n: int, scale: float = 0.6) -> None:
    """``n`` consecutive frames of the replay, the busiest stretch, as an animated GIF at 2.5 Hz."""
    from matplotlib.animation import PillowWriter
    from matplotlib.figure import Figure

    img, H = _background(scene)
    counts = np.array([len(r) if r is not None else 0 for r in results], dtype=float)
    busiest = np.convolve(counts, np.ones(n), mode="valid")
    start = int(np.argmax(busiest)) if len(busiest) else 0
    h, w = img.shape[:2]
    fig = Figure(figsize=(scale * w / 100, scale * h / 100), dpi=100)
    ax = fig.add_axes((0, 0, 1, 1))
    writer = PillowWriter(fps=1.0 / DT)
    with writer.saving(fig, str(path), dpi=100):
        for i in range(start, start + n):
            ax.clear()
            _draw(ax, img, H, table, i, results[i], legend=False)
            writer.grab_frame()
