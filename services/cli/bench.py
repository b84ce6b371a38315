"""``sensorimotor bench NAME``: benchmarks that print JSON."""

from __future__ import annotations

import importlib
import importlib.util
import json

from sensorimotor_services.bench import BENCHMARKS
from sensorimotor_services.common import output_file, write_output


def register(subparsers) -> None:
    parser = subparsers.add_parser(
        "bench", help="run a benchmark and print its JSON",
        description="Run a benchmark; it prints one JSON document (and writes it with --json).")
    sub = parser.add_subparsers(dest="bench", metavar="BENCHMARK", required=True)
    for name, module_name in BENCHMARKS.items():
        if importlib.util.find_spec(module_name) is None:
            continue
        module = importlib.import_module(module_name)
        p = sub.add_parser(name, help=module.DESCRIPTION, description=module.DESCRIPTION)
        p.add_argument("--json", metavar="FILE", type=output_file,
                       help="also write the JSON document here")
        module.add_arguments(p)
        p.set_defaults(func=_runner(module))


def _runner(module):
    def run(args) -> int:
        result = module.run(args)
        text = json.dumps(result, indent=2)
        print(text)
        if args.json:
            write_output(args.json, text + "\n")
        return 0
    return run
