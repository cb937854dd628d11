"""Gaussian-process engine: the Matern 3/2 kernel, training, batch regression, the online window GP."""

from .kernels import Matern32, Matern52
from .online import SlidingWindowGP
from .regression import GPRegressor
from .training import KernelFit, StartResult, train_kernel, training_days

__all__ = [
    "GPRegressor",
    "KernelFit",
    "Matern32",
    "Matern52",
    "SlidingWindowGP",
    "StartResult",
    "train_kernel",
    "training_days",
]
