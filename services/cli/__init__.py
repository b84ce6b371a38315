"""The ``sensorimotor`` command line."""
