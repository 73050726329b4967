"""Numerical core: angles, noise models, Fisher information, optimal geometry (numpy/scipy only)."""

from . import angles, fisher, geometry, noise
from .noise import ConstantNoise, NoiseModel, RangeDependentNoise

__all__ = [
    "ConstantNoise",
    "NoiseModel",
    "RangeDependentNoise",
    "angles",
    "fisher",
    "geometry",
    "noise",
]
