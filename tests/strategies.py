"""Hypothesis strategies shared by the test modules."""

from __future__ import annotations

import numpy as np
from hypothesis import strategies as st

unit = st.floats(-1.0, 1.0)


@st.composite
def unit_quaternions(draw: st.DrawFn) -> tuple[float, float, float, float]:
    """Unit quaternions from normalised 4-vectors (identity for near-zero draws)."""
    v = np.array([draw(unit) for _ in range(4)])
    n = float(np.linalg.norm(v))
    if n < 0.1:
        return (1.0, 0.0, 0.0, 0.0)
    return tuple(float(c) for c in v / n)  # type: ignore[return-value]
