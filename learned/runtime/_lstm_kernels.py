"""Compiled LSTM cell updates behind `learned.runtime.inference`. Private: use its `FastGenerator`.

One kernel call is one LSTM step for R rows: it adds the pre-activation terms (a matrix product computed by
torch, a term shared by the rows of one pedestrian and an optional per-row term), applies the gates, writes
the new cell and hidden states and, for the decoder, the output head ``W_out h + b_out``, in one pass over
the data. torch does the same with six element-wise passes and a separate product; the fused form is about
1.7x faster on the activations alone (docs/predictor.md, "Where the time goes").

All four gates go through one tanh: ``sigmoid(x) = 0.5 + 0.5 tanh(x / 2)``, so gate j computes
``offset[j] + scale[j] * tanh(scale[j] * a_j)`` with (scale, offset) = (0.5, 0.5) for i, f, o and (1, 0)
for g. `_tanh` is ``2 / (1 + exp(-2x)) - 1`` with a vectorisable float32 exp (range reduction to
``|r| <= ln 2 / 2``, a degree-6 Taylor polynomial, the power of two built in the exponent bits): within
3.3e-7 (absolute) of tanh, and sigmoid within 1.8e-7. Gate order i, f, g, o, as ``torch.nn.LSTM``.

Rows are sample-major, ``r = s * P + p`` for sample s of pedestrian p (as `learned.model.networks.Generator` packs
``[k, P]``), so the shared term of row r is row ``r % P``. The kernels are serial and release the GIL:
`learned.runtime.inference` runs blocks of rows in parallel threads.
"""
from __future__ import annotations

import numpy as np
from numba import njit

_F = np.float32
_LOG2E = _F(1.4426950408889634)
_LN2_HI = _F(0.693359375)  # ln 2 split in two so that k * _LN2_HI is exact for |k| < 2^12
_LN2_LO = _F(-2.12194440e-4)


@njit(inline="always", fastmath=True, error_model="numpy")
def _exp(x):
    x = min(max(x, _F(-87.0)), _F(87.0))
    k = np.floor(x * _LOG2E + _F(0.5))
    r = x - k * _LN2_HI - k * _LN2_LO
    p = _F(1.0 / 720.0)
    p = p * r + _F(1.0 / 120.0)
    p = p * r + _F(1.0 / 24.0)
    p = p * r + _F(1.0 / 6.0)
    p = p * r + _F(0.5)
    p = p * r + _F(1.0)
    p = p * r + _F(1.0)
    return p * np.uint32((np.int32(k) + np.int32(127)) << np.int32(23)).view(np.float32)


@njit(inline="always", fastmath=True, error_model="numpy")
def _tanh(x):
    return _F(2.0) / (_F(1.0) + _exp(_F(-2.0) * x)) - _F(1.0)


@njit(inline="always", fastmath=True, error_model="numpy")
def _gates_and_cell(a, scale, offset, cell_r, h_r, H):
    """Activations of the pre-activations ``a [4H]`` in place, then the cell and hidden state of one row."""
    for j in range(4 * H):
        a[j] = offset[j] + scale[j] * _tanh(scale[j] * a[j])
    for j in range(H):
        c = a[H + j] * cell_r[j] + a[j] * a[2 * H + j]
        cell_r[j] = c
        h_r[j] = a[3 * H + j] * _tanh(c)


@njit(inline="always", fastmath=True, error_model="numpy")
def _head(h_r, w_out, b_out, out_r):
    """``out_r[m] = b_out[m] + w_out[m] . h_r`` (the decoder's displacement and force head)."""
    for m in range(w_out.shape[0]):
        s = _F(0.0)
        w = w_out[m]
        for j in range(h_r.shape[0]):
            s += w[j] * h_r[j]
        out_r[m] = s + b_out[m]


@njit(cache=True, nogil=True, fastmath=True, error_model="numpy")
def lstm_step_f32(
    gemm,  # [R, 4H] float32: h_{t-1} W^T (read only when has_gemm)
    has_gemm,  # bool
    shared,  # [P, 4H] float32: the term shared by the k rows of a pedestrian (row r reads r % P)
    per_row,  # [R, 4H] float32: a per-row term (read only when has_row)
    has_row,  # bool
    scale,  # [4H] float32: 0.5 for the sigmoid gates, 1 for g
    offset,  # [4H] float32: 0.5 for the sigmoid gates, 0 for g
    cell,  # [R, H] float32, read and written: the cell state
    h_out,  # [R, H] float32, written: the hidden state (may be the array gemm was computed from)
    w_out,  # [M, H] float32: output head (used only when has_out)
    b_out,  # [M] float32
    out,  # [R, M] float32, written when has_out: W_out h + b_out
    has_out,  # bool
) -> None:
    R, H = cell.shape
    P = shared.shape[0]
    a = np.empty(4 * H, np.float32)
    for r in range(R):
        s = shared[r % P]
        for j in range(4 * H):
            a[j] = s[j]
        if has_gemm:
            g = gemm[r]
            for j in range(4 * H):
                a[j] += g[j]
        if has_row:
            q = per_row[r]
            for j in range(4 * H):
                a[j] += q[j]
        _gates_and_cell(a, scale, offset, cell[r], h_out[r], H)
        if has_out:
            _head(h_out[r], w_out, b_out, out[r])


@njit(cache=True, nogil=True, fastmath=True, error_model="numpy")
def lstm_step_bf16(
    gemm,  # [R, 4H] uint16, bfloat16 bits: h_{t-1} W^T (read only when has_gemm)
    has_gemm,  # bool
    shared,  # [P, 4H] float32 (row r reads r % P)
    per_row,  # [R, 4H] float32 (read only when has_row)
    has_row,  # bool
    scale,  # [4H] float32
    offset,  # [4H] float32
    cell,  # [R, H] float32, read and written
    h_out,  # [R, H] float32, written: the hidden state
    h_bf16,  # [R, H] uint16, written: the hidden state rounded to bfloat16 (the next product's input)
    w_out,  # [M, H] float32 (used only when has_out)
    b_out,  # [M] float32
    out,  # [R, M] float32, written when has_out
    has_out,  # bool
) -> None:
    R, H = cell.shape
    P = shared.shape[0]
    a = np.empty(4 * H, np.float32)
    bits = np.empty(4 * H, np.uint32)  # bfloat16 -> float32 through whole-array views: vectorised
    as_f32 = bits.view(np.float32)
    for r in range(R):
        s = shared[r % P]
        for j in range(4 * H):
            a[j] = s[j]
        if has_gemm:
            g = gemm[r]
            for j in range(4 * H):
                bits[j] = np.uint32(g[j]) << np.uint32(16)
            for j in range(4 * H):
                a[j] += as_f32[j]
        if has_row:
            q = per_row[r]
            for j in range(4 * H):
                a[j] += q[j]
        h_r = h_out[r]
        _gates_and_cell(a, scale, offset, cell[r], h_r, H)
        hbits = h_r.view(np.uint32)
        hb = h_bf16[r]
        for j in range(H):  # round to nearest even on the 16 dropped bits (h is finite, in [-1, 1])
            x = hbits[j]
            hb[j] = np.uint16((x + np.uint32(0x7FFF) + ((x >> np.uint32(16)) & np.uint32(1))) >> np.uint32(16))
        if has_out:
            _head(h_r, w_out, b_out, out[r])


@njit(cache=True, nogil=True, fastmath=True, error_model="numpy")
def dense_bf16(
    x,  # [R, K] uint16, bfloat16 bits: the inputs of a layer (θ_d's last hidden layer)
    w,  # [M, K] float32: the layer's weights
    b,  # [M] float32
    out,  # [R, M] float32, written: x w^T + b, accumulated in float32
) -> None:
    """A dense layer with few outputs on bfloat16 inputs, in float32 (no float32 copy of x, and an output
    that is not rounded to bfloat16: θ_d's goals, 8 significant bits would be 2 cm at 5 m)."""
    R, K = x.shape
    M = w.shape[0]
    bits = np.empty(K, np.uint32)
    row = bits.view(np.float32)
    for r in range(R):
        xr = x[r]
        for j in range(K):
            bits[j] = np.uint32(xr[j]) << np.uint32(16)
        for m in range(M):
            s = _F(0.0)
            wm = w[m]
            for j in range(K):
                s += wm[j] * row[j]
            out[r, m] = s + b[m]
