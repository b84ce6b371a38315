"""Ready-made, fitted PSOMs (the paper's robot models) and the node spacings they use."""

from sensorimotor.models.builtin import BUILTIN_MODELS, build
from sensorimotor.models.spacing import SPACINGS, axis_nodes, inset_nodes

__all__ = ["BUILTIN_MODELS", "build", "SPACINGS", "axis_nodes", "inset_nodes"]
