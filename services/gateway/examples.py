"""Request examples for the OpenAPI docs; each works when pasted against ``sensorimotor up``.

The PUMA pose is the forward kinematics of q = home + (0.2, -0.1, 0.15, 0.3, -0.2, 0.1) rad
(position in m, approach and normal unit vectors), rounded to 4 decimals.
"""

from __future__ import annotations

POSE = {"x": 0.6579, "y": -0.0197, "z": -0.0314, "ax": 0.9853, "ay": 0.0331, "az": -0.1677,
        "nx": -0.1696, "ny": 0.313, "nz": -0.9345}

NAMED = {"given": POSE}
NAMED_WEIGHTED = {"given": {"x": 0.6579, "y": -0.0197, "z": -0.0314},
                  "weights": {"x": 1.0, "y": 1.0, "z": 1.0}}
POSITIONAL = {"x": [None] * 6 + list(POSE.values())}
POSITIONAL_WEIGHTED = {"x": [None] * 6 + list(POSE.values()),
                       "c": [0.0] * 6 + [1.0] * 3 + [0.1] * 6}

COMPLETE = {
    "named": {"summary": "IK by name: the 9 pose components of puma-ik", "value": NAMED},
    "positional": {"summary": "IK by position: null for the 6 unknown angles",
                   "value": POSITIONAL},
    "weighted": {"summary": "position matters more than orientation (weights c)",
                 "value": POSITIONAL_WEIGHTED},
    "position-only": {"summary": "only x, y, z given: underdetermined (6 angles, 3 targets)",
                      "value": NAMED_WEIGHTED},
}

BATCH = {
    "two": {"summary": "two queries, one of each form",
            "value": {"queries": [NAMED, POSITIONAL]}},
}

UPLOAD = {
    "parabola": {
        "summary": "a 1-D model of the curve (u, u^2) with 3 nodes; PUT it as 'parabola'",
        "value": {"nodes": [[0.0, 0.5, 1.0]], "prototypes": [[0.0, 0.0], [0.5, 0.25], [1.0, 1.0]],
                  "dims": ["u", "u2"]},
    },
}
