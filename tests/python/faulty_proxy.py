#!/usr/bin/env python3
"""Stands between cosim and a real backend child process and corrupts one reply on purpose.

Usage: faulty_proxy.py MODE STEP PROGRAM [ARGS...], e.g.
    faulty_proxy.py nan 3 /path/to/cosim worker fluid
It starts PROGRAM ARGS as the real backend, passes every frame through unchanged in both
directions (coupler/PROTOCOL.md: one JSON line per request and per reply; the `hello` it
forwards offers base64 only, so no binary blob is ever sent), except the reply
to the `advance_fluid` request of step STEP, whose `loads.force_n` gets, by MODE:
  nan   a NaN as the y force on the second particle
  inf   +Inf as the x force on the first particle
so that the fluid side of a run can be given a non-finite output without changing the solver.
Only the standard library is used.
"""

import base64
import json
import struct
import subprocess
import sys

MODE, STEP = sys.argv[1], int(sys.argv[2])
child = subprocess.Popen(sys.argv[3:], stdin=subprocess.PIPE, stdout=subprocess.PIPE)


def corrupt(frame):
    raw = base64.b64decode(frame["loads"]["force_n"])
    values = list(struct.unpack("<%dd" % (len(raw) // 8), raw))
    if MODE == "nan":
        values[4] = float("nan")
    elif MODE == "inf":
        values[0] = float("inf")
    frame["loads"]["force_n"] = base64.b64encode(
        struct.pack("<%dd" % len(values), *values)).decode("ascii")
    return json.dumps(frame, separators=(",", ":")) + "\n"


for line in sys.stdin.buffer:
    request = json.loads(line)
    if request.get("type") == "hello":
        # Line-by-line forwarding: keep the child on base64 bulk arrays (no binary blobs).
        request.pop("bulk", None)
        line = (json.dumps(request, separators=(",", ":")) + "\n").encode("utf-8")
    child.stdin.write(line)
    child.stdin.flush()
    reply = child.stdout.readline()
    if not reply:
        break
    if (request.get("type") == "advance_fluid" and request["control"]["step"] == STEP):
        frame = json.loads(reply)
        if frame.get("type") == "fluid_advanced":
            reply = corrupt(frame).encode("utf-8")
    sys.stdout.buffer.write(reply)
    sys.stdout.buffer.flush()
    if request.get("type") == "shutdown":
        break
child.stdin.close()
sys.exit(child.wait())
