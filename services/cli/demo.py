"""``sensorimotor demo``: short demonstrations that print what the system does."""

from __future__ import annotations


def register(subparsers) -> None:
    parser = subparsers.add_parser("demo", help="run a short demonstration",
                                   description="Run a short demonstration.")
    sub = parser.add_subparsers(dest="demo", metavar="DEMO", required=True)
    p = sub.add_parser("completion", help="print a few PUMA completions from the PSOM",
                       description="Build a PSOM of the PUMA arm and complete a few partial vectors.")
    p.set_defaults(func=lambda args: 0)
