"""Demonstrations that run against a running system (``sensorimotor demo ...``)."""
