"""The SoFGAN model (torch): networks, batching, augmentation, losses, checkpoints, sampling and training.

Imports `learned.features`, `learned.protocol` and `sfm`; nothing above.
"""
