"""The PSOM associative-memory server: serves named PSOM models over Zenoh.

See :mod:`~sensorimotor_services.psom_server.server` for its keys and messages,
:mod:`~sensorimotor_services.psom_server.store` for how models are kept.
"""
