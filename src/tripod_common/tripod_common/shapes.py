"""Array inputs checked once, the same way everywhere (STYLE.md conventions 9 and 11)."""
from __future__ import annotations

import numpy as np


def as_shape(name: str, a, shape: tuple[int, ...]) -> np.ndarray:
    """``a`` as a C-contiguous float64 array of ``shape`` (the compiled kernels' layout; no
    copy when it already is one); ValueError naming ``name``, the shape expected and the one
    given otherwise."""
    a = np.ascontiguousarray(a, dtype=np.float64)
    if a.shape != shape:
        raise ValueError(f"{name}: expected shape {shape}, got {a.shape}")
    return a
