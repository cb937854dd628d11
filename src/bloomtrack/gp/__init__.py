"""Gaussian-process engine: the Matern kernel (3/2, 5/2), training, batch regression, the online window GP."""

from .kernels import Matern
from .online import SlidingWindowGP
from .regression import GPRegressor
from .training import KernelFit, StartResult, train_kernel, training_days

__all__ = [
    "GPRegressor",
    "KernelFit",
    "Matern",
    "SlidingWindowGP",
    "StartResult",
    "train_kernel",
    "training_days",
]
