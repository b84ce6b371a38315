"""``sensorimotor recordings info|recover FILE``: look into and repair MCAP recordings."""

from __future__ import annotations

import json
from pathlib import Path

from sensorimotor.recording import McapScan, NotARecordingError, recover, resolve_parts
from sensorimotor.recording.errors import InvalidRecordingOptionError
from sensorimotor.recording.info import format_info, summarize
from sensorimotor.recording.reader import damaged
from sensorimotor_services.common import check_output
from sensorimotor_services.recorder.golden import SETS, make_golden


def register(subparsers) -> None:
    parser = subparsers.add_parser(
        "recordings", help="summarise, recover or make MCAP recordings",
        description="Summarise an MCAP recording (like 'mcap info'), write a complete copy "
                    "of every complete chunk of one that lost its footer, or make the golden "
                    "recordings the test suite replays.")
    sub = parser.add_subparsers(dest="recordings_command", metavar="ACTION", required=True)

    info = sub.add_parser("info", help="channels, schemas, message counts, time range",
                          description="Summarise FILE (a rotated recording: its base name).")
    info.add_argument("file", metavar="FILE",
                      help="the MCAP recording (a rotated one: its base name)")
    info.add_argument("--json", action="store_true", help="print the summary as JSON")
    info.set_defaults(func=_info)

    rec = sub.add_parser("recover", help="copy every complete chunk into a finished file",
                         description="Read FILE front to back (it may have no footer, e.g. "
                                     "after SIGKILL) and write every readable chunk to OUTPUT, "
                                     "never over FILE. For a rotated recording give its base "
                                     "name: each part without a footer, or with corrupt "
                                     "chunks, is recovered beside itself.")
    rec.add_argument("file", metavar="FILE",
                     help="the damaged MCAP recording (a rotated one: its base name)")
    rec.add_argument("-o", "--output", metavar="OUTPUT",
                     help="where to write (default: FILE's name with .recovered)")
    rec.add_argument("--overwrite", action="store_true",
                     help="replace OUTPUT if it exists (by default an existing OUTPUT is "
                          "refused; FILE itself always is)")
    rec.set_defaults(func=_recover)

    gold = sub.add_parser(
        "golden", help="make the golden recordings the test suite replays",
        description="For each fixed set of requests (PSOM completions, errors and model "
                    "changes over HTTP and Zenoh; the reach demo's arm, vision and PSOM "
                    "traffic), start a fresh system with the recorder, "
                    "send the set, and write OUT/NAME.mcap and OUT/NAME.json (its records). "
                    "Run it deliberately when an answer is meant to change.")
    gold.add_argument("--out", default="recordings", metavar="DIR",
                      help="where to write (default recordings/)")
    gold.add_argument("--set", action="append", dest="sets", metavar="NAME", choices=list(SETS),
                      help=f"only this set (repeatable; default all: {', '.join(SETS)})")
    gold.set_defaults(func=_golden)


def refuse_empty(path: str | Path) -> None:
    """Raise :class:`NotARecordingError` if the recording (every part of it) has no bytes:
    an empty file is no MCAP recording, not one to recover."""
    parts = resolve_parts(path)
    if all(part.stat().st_size == 0 for part in parts):
        detail = "the file is empty" if len(parts) == 1 else f"its {len(parts)} parts are empty"
        raise NotARecordingError(path, detail)


def _info(args) -> int:
    refuse_empty(args.file)
    info = summarize(args.file)
    print(json.dumps(info.as_dict(), indent=2) if args.json else format_info(info))
    return 0


def _recover(args) -> int:
    refuse_empty(args.file)
    parts = resolve_parts(args.file)
    if len(parts) == 1:
        _recover_one(parts[0], args.output, args.overwrite)
        return 0
    if args.output:
        raise InvalidRecordingOptionError(
            f"{args.file} is a rotated recording of {len(parts)} parts: drop -o, each part is "
            "recovered beside itself")
    damaged = [part for part in parts if _needs_recovery(part)]
    for part in damaged:
        _recover_one(part, None, args.overwrite)
    if not damaged:
        print(f"every one of the {len(parts)} parts of {args.file} is complete: nothing to do")
    else:  # the recovered parts are not named as parts: say how to put them in place
        moves = "; ".join(f"mv {p.with_name(f'{p.stem}.recovered{p.suffix}')} {p}"
                          for p in damaged)
        print(f"to read {args.file} whole with the recovered parts, put each in place of its "
              f"original (which is kept until then): {moves}")
    return 0


def _needs_recovery(part: Path) -> bool:
    """Whether a part lacks its footer or is damaged (read through to know)."""
    scan = McapScan(part)
    for _ in scan:
        pass
    return not scan.complete or bool(damaged([scan]))


def _recover_one(path: Path, output: str | None, overwrite: bool) -> None:
    report = recover(path, output, overwrite=overwrite)
    state = "was complete" if report.was_complete else (
        f"had no footer ({report.problem}; {report.lost_bytes} bytes after the last "
        "complete record dropped)")
    if report.corrupt_chunks:
        state += f"; {report.corrupt_chunks} corrupt chunk(s) skipped, their messages lost"
    if report.unaccounted_chunks:
        state += f"; {report.unaccounted_chunks} chunk(s) its summary lists not found"
    if report.unaccounted_messages:
        state += (f"; {report.unaccounted_messages} message(s) more or fewer than its "
                  "summary counts")
    if report.corrupt_records:
        state += f"; {report.corrupt_records} corrupt record(s) outside chunks skipped"
    if report.hidden_chunks:
        state += (f"; {report.hidden_chunks} chunk(s) with a damaged opcode found by its "
                  "chunk index and copied")
    print(f"{report.source} {state}: wrote {report.messages} messages from "
          f"{report.chunks} chunks to {report.output}")


def _golden(args) -> int:
    check_output(args.out, folder=True)  # before the first system is started
    for name in args.sets or list(SETS):  # argparse checked every name before the first run
        path = make_golden(name, args.out)
        print(f"wrote {path} and {path.with_suffix('.json')}")
    return 0
