"""An HTTP client of sensorimotor's gateway in the standard library alone (``urllib``).

What a program does to use the PSOM associative memory over HTTP:

1. complete a partial vector by name: the redundant arm's joint angles for a tool position,
   once freely and once with a soft constraint (a dimension given with a small weight);
2. send several completions in one batch;
3. read the error document of a refused request
   (``{"error": {"code", "status", "message", "where"}}``).

Run it beside a running system::

    sensorimotor up &
    python docs/examples/http_client.py [--url http://127.0.0.1:8000]

Exit code 0 when every answer came as expected, 1 otherwise.
"""

from __future__ import annotations

import argparse
import json
import sys
import urllib.error
import urllib.request

TARGET = {"x": 0.3, "y": 1.2, "z": 0.0}  # a tool position of the redundant arm (m)
# the distal link vertical: given as 0 with a weight small against the position's 1
VERTICAL = {"given": {**TARGET, "distal_from_vertical": 0.0},
            "weights": {"distal_from_vertical": 0.001}}


class GatewayError(Exception):
    """The gateway refused a request; ``code`` and ``status`` are from its error document."""

    def __init__(self, status: int, code: str, message: str) -> None:
        super().__init__(f"{code} ({status}): {message}")
        self.status, self.code = status, code


def post(url: str, body: dict, timeout: float) -> dict:
    """POST ``body`` as JSON; the parsed answer, or raise :class:`GatewayError`."""
    request = urllib.request.Request(url, data=json.dumps(body).encode(), method="POST",
                                     headers={"Content-Type": "application/json"})
    try:
        with urllib.request.urlopen(request, timeout=timeout) as response:
            return json.load(response)
    except urllib.error.HTTPError as error:
        try:
            document = json.load(error)["error"]
        except (ValueError, KeyError, TypeError):
            raise GatewayError(error.code, "unknown", error.reason) from None
        raise GatewayError(document["status"], document["code"], document["message"]) from None


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--url", default="http://127.0.0.1:8000",
                        help="the gateway (default http://127.0.0.1:8000)")
    parser.add_argument("--timeout", type=float, default=30.0, metavar="S",
                        help="seconds to wait for each answer (default 30)")
    args = parser.parse_args(argv)
    complete = f"{args.url}/v1/models/redundant-arm/complete"
    try:
        free = post(complete, {"given": TARGET}, args.timeout)
        vertical = post(complete, VERTICAL, args.timeout)
        for name, answer in (("free", free), ("distal link vertical", vertical)):
            joints = ", ".join(f"{answer['values'][f'theta{i}']:+.3f}" for i in range(4))
            print(f"{name:21}: joints ({joints}) rad, distal link "
                  f"{answer['values']['distal_from_vertical']:+.3f} from vertical")
        batch = post(f"{complete}-batch", {"queries": [{"given": TARGET}, VERTICAL]},
                     args.timeout)
        print(f"batch of {len(batch['results'])}: residuals "
              + ", ".join(f"{r['residual']:.1e}" for r in batch["results"]))
    except GatewayError as error:
        print(f"error: the gateway refused: {error}", file=sys.stderr)
        return 1
    except OSError as error:  # URLError, a timeout, a connection closed without an answer
        print(f"error: {error} (is the system up at {args.url}?)", file=sys.stderr)
        return 1
    try:  # a value missing where its weight is > 0: refused with a reason
        post(complete, {"given": {"x": 0.3}, "weights": {"y": 1.0}}, args.timeout)
    except GatewayError as error:
        print(f"refused as expected: {error}")
        return 0
    print("error: an invalid query was answered", file=sys.stderr)
    return 1


if __name__ == "__main__":
    sys.exit(main())
