"""The arm simulator service: both arms and the toy table in pybullet, over Zenoh.

See :mod:`~sensorimotor_services.arm_sim.service` for its keys and messages.
"""
