"""The service layer: Zenoh configuration, key expressions, messages and the service base.

- :mod:`~sensorimotor.service.config`: the one place that builds Zenoh configurations;
- :mod:`~sensorimotor.service.keys`: every key expression, under a namespace;
- :mod:`~sensorimotor.service.messages`: JSON Schemas (``schemas/``), strict parsing, validation;
- :mod:`~sensorimotor.service.base`: :class:`Service`, what every service is built on;
- :mod:`~sensorimotor.service.client`: queries with typed errors, liveliness;
- :mod:`~sensorimotor.service.errors`: errors that map to HTTP statuses.
"""
