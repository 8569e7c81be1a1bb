"""Benchmarks and diagnoses, each run from the repository root as ``python -m bench.<name>`` (``make bench``
runs ``bench.engine``); they write their tables and figures under ``bench/results``.

Not an installed package and not imported by `sfm` or `learned`: it imports them, never the other way.
"""
