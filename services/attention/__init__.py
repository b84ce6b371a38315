"""The attention service: hand images -> fingertips (zoom cascade) -> hand posture (PSOM).

See :mod:`~sensorimotor_services.attention.service` for its keys and messages.
"""
