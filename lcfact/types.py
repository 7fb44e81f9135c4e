"""The array types of the package's signatures."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

F64 = NDArray[np.float64]
"""float64 array (shapes are stated in each docstring)."""
I64 = NDArray[np.int64]
"""int64 array: indices, ids, counts."""
