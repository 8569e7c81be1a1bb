"""Checkpoints (learned/model/checkpoint.py): safetensors + JSON, loaded in one call, identical predictions."""
from __future__ import annotations

import json
import struct
from pathlib import Path

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from learned.model.checkpoint import (
    GENERATOR_FILE,
    load_generator,
    load_training_state,
    read_generator_header,
    save_generator,
    save_training_state,
)
from learned.model.networks import CVAEConfig, Discriminator, Generator, GeneratorConfig, config_dict
from learned.model.sampling import sample
from learned.model.options import SamplingOptions
from tests.learned_fixtures import synthetic_set

CONFIGS = [GeneratorConfig(cvae=CVAEConfig(decoder_dims=(32, 16, 32))), GeneratorConfig(goal_input="force"),
           GeneratorConfig(goal_input="none", use_bins=False, use_total_force=False, embedding_dim=16)]


def _trained_a_little(cfg: GeneratorConfig) -> Generator:
    torch.manual_seed(0)
    G = Generator(**config_dict(cfg))
    data = synthetic_set([3, 2, 4], seed=0)
    batch = data.select_windows(np.arange(3))
    opt = torch.optim.Adam(G.parameters(), 1e-2)
    for _ in range(3):  # move the weights and the batch-norm statistics off their initial values
        out = G(batch, 4, torch.Generator().manual_seed(1), posterior=True)
        opt.zero_grad()
        (out.traj.square().mean() + out.ftraj.square().mean()
         + (0 if out.goals is None else out.goals.square().mean())).backward()
        opt.step()
    return G


@pytest.mark.parametrize("cfg", CONFIGS, ids=["cvae", "goal-force", "noforce"])
def test_round_trip_gives_identical_predictions(tmp_path: Path, cfg: GeneratorConfig) -> None:
    G = _trained_a_little(cfg)
    path = save_generator(tmp_path / "w", G, {"scene": "zara1", "epoch": 3})
    assert path == tmp_path / "w" / GENERATOR_FILE
    H = load_generator(tmp_path / "w")  # one call, no config given
    assert not H.training and H.config == G.config and H.metadata == {"scene": "zara1", "epoch": 3}
    for (ka, a), (kb, b) in zip(G.state_dict().items(), H.state_dict().items()):
        assert ka == kb and torch.equal(a, b)
    data = synthetic_set([2, 5, 1], seed=7)
    for method in ("direct", "kmeans"):
        a = sample(G, data, SamplingOptions(20, method, n_candidates=60), generator=torch.Generator().manual_seed(4))
        b = sample(H, data, SamplingOptions(20, method, n_candidates=60), generator=torch.Generator().manual_seed(4))
        assert np.array_equal(a.traj, b.traj) and np.array_equal(a.ftraj, b.ftraj)


def test_file_is_safetensors_with_a_json_header_and_a_readable_twin(tmp_path: Path) -> None:
    G = Generator(**config_dict(CONFIGS[1]))
    path = save_generator(tmp_path / "g.safetensors", G, {"note": "x"})
    raw = path.read_bytes()
    (n,) = struct.unpack("<Q", raw[:8])
    header = json.loads(raw[8: 8 + n])  # plain JSON: tensors' dtype/shape/offsets and our metadata
    assert "__metadata__" in header and b"\x80\x04" not in raw[:2]  # no pickle protocol marker
    doc = json.loads(header["__metadata__"]["sofgan"])
    assert doc["config"]["goal_input"] == "force" and doc["metadata"] == {"note": "x"}
    assert read_generator_header(path) == doc
    assert json.loads(path.with_suffix(".json").read_text()) == doc
    assert Generator(**doc["config"]).config == G.config


def test_bad_files_are_errors_not_surprises(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="no checkpoint file"):
        load_generator(tmp_path / "missing.safetensors")
    from safetensors.torch import save_file

    save_file({"a": torch.zeros(2)}, str(tmp_path / "other.safetensors"))
    with pytest.raises(ValueError, match="without a sofgan header"):
        load_generator(tmp_path / "other.safetensors")


def test_training_state_round_trip(tmp_path: Path) -> None:
    torch.manual_seed(0)
    G, D = Generator(**config_dict(CONFIGS[0])), Discriminator(mlp_dims=(32,))
    oG, oD = torch.optim.Adam(G.parameters(), 1e-3), torch.optim.Adam(D.parameters(), 2e-3)
    data = synthetic_set([3, 3], seed=1)
    batch = data.select_windows(np.arange(2))
    for _ in range(2):
        out = G(batch, 3, torch.Generator().manual_seed(0), posterior=True)
        loss = out.traj.square().mean() + D(batch.X_rel, out.rel[0]).mean()
        oG.zero_grad(), oD.zero_grad()
        loss.backward()
        oG.step(), oD.step()
    gen = torch.Generator().manual_seed(5)
    torch.rand(3, generator=gen)
    path = save_training_state(tmp_path / "state.safetensors", {"G": G, "D": D}, {"G": oG, "D": oD},
                               {"rng": gen.get_state(), "order": torch.arange(5)}, {"epoch": 2, "h": [1.5]})
    torch.manual_seed(1)
    G2, D2 = Generator(**config_dict(CONFIGS[0])), Discriminator(mlp_dims=(32,))
    oG2, oD2 = torch.optim.Adam(G2.parameters(), 1e-3), torch.optim.Adam(D2.parameters(), 2e-3)
    extra, meta = load_training_state(path, {"G": G2, "D": D2}, {"G": oG2, "D": oD2})
    assert meta == {"epoch": 2, "h": [1.5]} and torch.equal(extra["order"], torch.arange(5))
    for a, b in zip([*G.state_dict().values(), *D.state_dict().values()],
                    [*G2.state_dict().values(), *D2.state_dict().values()]):
        assert torch.equal(a, b)
    for o1, o2 in ((oG, oG2), (oD, oD2)):
        s1, s2 = o1.state_dict(), o2.state_dict()
        assert s1["param_groups"][0]["lr"] == s2["param_groups"][0]["lr"]
        for i in s1["state"]:
            for key in s1["state"][i]:
                assert torch.equal(s1["state"][i][key], s2["state"][i][key])
    gen2 = torch.Generator()
    gen2.set_state(extra["rng"])
    assert torch.equal(torch.rand(4, generator=gen), torch.rand(4, generator=gen2))
    # one more identical step from both copies stays identical
    for g_, d_, og, od in ((G, D, oG, oD), (G2, D2, oG2, oD2)):
        out = g_(batch, 3, torch.Generator().manual_seed(0), posterior=True)
        loss = out.traj.square().mean() + d_(batch.X_rel, out.rel[0]).mean()
        og.zero_grad(), od.zero_grad()
        loss.backward()
        og.step(), od.step()
    for a, b in zip(G.parameters(), G2.parameters()):
        assert torch.equal(a, b)
