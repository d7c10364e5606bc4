"""Orientation filters built on the stateful rotor."""

from .complementary import FusionResult, RotorFilter, fuse
from .params import FilterParams

__all__ = ["FilterParams", "FusionResult", "RotorFilter", "fuse"]
