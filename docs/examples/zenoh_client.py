"""A Zenoh client of sensorimotor in plain ``zenoh`` and ``json``: no sensorimotor import.

What a program in any language with a Zenoh binding does to use the system:

1. open a client session to the router (``sensorimotor up`` starts it on
   ``tcp/127.0.0.1:7447``), multicast scouting off as the system's own sessions;
2. subscribe to a publication, here the PSOM server's exchange records (the arm's state,
   ``<ns>/arm/puma/state``, is subscribed to the same way);
3. query a queryable, here a completion of the ``puma-ik`` model, and read the reply or
   the error document (``schemas/error.json``) the service answered.

Run it beside a running system::

    sensorimotor up &
    python docs/examples/zenoh_client.py [--connect tcp/127.0.0.1:7447] [--namespace NS]

Exit code 0 when the completion was answered and its exchange record arrived, 1 otherwise.
"""

from __future__ import annotations

import argparse
import json
import sys
import threading
import time

import zenoh

# A tool pose of the PUMA: position x, y, z (m), approach vector a, normal vector n.
POSE = {"x": 0.6579, "y": -0.0197, "z": -0.0314, "ax": 0.9853, "ay": 0.0331, "az": -0.1677,
        "nx": -0.1696, "ny": 0.313, "nz": -0.9345}


def open_client(endpoint: str) -> zenoh.Session:
    config = zenoh.Config()
    config.insert_json5("mode", '"client"')
    config.insert_json5("connect/endpoints", json.dumps([endpoint]))
    config.insert_json5("scouting/multicast/enabled", "false")
    return zenoh.open(config)


def complete(session: zenoh.Session, key: str, query: dict, timeout: float) -> dict:
    """The first reply to ``query`` at ``key``: the answer, or raise with the error's message."""
    payload = json.dumps(query).encode()
    for reply in session.get(key, payload=payload, timeout=timeout):
        if reply.ok is not None:
            return json.loads(reply.ok.payload.to_bytes())
        body = reply.err.payload.to_bytes()
        try:
            error = json.loads(body)["error"]
            raise RuntimeError(f"{error['code']} ({error['status']}): {error['message']}")
        except (ValueError, KeyError, TypeError):
            raise RuntimeError(f"error reply: {body[:200]!r}") from None
    raise RuntimeError(f"no service answered {key} within {timeout:g} s: is the system up?")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--connect", default="tcp/127.0.0.1:7447", metavar="ENDPOINT",
                        help="the Zenoh router (default tcp/127.0.0.1:7447)")
    parser.add_argument("--namespace", default="sensorimotor", metavar="NS",
                        help="the system's key prefix (default sensorimotor)")
    parser.add_argument("--timeout", type=float, default=10.0, metavar="S",
                        help="seconds to wait for the reply and the record (default 10)")
    args = parser.parse_args(argv)
    ns = args.namespace

    recorded, seen = threading.Event(), []

    def on_exchange(sample: zenoh.Sample) -> None:  # runs on a Zenoh thread: keep it short
        record = json.loads(sample.payload.to_bytes())
        if record.get("model") == "puma-ik" and not recorded.is_set():
            seen.append(f"exchange on {sample.key_expr}: {record['operation']} answered in "
                        f"{record['latency_ms']:.2f} ms")
            recorded.set()

    with open_client(args.connect) as session:
        # kept in a name: the subscription lasts as long as the subscriber object
        subscriber = session.declare_subscriber(f"{ns}/exchange/psom/**", on_exchange)
        key, query = f"{ns}/psom/puma-ik/complete", {"given": POSE}
        try:
            answer = complete(session, key, query, args.timeout)
            angles = ", ".join(f"theta{i} {answer['values'][f'theta{i}']:+.3f}"
                               for i in range(1, 7))
            print(f"joint angles (rad): {angles}; residual {answer['residual']:.2e}")
            # A publisher learns of a new subscriber asynchronously, so what it publishes
            # right after the declaration may not reach it: a subscription is for what goes
            # on being published. Here: ask again every half second until a record arrives.
            deadline = time.monotonic() + args.timeout
            while not recorded.wait(0.5) and time.monotonic() < deadline:
                complete(session, key, query, args.timeout)
        except RuntimeError as error:
            print(f"error: {error}", file=sys.stderr)
            return 1
        finally:
            subscriber.undeclare()
    if not recorded.is_set():
        print("error: no exchange record arrived", file=sys.stderr)
        return 1
    print(seen[0])
    return 0


if __name__ == "__main__":
    sys.exit(main())
