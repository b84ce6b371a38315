"""``sensorimotor reproduce EXPERIMENT``: the paper's experiments beside their peers."""

from __future__ import annotations

import json
import sys
from pathlib import Path

from sensorimotor import experiments
from sensorimotor_services.common import check_output, non_negative_int, write_output


def register(subparsers) -> None:
    names = experiments.available()
    parser = subparsers.add_parser(
        "reproduce",
        help="reproduce one of the paper's experiments and print ours beside the paper's",
        description=(
            "Run one of the paper's experiments (seeded), print a table of our figures beside "
            "the paper's and the peers', and optionally write the JSON result and a picture. "
            "'all' runs every experiment; then --json and --plot name folders."
        ),
    )
    parser.add_argument("experiment", choices=[*names, "all"], metavar="EXPERIMENT",
                        help="one of: " + ", ".join([*names, "all"]) + " (on 2 cores about: "
                        "puma-position 10 s, puma-ik 25 s, redundant-arm and hand-posture 1 min, "
                        "objects 5.5 min, zoom 8 min, zoom-validation 5 min)")
    parser.add_argument("--json", metavar="FILE",
                        help="write the result JSON here (default: print it after the table)")
    parser.add_argument("--plot", metavar="FILE", help="write the picture (PNG) here")
    parser.add_argument("--seed", type=non_negative_int, default=0, metavar="N",
                        help="random seed (default 0)")
    parser.add_argument("--no-progress", action="store_true", help="no progress bars")
    parser.set_defaults(func=_run)


def _run(args) -> int:
    names = experiments.available() if args.experiment == "all" else [args.experiment]
    many = args.experiment == "all"
    for output in (args.json, args.plot):  # refused now, not after minutes of work
        if output:
            check_output(output, folder=many)
    for name in names:
        module = experiments.load(name)
        result = module.run(seed=args.seed, progress=not args.no_progress)
        print(module.format_table(result))
        print()
        if args.json:
            path = Path(args.json) / f"{name}.json" if many else Path(args.json)
            write_output(path, json.dumps(result, indent=2) + "\n")
        else:
            json.dump(result, sys.stdout)
            print()
        if args.plot:
            path = Path(args.plot) / f"{name}.png" if many else Path(args.plot)
            path.parent.mkdir(parents=True, exist_ok=True)
            module.plot(result, str(path))
    return 0
