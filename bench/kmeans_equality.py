"""Does the compiled k-means give the NumPy one's centres on real goal candidates? (learned/model/kmeans.py)

Usage::

    python -m bench.kmeans_equality --scenes hotel zara1 --kmeans-mode pedestrian
    python -m bench.kmeans_equality --scenes hotel zara1 --kmeans-mode joint

Runs the evaluation of ``sofgan evaluate --model sofgan --sampling kmeans`` on the shipped weights
(`learned.model.models.Evaluation`) with a clustering function of its own (`SamplingOptions.kmeans`) that
makes every k-means call with both implementations from the same generator state. It counts the point sets
whose centres are not bit-identical (the evaluation goes on with NumPy's, so its numbers are the table's)
and prints the count per point dimension d.
"""
from __future__ import annotations

import argparse
import sys
from collections import Counter

import numpy as np


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--scenes", nargs="+", default=["hotel", "zara1"])
    parser.add_argument("--kmeans-mode", default="pedestrian", choices=("pedestrian", "joint"))
    args = parser.parse_args(argv)

    from dataclasses import replace

    from learned.model.kmeans import _kmeans_compiled, _kmeans_numpy
    from learned.model.models import Evaluation
    from learned.model.options import EVALUATION_OPTIONS

    sets, differ = Counter(), Counter()

    def both(points, k, rng, iters=30, map_fn=None):
        twin = np.random.Generator(type(rng.bit_generator)())
        twin.bit_generator.state = rng.bit_generator.state
        x = np.ascontiguousarray(points, dtype=np.float32)
        compiled = _kmeans_compiled(x, k, twin, iters)
        reference = _kmeans_numpy(x, k, rng, iters)
        d = x.shape[2]
        sets[d] += len(x)
        differ[d] += int((~(compiled == reference).all(axis=(1, 2))).sum())
        return reference

    sampling = replace(EVALUATION_OPTIONS, kmeans_mode=args.kmeans_mode, kmeans=both)
    Evaluation("sofgan", sampling, threads=1, scenes=tuple(args.scenes)).run(progress=False)
    print(f"k-means mode {args.kmeans_mode}, scenes {' '.join(args.scenes)}: "
          f"{sum(differ.values())} of {sum(sets.values())} point sets differ")
    for d in sorted(sets):
        print(f"  d = {d:>3}: {differ[d]} of {sets[d]} sets differ")
    sys.stdout.flush()


if __name__ == "__main__":
    main()
