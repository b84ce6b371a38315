"""The gateway's pydantic models: what comes in and what goes out, over HTTP.

They mirror the JSON Schemas in ``schemas/`` (the source of truth; a test checks that
both accept and refuse the same documents). Validation is strict: JSON booleans and
strings are not numbers, NaN and infinities are refused, unknown fields too.
"""

from __future__ import annotations

from typing import Annotated, Any, Literal

from pydantic import (
    AllowInfNan,
    BaseModel,
    BeforeValidator,
    ConfigDict,
    Discriminator,
    Field,
    Strict,
    Tag,
)
from pydantic_core import PydanticCustomError

MAX_BATCH = 10_000

Number = Annotated[float, Strict(), AllowInfNan(False)]
Weight = Annotated[float, Strict(), AllowInfNan(False), Field(ge=0)]


def _integer(value: Any) -> Any:
    """JSON Schema's integer: 3 and 3.0, never true or "3"."""
    if isinstance(value, float) and value.is_integer():
        return int(value)
    return value


Integer = Annotated[int, BeforeValidator(_integer), Strict()]
"""An integer without bounds; for bounds use :func:`integer`."""


def integer(**field: Any) -> Any:
    """:data:`Integer` with bounds and ``Field`` options: ``integer(ge=1, le=64)``.

    The bounds come before the coercion so that they belong to the int schema itself and
    show in the JSON Schema as ``minimum``/``maximum``: after it (as in
    ``Annotated[Integer, Field(ge=1)]``) they are checked alike but appear as the
    non-standard ``ge``/``le``, which /docs and generated clients ignore.
    """
    return Annotated[int, Strict(), Field(**field), BeforeValidator(_integer)]


Bool = Annotated[bool, Strict()]
Text = Annotated[str, Strict()]
NStarts = integer(ge=1, le=64, description="start from the n best grid nodes and keep the "
                  "best answer")
NodesPerAxis = integer(ge=2)


class _Message(BaseModel):
    model_config = ConfigDict(extra="forbid")


class PositionalQuery(_Message):
    """A completion query by position: null marks a missing component."""

    x: list[Number | None] = Field(
        min_length=1, description="the D components; null where the value is missing")
    c: list[Weight] = Field(None, min_length=1, description=(  # type: ignore[assignment]
        "weights >= 0, one per component; default 1 where x is given, 0 where null"))
    s0: list[Number] = Field(None, min_length=1,  # type: ignore[assignment]
                             description="start location on the manifold (d numbers)")
    n_starts: NStarts = None  # type: ignore[assignment]


class NamedQuery(_Message):
    """A completion query by dimension name."""

    given: dict[str, Number] = Field(description="target values by dimension name")
    weights: dict[str, Weight] = Field(None, description=(  # type: ignore[assignment]
        "weights by dimension name; default 1 for given dimensions, 0 for the rest"))
    s0: list[Number] = Field(None, min_length=1,  # type: ignore[assignment]
                             description="start location on the manifold (d numbers)")
    n_starts: NStarts = None  # type: ignore[assignment]


def _form(value: Any) -> str:
    return "named" if isinstance(value, dict) and "given" in value else "positional"


FORM_ERROR = "query_form"
"""The error type of a query with both forms' fields or neither (its message says it all)."""


def _one_form(value: Any) -> Any:
    """Refuse a query that has both ``x`` and ``given``, or neither, naming both forms
    (the discriminator alone would say "x: Extra inputs are not permitted" for the one,
    "x: Field required" for the other)."""
    if isinstance(value, dict) and ("x" in value) == ("given" in value):
        raise PydanticCustomError(FORM_ERROR, (
            "give either x (with c) or given (with weights), not both" if "x" in value else
            "give x (the D components, null where missing; optional weights c) or given "
            "(values by dimension name; optional weights)"))
    return value


CompletionQuery = Annotated[
    Annotated[PositionalQuery, Tag("positional")] | Annotated[NamedQuery, Tag("named")],
    Discriminator(_form), BeforeValidator(_one_form),
]


class BatchRequest(_Message):
    """Up to 10,000 completion queries, answered in order."""

    queries: list[CompletionQuery] = Field(min_length=1, max_length=MAX_BATCH)


class CompletionReply(_Message):
    """The completed vector, by position and by name, and how the search went."""

    x: list[Number] = Field(description="the completed D-vector")
    values: dict[str, Number] = Field(description="the same vector by dimension name")
    s: list[Number] = Field(description="best-match location on the manifold (d numbers)")
    residual: Weight = Field(description="weighted squared distance that was minimised")
    iterations: Integer = Field(ge=0)
    converged: Bool
    underdetermined: Bool = Field(description="fewer positive weights than the intrinsic "
                                  "dimension: the answer is one of many")


class BatchReply(_Message):
    results: list[CompletionReply]


class ModelUpload(_Message):
    """A PSOM model: node positions per axis, prototypes in C order of the grid."""

    format: Literal["sensorimotor.psom"] = None  # type: ignore[assignment]
    version: Literal[1] = None  # type: ignore[assignment]
    nodes: list[Annotated[list[Number], Field(min_length=2, max_length=1000)]] = Field(
        min_length=1, max_length=12, description="one array of node positions per grid axis "
        "(the PSOM server serves at most SENSORIMOTOR_PSOM_MAX_AXES of them, 8 by default)")
    prototypes: list[Annotated[list[Number], Field(min_length=1, max_length=4096)]] = Field(
        min_length=2, description="prod(n_i) rows of D numbers, C order (last axis fastest)")
    dims: list[Annotated[Text, Field(min_length=1, max_length=64)]] | None = Field(
        None, description="names of the D dimensions (default x0, x1, ...)")
    options: dict[str, Any] = Field(None, description=(  # type: ignore[assignment]
        "PSOM options: margin, n_starts, max_iter, bounds"))
    metadata: dict[str, Any] = Field(None,  # type: ignore[assignment]
                                     description="free-form description")


class ModelInfo(_Message):
    name: Text
    intrinsic_dim: Integer = Field(ge=1, description="d, the manifold's dimension")
    embedding_dim: Integer = Field(ge=1, description="D, the length of a completed vector")
    grid_shape: list[NodesPerAxis]
    dims: list[Text] = Field(description="names of the D dimensions")
    n_nodes: Integer = Field(ge=2)
    content_hash: Text
    source: Literal["builtin", "uploaded"]


class ModelList(_Message):
    models: list[ModelInfo]


class ModelPutReply(_Message):
    created: Bool
    model: ModelInfo


class ErrorDetail(_Message):
    where: Text | None = None
    message: Text


class Error(_Message):
    code: Text = Field(description="machine-readable reason, e.g. unknown_model")
    status: Integer = Field(ge=400, le=599, description="the HTTP status")
    message: Text = Field(description="what is wrong and how to fix it")
    where: Text | None = Field(None, description="where the fault is, e.g. queries[3].x[2]")
    details: list[ErrorDetail] = None  # type: ignore[assignment]


class ErrorBody(_Message):
    error: Error


class Health(_Message):
    status: Literal["ok", "unavailable"]
    namespace: Text = None  # type: ignore[assignment]
    services: dict[str, Bool]


# Which schema each model mirrors (the agreement test walks this).
SCHEMA_OF: dict[str, Any] = {
    "completion-request": CompletionQuery,
    "completion-batch-request": BatchRequest,
    "completion-reply": CompletionReply,
    "completion-batch-reply": BatchReply,
    "model-upload": ModelUpload,
    "model-info": ModelInfo,
    "model-list": ModelList,
    "model-put-reply": ModelPutReply,
    "error": ErrorBody,
    "health": Health,
}
