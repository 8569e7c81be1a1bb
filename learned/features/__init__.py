"""SoFGAN input features (NumPy + `sfm`): dataset windows with their on-disk cache (`dataset`) and tracked
scenes (`tracks`), both computed by the same code.

Imports `learned.protocol` and `sfm`; never torch.
"""
