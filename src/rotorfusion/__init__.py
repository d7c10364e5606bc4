"""rotorfusion: orientation from IMU/MARG sensors with the stateful rotor."""

from . import conventions, fastmath, quaternion, stateful, vectors
from .conventions import Frame

__version__ = "0.1.0"

__all__ = ["Frame", "conventions", "fastmath", "quaternion", "stateful", "vectors"]
