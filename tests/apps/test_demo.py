"""The main job (``sofgan demo``: ZARA1 replayed through the online predictor) and the engine demo
(``sofgan simulate``) run end to end and report what happened."""
from __future__ import annotations

import json

import numpy as np
import pytest

from learned.cli import main


def test_engine_demo_writes_its_picture_and_moves_the_crowd(tmp_path, capsys):
    assert main(["simulate", "--out", str(tmp_path), "--agents", "20", "--seconds", "6"]) == 0
    png = tmp_path / "trajectories.png"
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 10_000
    out = capsys.readouterr().out
    assert "20 people and 1 robot" in out and "120 steps" in out


def test_demo_replays_zara1_and_scores_its_windows(tmp_path, capsys):
    pytest.importorskip("torch")
    from PIL import Image

    from learned.protocol.data import load_split

    frames = 40
    assert main(["demo", "--out", str(tmp_path), "--frames", str(frames), "--gif-frames", "6", "--threads", "1"]) == 0
    out = capsys.readouterr().out
    s = json.loads((tmp_path / "summary.json").read_text())
    # The windows whose 8 observed frames lie within the replayed ones, counted from the data itself.
    w = load_split("zara1", "test")
    done = w.start_index + 7 < frames
    assert s["frames"] == frames and s["windows"] == int(done.sum())
    assert s["pedestrians"] == int(np.diff(w.seq_start_end[done], axis=1).sum())
    lat = s["latency_ms"]
    assert 0 < lat["p50"] <= lat["p95"] <= lat["max"] and 0 <= s["deadline_misses"] <= frames
    # Best-of-20 beats standing still on the same windows (a physical sanity check of the predictions).
    gt = w.pred[np.repeat(done, np.diff(w.seq_start_end, axis=1)[:, 0])]
    last = w.obs[np.repeat(done, np.diff(w.seq_start_end, axis=1)[:, 0]), -1]
    still_ade = np.linalg.norm(gt - last[:, None], axis=-1).mean()
    assert 0 < s["sofgan"]["agent_mode"]["ade"] < 0.8 * still_ade
    assert s["sofgan"]["agent_mode"]["ade"] <= s["sofgan"]["scene_mode"]["ade"]
    assert "p50" in out and "deadline" in out and "mADE/mFDE" in out
    png = tmp_path / "zara1_predictions.png"
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    with Image.open(png) as img:
        assert img.size == (1440, 1152)  # 2 x 2 panels of the 720 x 576 reference image
    with Image.open(tmp_path / "zara1_replay.gif") as gif:
        assert gif.n_frames == 6 and gif.info["duration"] == 400


def test_demo_rejects_bad_options(capsys):
    assert main(["demo", "--frames", "0"]) == 2
    assert "frames must be >= 1" in capsys.readouterr().err
