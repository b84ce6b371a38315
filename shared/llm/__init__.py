"""Local Linear Map (LLM) networks: paper section 2, eqs. (1)-(6).

A set of nodes, each with an input prototype w_in, an output value w_out and a local
Jacobian A; the output blends the nodes' local linear maps by soft-max gating (or takes
the best match).  Prototypes are placed by k-means, a SOM or a random subset; the
outputs are fitted by a direct weighted ridge least-squares solve, by the adaptation
rules, or both.

    >>> from sensorimotor.llm import LLMRegressor, LLMClassifier
    >>> net = LLMRegressor(n_nodes=20, beta_train=2.0).fit(X, Y)   # doctest: +SKIP
    >>> net.predict(X[:5])                                         # doctest: +SKIP
"""

from sensorimotor.llm.adaptive import AdaptiveSchedule
from sensorimotor.llm.errors import (
    EmptyDataError,
    InputScaleError,
    InvalidLabelError,
    InvalidParameterError,
    LLMError,
    ModelFileError,
    NonFiniteInputError,
    NonNumericInputError,
    NotFittedError,
    ShapeMismatchError,
)
from sensorimotor.llm.estimators import LLMClassifier, LLMRegressor
from sensorimotor.llm.io import load_model as load

__all__ = [
    "AdaptiveSchedule",
    "EmptyDataError",
    "InputScaleError",
    "InvalidLabelError",
    "InvalidParameterError",
    "LLMClassifier",
    "LLMError",
    "LLMRegressor",
    "ModelFileError",
    "NonFiniteInputError",
    "NonNumericInputError",
    "NotFittedError",
    "ShapeMismatchError",
    "load",
]
