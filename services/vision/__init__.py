"""The vision service: table camera images -> recognised and located toys, over Zenoh.

See :mod:`~sensorimotor_services.vision.service` for its keys and messages.
"""
