"""sfm: a Numba social force engine (SPEC sections 1-3)."""
