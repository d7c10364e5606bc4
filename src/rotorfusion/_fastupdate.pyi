"""The C call of RotorFilter.update's fast path (``_fastupdate.c``)."""

from collections.abc import Callable
from typing import Any

import numpy as np

class Updater:
    def __init__(self, address: int, buf: np.ndarray, rows: list[np.ndarray],
                 fallback: Callable[..., Any], renew: Callable[[], None], b_dt: int,
                 b_nomag: int, dt: float, full: int, size: int) -> None: ...
    def __call__(self, gyr: Any, acc: Any, mag: Any, dt: float | None) -> np.ndarray: ...
    def bind(self, buf: np.ndarray, rows: list[np.ndarray]) -> None: ...
    def step(self, gyr: np.ndarray, acc: np.ndarray, mag: np.ndarray | None) -> np.ndarray: ...
