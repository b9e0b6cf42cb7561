"""Two array helpers the hot paths share."""

from __future__ import annotations

import numpy as np


def matmul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a (..., n, m) @ b (m, k). A 2-D b makes it one GEMM over the flattened stack (numpy's
    stacked matmul loops over the leading axes in small products, ~30x slower here)."""
    if b.ndim == 2 and a.ndim > 2:
        return (a.reshape(-1, a.shape[-1]) @ b).reshape(a.shape[:-1] + (b.shape[-1],))
    return a @ b


def abs2(z: np.ndarray) -> np.ndarray:
    """|z|^2 without the square root of np.abs."""
    return z.real**2 + z.imag**2
