"""The bed's one periodic rule: y is periodic with period W (the bed width).

Every displacement between two points of the bed goes through `minimum_image`, in the
compiled DEM kernels and in the numpy analysis alike (jax-md's one `periodic`
displacement, passed everywhere).  Works on scalars and arrays, in and out of numba.
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True)
def minimum_image(dy, width):
    """The periodic image of a y-displacement closest to zero: dy in [-W/2, W/2)."""
    return dy - width * np.floor(dy / width + 0.5)


@njit(cache=True)
def wrap(y, width):
    """A y-coordinate mapped into [0, W)."""
    return y - width * np.floor(y / width)
