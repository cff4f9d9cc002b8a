"""bishtorch: batched PyTorch BiSH projective analysis for part-based grasp planning."""

__version__ = "0.1.0"
