"""Region-Aware MVSNet (CVPR 2023) and its CasMVSNet baseline."""

__version__ = "0.1.0"
