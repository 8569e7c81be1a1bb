"""The generator's encoder and decoder written the obvious way, to hold `learned.model.networks.Generator`'s
folded forms (`Generator.encode`, `Generator.decode`) to.

* `encode_reference`: the concatenated input embeddings through the ``nn.LSTM`` itself, where `encode`
  splits its input matrix into one block per input and runs its own scan.
* `decode_reference`: ``nn.LSTMCell`` one step at a time, feeding back the embedding of each output, where
  `decode` folds the feedback into one recurrent matrix.
"""
from __future__ import annotations

import torch
from torch import Tensor

from learned.model.networks import Generator, GeneratorOutput


def encode_reference(G: Generator, batch, goals: Tensor | None) -> Tensor:
    """`Generator.encode`: ``[P, H_enc]`` without CVAE goals, ``[k, P, H_enc]`` with ``goals [k, P, 2]``."""
    c = G.config
    P, T = batch.X_rel.shape[:2]
    parts = [G.phi1(batch.X_rel)]  # each [P, T, E]
    goal_slot = len(parts)
    if c.goal_input == "force":
        parts.append(G.phi2(G._tf(batch.f_goal)))
    if c.use_bins:
        parts.append(G.phi3(G._tf(batch.R_p).reshape(P, T, -1)))
    if c.use_total_force:
        parts.append(G.phi4(batch.F_total_obs))
    if c.goal_input != "cvae":
        return G.encoder(torch.cat(parts, dim=-1))[1][0][0]
    k = goals.shape[0]
    if c.goal_encoding == "offset":
        g_in = goals.unsqueeze(2) - batch.X_r.unsqueeze(0)  # [k, P, T, 2]
    else:
        g_in = G._tf(G._goal_force_toward(goals, batch))
    parts = [p.unsqueeze(0).expand(k, -1, -1, -1) for p in parts]
    parts.insert(goal_slot, G.phi2(g_in))
    x = torch.cat(parts, dim=-1).reshape(k * P, T, -1)
    return G.encoder(x)[1][0][0].reshape(k, P, -1)


def decode_reference(G: Generator, batch, h_enc: Tensor, noise: Tensor, goals: Tensor | None = None
                     ) -> GeneratorOutput:
    """`Generator.decode`, step by step (slow)."""
    c = G.config
    k, P = noise.shape[:2]
    h, cell, prev = G._decoder_start(batch, h_enc, noise)
    outs = []
    for _ in range(c.pred_len):
        h, cell = G.decoder(G.dec_embedding(prev), (h, cell))
        prev = torch.cat([G.hidden2rel(h), G.hidden2force(h)], dim=-1)
        outs.append(prev)
    return G._outputs(batch, torch.stack(outs, dim=1).reshape(k, P, c.pred_len, 4), goals)
