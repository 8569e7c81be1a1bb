"""The narrower CVAE goal decoder θ_d′ (learned/model/goal_distill.py): fitted to θ_d, stored, attached on load,
and decoded by the evaluation's prior and the predictor's fast path alike."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from learned.model.checkpoint import load_generator, save_generator
from learned.model.goal_distill import (
    GOAL_DECODER_FILE,
    DistillConfig,
    distill,
    load_goal_decoder,
    run_layers,
    save_goal_decoder,
)
from learned.model.networks import CVAEConfig, Generator, GeneratorConfig, config_dict
from learned.runtime.inference import FastGenerator
from tests.learned_fixtures import synthetic_set


def _generator() -> Generator:
    torch.manual_seed(0)
    return Generator(**config_dict(GeneratorConfig(cvae=CVAEConfig(decoder_dims=(32, 32))))).eval()


def _observations(G: Generator) -> torch.Tensor:
    data = synthetic_set([4, 3, 5, 2], seed=1)
    with torch.no_grad():
        return G.cvae.observation(data.peds(0, data.num_peds).X_r)


def test_distilled_decoder_reproduces_theta_d_and_fits_better_with_more_steps() -> None:
    G = _generator()
    obs = _observations(G)
    short, r_short = distill(G.cvae, obs, DistillConfig(width=32, steps=20, batch=512, pool=1 << 14),
                             progress=False)
    long, r_long = distill(G.cvae, obs, DistillConfig(width=32, steps=1500, batch=512, pool=1 << 16),
                           progress=False)
    # θ_d's own outputs for these inputs, against which the error is measured
    teacher = G.cvae._folded_decoder(torch.float32, full=True)
    x = torch.cat([obs, torch.randn(len(obs), G.cvae.config.latent_dim, generator=torch.Generator().manual_seed(5))], 1)
    with torch.no_grad():
        spread = float((run_layers(teacher, x) - run_layers(teacher, x).mean(0)).norm(dim=1).pow(2).mean().sqrt())
        err = float((run_layers(long, x) - run_layers(teacher, x)).norm(dim=1).pow(2).mean().sqrt())
    assert r_long["rmse_m"] < 0.5 * r_short["rmse_m"]
    assert err < 0.3 * spread  # the fit explains most of what θ_d does with its input
    assert r_long["multiply_adds"]["distilled"] == (obs.shape[1] + 16) * 32 + 32 * 32 + 32 * 2


def test_saved_decoder_is_attached_on_load_and_decodes_the_prior(tmp_path: Path) -> None:
    G = _generator()
    folder = tmp_path / "w"
    save_generator(folder, G)
    config = DistillConfig(width=16, steps=30, batch=256, pool=1 << 12)
    layers, record = distill(G.cvae, _observations(G), config, progress=False)
    save_goal_decoder(folder, layers, {**record, "accepted": True})
    assert (folder / GOAL_DECODER_FILE).is_file() and (folder / "goal_decoder.json").is_file()
    loaded, rec = load_goal_decoder(folder)
    assert rec["rmse_m"] == record["rmse_m"]
    for (w, b, r), (w2, b2, r2) in zip(layers, loaded):
        assert torch.equal(w, w2) and torch.equal(b, b2) and r == r2

    distilled = load_generator(folder)
    full = load_generator(folder, goal_decoder="full")
    assert distilled.cvae.distilled is not None and full.cvae.distilled is None
    with pytest.raises(ValueError, match="goal_decoder"):
        load_generator(folder, goal_decoder="small")

    X_r = synthetic_set([3, 4], seed=2).peds(0, 7).X_r
    with torch.no_grad():
        a = distilled.cvae.sample_prior(X_r, 50, torch.Generator().manual_seed(3))
        b = full.cvae.sample_prior(X_r, 50, torch.Generator().manual_seed(3))
        # The same latents through θ_d′ by hand: the prior decodes with it.
        z = torch.randn(50, 7, distilled.cvae.config.latent_dim, generator=torch.Generator().manual_seed(3)) \
            * np.sqrt(distilled.cvae.config.test_variance)
        obs = distilled.cvae.observation(X_r).unsqueeze(0).expand(50, -1, -1)
        out = run_layers(loaded, torch.cat([obs, z], 2).reshape(350, -1)).reshape(50, 7, 2)
        by_hand = distilled.cvae.goal_from_output(X_r, out)
        # The predictor's fast path decodes the same latents the same way.
        fast = FastGenerator(distilled, "fp32").prior_goals(X_r, z)
    assert torch.allclose(a, by_hand, atol=1e-5)
    assert torch.allclose(fast, by_hand, atol=1e-5)
    assert not torch.allclose(a, b, atol=1e-3)  # and not with θ_d


# ZARA2's θ_d′ passed validation but not the robot-plan probe of tests/runtime/test_scene_probes.py (a sample
# 0.24 m from the oncoming robot, 0.47 m with θ_d): it is not shipped (docs/training.md).
SHIPPED = ["eth", "hotel", "univ", "zara1"]


def test_zara2_decodes_with_the_full_theta_d() -> None:
    from learned.model.checkpoint import WEIGHTS_ROOT

    assert load_goal_decoder(WEIGHTS_ROOT / "zara2") is None
    assert load_generator(WEIGHTS_ROOT / "zara2").cvae.distilled is None


@pytest.mark.parametrize("scene", SHIPPED)
def test_shipped_distilled_decoder_keeps_the_validation_goals(scene: str) -> None:
    """The splits that ship θ_d′: on validation pedestrians its k-means goals score as θ_d's do (the record's
    bound is 0.005 m over the whole split; on the first 600 pedestrians, 0.01 m)."""
    from learned.model.batching import WindowSet
    from learned.model.checkpoint import WEIGHTS_ROOT
    from learned.model.goal_distill import MAX_FDE_LOSS
    from learned.model.goals import goal_diagnostics

    folder = WEIGHTS_ROOT / scene
    found = load_goal_decoder(folder)
    assert found is not None, f"{scene} ships no goal_decoder.safetensors"
    record = found[1]
    assert record["accepted"] and record["validation"]["distilled"]["fde_kmeans_agent"] \
        <= record["validation"]["theta_d"]["fde_kmeans_agent"] + MAX_FDE_LOSS
    val = WindowSet.from_split(scene, "val")
    full = goal_diagnostics(load_generator(folder, goal_decoder="full").cvae, val, kmeans_candidates=1000,
                            max_peds=600)
    mine = goal_diagnostics(load_generator(folder).cvae, val, kmeans_candidates=1000, max_peds=600)
    assert mine["fde_kmeans_agent"] <= full["fde_kmeans_agent"] + 0.01
    assert abs(mine["spread"] - full["spread"]) < 0.05 * full["spread"]  # as spread out as θ_d's goals


def test_a_decoder_fitted_to_another_theta_d_is_not_attached(tmp_path: Path) -> None:
    """θ_d′ records the θ_d it was fitted to; a goal module trained again in the same folder gets θ_d back, with
    a warning, instead of a θ_d′ that decodes another function."""
    from learned.model.goal_distill import fingerprint

    G = _generator()
    folder = tmp_path / "w"
    save_generator(folder, G)
    layers, record = distill(G.cvae, _observations(G), DistillConfig(width=16, steps=5, batch=64, pool=256),
                             progress=False)
    save_goal_decoder(folder, layers, {**record, "theta_d_sha256": fingerprint(G.cvae)})
    assert load_generator(folder).cvae.distilled is not None
    with torch.no_grad():
        G.cvae.theta_d[0].weight.add_(0.01)  # "trained again"
    save_generator(folder, G)
    with pytest.warns(UserWarning, match="fitted to another goal decoder"):
        again = load_generator(folder)
    assert again.cvae.distilled is None


def test_an_evaluation_records_which_decoder_each_split_used() -> None:
    """`sofgan evaluate`'s JSON names the decoder each split's goals came from: θ_d′ where one is shipped,
    θ_d for ZARA2 (none shipped) and for every split with ``goal_decoder="full"``."""
    from learned.model.models import Evaluation
    from learned.model.options import SamplingOptions

    sampling = SamplingOptions(3, "kmeans", n_candidates=30)
    for decoder, want in (("distilled", {"hotel": "distilled", "zara2": "full"}),
                          ("full", {"hotel": "full", "zara2": "full"})):
        r = Evaluation(model="goal-ca", sampling=sampling, scenes=("hotel", "zara2"), threads=1,
                       goal_decoder=decoder).run(progress=False)
        assert r["sampling"]["goal_decoders"] == want
