#!/usr/bin/env python3
"""A DEM backend that misbehaves on purpose, for the process-transport fault tests.

Usage: faulty_dem.py MODE STEP, with MODE one of
  exit     print a message on stderr and exit with status 7 when asked for step STEP
  hang     stop answering at step STEP (sleep for an hour)
  garbage  answer step STEP with a line that is not a frame
  error    answer step STEP with an `error` frame
  version  announce schema version 9.0.0 in the handshake
  nan      send a NaN as the y velocity of the second particle at step STEP
  inf      send +Inf as the z angular velocity of the first particle at step STEP
It is otherwise the prescribed-motion example backend (examples/python/prescribed_dem.py).
"""

import os
import sys
import time

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "..",
                                "examples", "python"))
import prescribed_dem  # noqa: E402

MODE, STEP = sys.argv[1], int(sys.argv[2])


class Faulty(prescribed_dem.PrescribedDem):
    def advance(self, control):
        if control["step"] == STEP:
            if MODE == "exit":
                sys.stderr.write("faulty_dem: giving up at step %d on purpose\n" % STEP)
                sys.stderr.flush()
                sys.exit(7)
            if MODE == "hang":
                time.sleep(3600)
            if MODE == "garbage":
                sys.stdout.write("this is not json\n")
                sys.stdout.flush()
                return None
            if MODE == "error":
                raise RuntimeError("the contact solver diverged (on purpose)")
        reply = super().advance(control)
        if MODE == "nan" and control["step"] == STEP:
            flat = [x for row in self.vel for x in row]
            flat[4] = float("nan")
            reply["kinematics"]["velocities_m_s"] = prescribed_dem.f64s(flat)
        if MODE == "inf" and control["step"] == STEP:
            flat = [x for row in self.omega for x in row]
            flat[2] = float("inf")
            reply["kinematics"]["angular_velocities_rad_s"] = prescribed_dem.f64s(flat)
        return reply


if MODE == "version":
    prescribed_dem.SCHEMA_VERSION = "9.0.0"

_send = prescribed_dem.send


def send(frame):
    # `advance` returned None after writing garbage: send nothing more for this request.
    if frame.get("type") == "dem_advanced" and len(frame) == 1:
        return
    _send(frame)


prescribed_dem.send = send
_advance = Faulty.advance


def advance(self, control):
    r = _advance(self, control)
    return r if r is not None else {}


Faulty.advance = advance
prescribed_dem.serve(Faulty)
