"""The benchmark protocol (NumPy only): ETH/UCY data and formats, scene assets, metrics, baselines, evaluation.

The lowest layer of `learned`: it imports `sfm` at most, never torch nor another layer of `learned`.
"""
