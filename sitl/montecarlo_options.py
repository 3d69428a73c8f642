"""The Monte Carlo's names and defaults, with no numpy: what its command line offers.

Here so that building the ``sitl`` parser (every ``python -m sitl``, the simulator's start
too) imports no numpy; :mod:`sitl.montecarlo`, :mod:`sitl.batch` and
:mod:`sitl.montecarlo_report` take them from here.
"""

from __future__ import annotations

import importlib.util

CHUNK_CASES = 4096
"""Cases per chunk (the unit of work and of random streams)."""
MODELS = ("rigid-body", "quadrotor")
"""The models a run closes the law around: eqs. (5)-(6), or (32)-(42)."""
BACKENDS = ("numba", "numpy") if importlib.util.find_spec("numba") else ("numpy",)
"""Kernels this install has (the first is the default); numba is imported only to run."""
LAWS = {"bounded": (True, True), "no-sign-selection": (True, False), "unbounded": (False, True)}
"""Law name -> (saturate, sign selection): (26), (11) as printed, (31)."""
MAX_HEIGHT_LOSS_M = 5.0
"""Default height a region-of-attraction sample may lose and still count (m)."""
