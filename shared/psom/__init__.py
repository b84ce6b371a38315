"""Parametrized Self-Organizing Maps: continuous associative memories (paper sections 5-7).

>>> import numpy as np
>>> from sensorimotor.psom import PSOM, equidistant_nodes, grid_points
>>> nodes = [equidistant_nodes(0, 1, 3)]
>>> W = np.c_[grid_points(nodes), grid_points(nodes) ** 2]       # the curve (s, s^2)
>>> psom = PSOM(nodes).fit(W, dims=["u", "u2"])
>>> round(float(psom.complete([0.5, None]).x[1]), 6)             # complete u2 from u
0.25
"""

from sensorimotor.psom.errors import (
    GridError,
    ModelFormatError,
    NotFittedError,
    PrototypeError,
    PSOMError,
    QueryError,
)
from sensorimotor.psom.grid import chebyshev_nodes, equidistant_nodes, grid_points
from sensorimotor.psom.model import PSOM, compile_search
from sensorimotor.psom.results import BatchCompletion, Completion

__all__ = [
    "PSOM", "Completion", "BatchCompletion", "equidistant_nodes", "chebyshev_nodes",
    "grid_points", "PSOMError", "GridError", "PrototypeError", "QueryError",
    "NotFittedError", "ModelFormatError", "compile_search",
]
