"""The shipped SoFGAN weights (learned/weights/<scene>): one per leave-one-out split, loadable without
knowing how they were trained, trained on their own split, and predicting sensibly on their test windows."""
from __future__ import annotations

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from learned.model.batching import WindowSet
from learned.model.checkpoint import WEIGHTS_ROOT, load_generator, read_generator_header
from learned.model.sampling import sample
from learned.protocol.data import SCENES
from learned.protocol.metrics import ade_fde
from learned.model.options import SamplingOptions


@pytest.mark.parametrize("scene", SCENES)
def test_every_split_has_weights_trained_on_it(scene: str) -> None:
    path = WEIGHTS_ROOT / scene / "generator.safetensors"
    assert path.is_file(), f"no shipped weights for {scene}"
    meta = read_generator_header(path)["metadata"]
    assert meta["scene"] == scene and meta["seed"] == 0
    assert 0 <= meta["epoch"] <= meta["train_config"]["epochs"]  # epoch 0: the untrained path kept
    assert meta["train_config"]["generator"]["goal_input"] == "cvae"  # SoFGAN, not an ablation
    assert (WEIGHTS_ROOT / scene / "log.csv").is_file()


@pytest.mark.parametrize("scene", SCENES)
def test_shipped_weights_predict_their_test_windows(scene: str) -> None:
    torch.set_num_threads(2)
    G = load_generator(WEIGHTS_ROOT / scene)
    data = WindowSet.from_split(scene, "test")
    peds = int(data.seq_start_end[min(60, data.num_windows) - 1, 1])  # the first windows, whole
    part = data.peds(0, peds)
    subset = WindowSet(tensors={k: v[:peds] for k, v in data.tensors.items()},
                       seq_start_end=part.seq_start_end.numpy())
    s = sample(G, subset, SamplingOptions(20, "direct"), generator=torch.Generator().manual_seed(0))
    assert np.isfinite(s.traj).all() and np.isfinite(s.ftraj).all()
    gt = subset.tensors["future"].double().numpy()
    # the best of 20 beats standing still and constant velocity (the last observed step repeated)
    still = np.linalg.norm(gt, axis=-1).mean()
    last = subset.tensors["X_rel"][:, -1].double().numpy()
    cv = np.cumsum(np.repeat(last[:, None], gt.shape[1], axis=1), axis=1)
    cv_ade = np.linalg.norm(cv - gt, axis=-1).mean()
    ade, _ = ade_fde(s.traj, gt, subset.seq_start_end, mode="agent")
    assert ade < cv_ade and ade < still, (scene, ade, cv_ade, still)
    # and the 20 samples differ
    assert np.median(s.traj[:, :, -1].std(0).sum(-1)) > 1e-3
