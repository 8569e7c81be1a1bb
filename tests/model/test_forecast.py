"""The evaluation's trained models (learned/model/forecast.py): a generator as a forecast function of
`learned.protocol.evaluate`, on a real test split."""
from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from learned.model.checkpoint import save_generator
from learned.model.forecast import make_forecast
from learned.model.models import MODELS
from learned.model.networks import CVAEConfig, Generator, GeneratorConfig, config_dict
from learned.model.options import EVALUATION_OPTIONS
from learned.protocol.data import load_split
from learned.protocol.evaluate import evaluate_windows

DIRECT = replace(EVALUATION_OPTIONS, method="direct")
SMALL = GeneratorConfig(cvae=CVAEConfig(decoder_dims=(32, 16, 32)))


def test_predictor_on_a_real_test_split(tmp_path: Path) -> None:
    torch.manual_seed(0)
    G = Generator(**config_dict(SMALL)).eval()
    save_generator(tmp_path / "eth", G, {"obstacles": "mask"})
    w = load_split("eth", "test")
    predict = make_forecast("traj", weights=tmp_path, options=DIRECT)
    pred = predict(w, 20, np.random.default_rng(0))
    assert pred.shape == (20, w.num_peds, 12, 2)
    # absolute positions: an untrained generator still starts near the last observed position
    assert np.median(np.linalg.norm(pred[:, :, 0] - np.asarray(w.obs)[None, :, -1], axis=-1)) < 2.0
    assert {"sofgan", "fsofgan"} <= set(MODELS)
    r = evaluate_windows(w, make_forecast("ftraj", weights=tmp_path, options=DIRECT), 20, np.random.default_rng(0))
    assert r["num_pedestrians"] == 364 and np.isfinite(r["scene_mode"]["ade"])
    with pytest.raises(ValueError, match="no SoFGAN weights"):
        make_forecast(weights=tmp_path / "nowhere")(w, 20, np.random.default_rng(0))
