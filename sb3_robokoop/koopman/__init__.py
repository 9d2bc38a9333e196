"""Koopman latent dynamics (spectral and dense) and the LQR that controls them. Imports only sb3_robokoop.validation of ours."""

from sb3_robokoop.koopman.dense import DenseKoopman, DenseOperator
from sb3_robokoop.koopman.lqr import LQRCost, riccati_gains
from sb3_robokoop.koopman.spectral import BlockDiagonalOperator, SpectralKoopman, complex_to_real, real_to_complex

__all__ = [
    "BlockDiagonalOperator",
    "DenseKoopman",
    "DenseOperator",
    "LQRCost",
    "SpectralKoopman",
    "complex_to_real",
    "real_to_complex",
    "riccati_gains",
]
