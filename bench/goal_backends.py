"""The CVAE goal decoder on each inference backend, float32: what decoding the k-means candidates costs.

Usage::

    python -m bench.goal_backends                      # N = 20 and 100 people x 1000 candidates, 2 threads
    python -m bench.goal_backends --rows 20000 --reps 30

For θ_d (32 -> 256 -> 256 -> 2, the trained decoder of the shipped ZARA1 weights) and θ_d′ (its distilled
64-wide twin, `learned.model.goal_distill`), on the rows of N people x 1000 candidates, each backend in a fresh
process of its own (two runtimes' thread pools in one process spin against each other and slow both):

* ``torch``: the predictor's path (`learned.runtime.inference.FastGenerator.prior_goals`' products:
  ``torch.addmm`` + ReLU in blocks of 4096 rows);
* ``onednn``: torch's oneDNN linear + ReLU primitive on pre-packed weights (what the bf16 path uses);
* ``onnxruntime`` and ``openvino``: the decoder exported with ``torch.onnx.export`` and run by ONNX Runtime
  (CPU execution provider) and OpenVINO (CPU plugin, f32 inference precision), if installed
  (``pip install onnxruntime openvino``: not dependencies of the project).

Every backend's output is compared with the torch path's (max abs difference, m). Writes
``bench/results/goal_backends.{json,md}``: median and p95 ms per call.
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from bench._common import RESULTS, machine

BACKENDS = ("torch", "onednn", "onnxruntime", "openvino")
BLOCK = 4096  # rows per product, as learned.runtime.inference.MAX_ROWS


def _layers(decoder: str):
    import torch

    from learned.model.checkpoint import WEIGHTS_ROOT, load_generator

    G = load_generator(WEIGHTS_ROOT / "zara1", goal_decoder="distilled" if decoder == "distilled" else "full")
    if decoder == "distilled" and G.cvae.distilled is None:
        raise SystemExit("the shipped ZARA1 weights have no distilled goal decoder")
    return G.cvae._folded_decoder(torch.float32)


def _inputs(rows: int, n_in: int) -> np.ndarray:
    return np.random.default_rng(0).standard_normal((rows, n_in)).astype(np.float32)


def _time(fn, reps: int) -> list[float]:
    for _ in range(3):
        fn()
    out = []
    for _ in range(reps):
        t = time.perf_counter()
        fn()
        out.append(time.perf_counter() - t)
    return out


def one(backend: str, decoder: str, rows: int, reps: int, threads: int) -> dict:
    """Time one backend in this process (the child's job)."""
    import torch

    torch.set_num_threads(threads)
    layers = _layers(decoder)
    x = _inputs(rows, layers[0][0].shape[0])
    xt = torch.from_numpy(x)

    def in_blocks(decode):
        """``decode`` on every block of BLOCK rows, as the predictor runs θ_d."""
        def run():
            out = torch.empty(rows, 2)
            with torch.no_grad():
                for s in range(0, rows, BLOCK):
                    out[s:s + BLOCK] = decode(xt[s:s + BLOCK])
            return out.numpy()
        return run

    def addmm(h):
        for w, b, relu in layers:
            h = torch.addmm(b, h, w)
            if relu:
                h.relu_()
        return h

    plain = in_blocks(addmm)
    reference = plain()
    if backend == "torch":
        fn = plain
    elif backend == "onednn":
        packed = [(torch.ops.mkldnn._reorder_linear_weight(w.T.contiguous(), BLOCK), b, relu)
                  for w, b, relu in layers[:-1]]
        w_last, b_last, _ = layers[-1]

        def linear_pointwise(h):
            for p, b, relu in packed:
                h = torch.ops.mkldnn._linear_pointwise(h, p, b, "relu" if relu else "none", [], "")
            return torch.addmm(b_last, h, w_last)

        fn = in_blocks(linear_pointwise)
    else:
        model = torch.nn.Sequential()
        for i, (w, b, relu) in enumerate(layers):
            lin = torch.nn.Linear(w.shape[0], w.shape[1])
            with torch.no_grad():
                lin.weight.copy_(w.T)
                lin.bias.copy_(b)
            model.append(lin)
            if relu:
                model.append(torch.nn.ReLU())
        path = Path(tempfile.mkdtemp()) / "goal_decoder.onnx"
        torch.onnx.export(model.eval(), (xt[:BLOCK],), str(path), input_names=["x"], output_names=["goal"],
                          dynamic_axes={"x": {0: "rows"}, "goal": {0: "rows"}}, dynamo=False)
        if backend == "onnxruntime":
            import onnxruntime as ort

            opts = ort.SessionOptions()
            opts.intra_op_num_threads = threads
            opts.inter_op_num_threads = 1
            session = ort.InferenceSession(str(path), opts, providers=["CPUExecutionProvider"])

            def fn():
                return session.run(None, {"x": x})[0]
        else:
            import openvino as ov

            compiled = ov.Core().compile_model(str(path), "CPU", {
                "INFERENCE_NUM_THREADS": threads, "INFERENCE_PRECISION_HINT": "f32", "PERFORMANCE_HINT": "LATENCY"})
            request = compiled.create_infer_request()

            def fn():
                return next(iter(request.infer({0: x}).values()))
    diff = float(np.abs(fn() - reference).max())
    ms = 1e3 * np.array(_time(fn, reps))
    return {"backend": backend, "decoder": decoder, "rows": rows, "median_ms": float(np.median(ms)),
            "p95_ms": float(np.percentile(ms, 95)), "max_abs_diff_m": diff}


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--rows", type=int, nargs="+", default=[20_000, 100_000],
                    help="rows per call: people x 1000 candidates (default 20 000 and 100 000)")
    ap.add_argument("--reps", type=int, default=20)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--child", nargs=3, metavar=("BACKEND", "DECODER", "ROWS"), help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.child:
        backend, decoder, rows = args.child
        print(json.dumps(one(backend, decoder, int(rows), args.reps, args.threads)))
        return
    results, skipped = [], {}
    env = {**os.environ, "OMP_NUM_THREADS": str(args.threads)}
    for decoder in ("full", "distilled"):
        for rows in args.rows:
            for backend in BACKENDS:
                cmd = [sys.executable, "-m", "bench.goal_backends", "--reps", str(args.reps), "--threads",
                       str(args.threads), "--child", backend, decoder, str(rows)]
                done = subprocess.run(cmd, capture_output=True, text=True, env=env)
                if done.returncode != 0:
                    skipped[backend] = (done.stderr.strip().splitlines() or ["failed"])[-1]
                    continue
                results.append(json.loads(done.stdout.strip().splitlines()[-1]))
                r = results[-1]
                print(f"{decoder:9s} {rows:>7} rows {backend:12s} median {r['median_ms']:7.1f} ms  p95 "
                      f"{r['p95_ms']:7.1f} ms  (max diff {r['max_abs_diff_m']:.1e} m)", flush=True)
    meta = {"machine": machine(), "threads": args.threads, "reps": args.reps,
            "command": "python -m bench.goal_backends " + " ".join(argv if argv is not None else sys.argv[1:])}
    (RESULTS / "goal_backends.json").write_text(json.dumps({"meta": meta, "rows": results, "skipped": skipped},
                                                           indent=2) + "\n")
    lines = [f"Machine: {meta['machine']}; {args.threads} threads, float32. Command: `{meta['command'].strip()}`.", "",
             "The CVAE goal decoder over people x 1000 candidate rows, each backend in a fresh process (median / "
             "p95 ms of one call over all rows; max abs difference from the torch path, m).", "",
             "| decoder | rows | " + " | ".join(BACKENDS) + " |", "|---|---:|" + "---:|" * len(BACKENDS)]
    by = {(r["decoder"], r["rows"], r["backend"]): r for r in results}
    for decoder in ("full", "distilled"):
        for rows in args.rows:
            cells = []
            for b in BACKENDS:
                r = by.get((decoder, rows, b))
                cells.append(f"{r['median_ms']:.1f} / {r['p95_ms']:.1f} ({r['max_abs_diff_m']:.0e})" if r else "—")
            name = "θ_d (256-256)" if decoder == "full" else "θ_d′ (64-64, distilled)"
            lines.append(f"| {name} | {rows:,} | " + " | ".join(cells) + " |")
    if skipped:
        lines += ["", "Not run: " + "; ".join(f"{b}: {why}" for b, why in skipped.items())]
    (RESULTS / "goal_backends.md").write_text("\n".join(lines) + "\n")
    print(f"wrote {RESULTS / 'goal_backends.md'}")


if __name__ == "__main__":
    main()
