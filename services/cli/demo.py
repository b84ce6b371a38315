"""``sensorimotor demo``: short demonstrations that print what the system does."""

from __future__ import annotations

import numpy as np

from sensorimotor.kinematics import puma
from sensorimotor.models import builtin
from sensorimotor_services.common import non_negative_int, positive_int


def register(subparsers) -> None:
    parser = subparsers.add_parser("demo", help="run a short demonstration",
                                   description="Run a short demonstration.")
    sub = parser.add_subparsers(dest="demo", metavar="DEMO", required=True)
    p = sub.add_parser(
        "completion", help="print a few PUMA completions from the PSOM",
        description="Build the 729-node PUMA PSOM from forward kinematics and complete a few "
                    "partial vectors: joint angles from a pose (inverse kinematics), and a pose "
                    "from joint angles (forward), errors checked by forward kinematics.")
    p.add_argument("--targets", type=positive_int, default=5, metavar="N",
                   help="random target poses (default 5)")
    p.add_argument("--seed", type=non_negative_int, default=0, metavar="N",
                   help="random seed (default 0)")
    p.set_defaults(func=completion_demo)
    from sensorimotor_services.demos import reach

    r = sub.add_parser(
        "reach", help="perception -> action: see the toys, reach above each with both arms",
        description="With the system up: the table camera sees the toys, the vision service "
                    "names and locates them, a PSOM completion turns a target above each into "
                    "joint angles, the arm simulator moves there; prints per object the class, "
                    "true class, target and reach errors (mm) and the image-to-command latency.")
    reach.add_arguments(r)
    r.set_defaults(func=reach.main)


def completion_demo(args) -> int:
    psom = builtin.puma_ik()
    rng = np.random.default_rng(args.seed)
    q_true = puma.sample_joints(args.targets, rng)
    X = puma.embed(q_true)
    X[:, :6] = np.nan  # inverse kinematics: give the 9 pose components, complete the angles
    out = psom.complete_batch(X)
    reached = puma.fk(out.x[:, :6]).position
    print(f"PUMA 560 inverse kinematics by PSOM completion ({np.prod(psom.grid_shape)} nodes, "
          f"{psom.D}-D embedding): given x, y, z, a, n; completed theta1..theta6")
    print(f"{'target x, y, z (m)':>26} | {'completed theta1..6 (deg)':>44} | error (mm)")
    for target, q, hit in zip(X[:, 6:9], out.x[:, :6], reached, strict=True):
        err = np.linalg.norm(hit - target) * 1e3
        angles = " ".join(f"{a:6.1f}" for a in np.rad2deg(q))
        print(f"{target[0]:8.3f}{target[1]:9.3f}{target[2]:9.3f} | {angles:>44} | {err:8.2f}")
    x, c = psom.named_query(given=dict(zip(puma.PUMA_DIMS[:6], puma.HOME, strict=True)))
    home = psom.complete(x, c)
    print("forward, by name: given theta1..theta6 = home pose -> x, y, z = "
          + ", ".join(f"{v:.4f}" for v in home.x[6:9])
          + f" m (forward kinematics: {', '.join(f'{v:.4f}' for v in puma.position(puma.HOME))})")
    return 0
