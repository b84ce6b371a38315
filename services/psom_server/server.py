"""The PSOM associative-memory server: named models, completions, uploads, over Zenoh.

Queryables (``<ns>`` is the namespace, ``<model>`` a model name):

=====================================  ==============================  =====================
key                                    request -> reply (schemas)      lane
=====================================  ==============================  =====================
``<ns>/psom/models``                   none -> model-list              fast
``<ns>/psom/<model>/info``             none -> model-info              fast
``<ns>/psom/<model>/complete``         completion-request -> -reply    fast (threads)
``<ns>/psom/<model>/complete-batch``   completion-batch-request/-reply slow (processes)
``<ns>/psom/<model>/put``              model-upload -> model-put-reply admin
``<ns>/psom/<model>/delete``           none -> model-delete-reply      admin
=====================================  ==============================  =====================

Errors come back as ``reply_err`` with an ``error`` message: ``unknown_model``
(404), ``invalid_request``/``invalid_query``/``invalid_model`` (422), ``overloaded`` (503).
"""

from __future__ import annotations

from typing import Any

from sensorimotor.service import keys as K
from sensorimotor.service.base import FAST, SLOW, Request, Service, ServiceOptions
from sensorimotor.service.config import ZenohSettings
from sensorimotor_services.psom_server import queries
from sensorimotor_services.psom_server.batch import BatchProcesses
from sensorimotor_services.psom_server.errors import UnknownModelError
from sensorimotor_services.psom_server.settings import ModelLimits, PsomServerSettings
from sensorimotor_services.psom_server.store import ModelStore, ServedModel, builtin_factories

ADMIN = "admin"
SERVICE_NAME = K.PSOM_SERVICE


class PsomServer(Service):
    """Serves the models of a :class:`ModelStore` (see the module documentation)."""

    name = SERVICE_NAME

    def __init__(self, zenoh_settings: ZenohSettings, settings: PsomServerSettings | None = None,
                 *, store: ModelStore | None = None, limits: ModelLimits | None = None) -> None:
        self.settings = settings or PsomServerSettings()
        super().__init__(zenoh_settings, ServiceOptions(
            lanes={FAST: self.settings.workers, SLOW: self.settings.batch_processes, ADMIN: 1},
            max_pending=self.settings.max_pending,
            max_request_bytes=self.settings.max_request_bytes,
            validate_replies=self.settings.validate_replies))
        self.store = store or ModelStore(
            self.settings.resolved_models_dir(),
            builtin_factories() if self.settings.builtins else {}, limits or ModelLimits())
        self.batches: BatchProcesses | None = None

    def describe(self) -> str:
        return (f"{len(self.store.names())} models ({', '.join(self.store.names())}), "
                f"models folder {self.store.folder}")

    def setup(self) -> None:
        self.store.load()
        self.batches = BatchProcesses(self.settings.batch_processes,
                                      validate_replies=self.settings.validate_replies,
                                      limits=self.store.limits)
        k = self.keys
        # read-only: any payload is ignored (parse=False), like a body on an HTTP GET
        self.queryable(k.psom_models(), self.list_models, operation=K.OP_MODELS,
                       reply_schema="model-list", parse=False)
        self.queryable(k.psom_any_model(K.OP_MODEL_GET), self.model_info,
                       operation=K.OP_MODEL_GET, reply_schema="model-info", parse=False)
        self.queryable(k.psom_any_model(K.OP_COMPLETE), self.complete, operation=K.OP_COMPLETE,
                       request_schema="completion-request", reply_schema="completion-reply")
        self.queryable(k.psom_any_model(K.OP_COMPLETE_BATCH), self.complete_batch,
                       operation=K.OP_COMPLETE_BATCH, lane=SLOW, parse=False)
        self.queryable(k.psom_any_model(K.OP_MODEL_PUT), self.put_model,
                       operation=K.OP_MODEL_PUT, reply_schema="model-put-reply", lane=ADMIN)
        self.queryable(k.psom_any_model(K.OP_MODEL_DELETE), self.delete_model,
                       operation=K.OP_MODEL_DELETE, reply_schema="model-delete-reply",
                       lane=ADMIN)

    def interrupt(self) -> None:
        if self.batches is not None:
            self.batches.close()

    # -- handlers ---------------------------------------------------------------------------
    def _model(self, request: Request) -> ServedModel:
        name = self.keys.psom_model_of_key(request.key)
        request.model = name
        return self.store.get(name)

    def list_models(self, request: Request) -> dict[str, Any]:
        return {"models": [m.info() for m in self.store.all()]}

    def model_info(self, request: Request) -> dict[str, Any]:
        return self._model(request).info()

    def complete(self, request: Request) -> dict[str, Any]:
        model = self._model(request)
        prepared = queries.prepare(model, [request.body], limits=self.store.limits)
        return queries.replies(model, queries.complete(model, prepared))[0]

    def complete_batch(self, request: Request) -> bytes:
        model = self._model(request)
        assert self.batches is not None
        try:
            outcome = self.batches.run(model, request.raw)
        except Exception as exc:
            request.parsed = bool(getattr(exc, "parsed", False))
            raise
        request.parsed = outcome.parsed
        return outcome.payload

    def put_model(self, request: Request) -> dict[str, Any]:
        name = self.keys.psom_model_of_key(request.key)
        request.model = name
        model, created = self.store.put(name, request.body)
        self.log.info("model %s %s: %s", name, "added" if created else "replaced",
                      model.content_hash)
        return {"created": created, "model": model.info()}

    def delete_model(self, request: Request) -> dict[str, str]:
        name = self.keys.psom_model_of_key(request.key)
        request.model = name
        if name not in self.store.names():
            raise UnknownModelError(name, self.store.names())
        self.store.delete(name)
        self.log.info("model %s deleted", name)
        return {"deleted": name}
