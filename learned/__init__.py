"""learned: ETH/UCY data protocol, metrics, baselines and the SoFGAN head (SPEC sections 4-7)."""
