#!/usr/bin/env python3
"""A DEM-side backend for cosim in Python with only the standard library.

It proves the process protocol (coupler/PROTOCOL.md) is language-neutral: cosim starts it as a
child process, and it speaks JSON Lines frames on stdin/stdout. The particles move with
prescribed constant velocity (their initial `velocity_m_s` from the scene), whatever the
hydrodynamic loads; their occupancy of the fluid grid is computed here by sub-cell point
sampling (SAMPLES^3 points per cut cell), at the cell centres and the three face families.

Use it from a scene:

    [transport.dem]
    process = ["python3", "prescribed_dem.py"]

Only what the protocol needs is here; see PROTOCOL.md for every frame and field.
"""

import base64
import json
import math
import struct
import sys

SCHEMA_VERSION = "0.2.0"
SAMPLES = 4  # sample points per axis per cut cell


def f64s(values):
    """Base64 of little-endian f64 values (the schema's F64Array)."""
    return base64.b64encode(struct.pack("<%dd" % len(values), *values)).decode("ascii")


def u32s(values):
    """Base64 of little-endian u32 values (the schema's U32Array)."""
    return base64.b64encode(struct.pack("<%dI" % len(values), *values)).decode("ascii")


def send(frame):
    sys.stdout.write(json.dumps(frame, separators=(",", ":")))
    sys.stdout.write("\n")
    sys.stdout.flush()


class PrescribedDem:
    """Spheres in uniform motion, with their occupancy on the fluid grid."""

    def __init__(self, particles):
        self.ids = [p["id"] for p in particles]
        self.radius = [0.5 * p["diameter_m"] for p in particles]
        self.density = [p["density_kg_m3"] for p in particles]
        self.pos = [list(p["position_m"]) for p in particles]
        self.vel = [list(p.get("velocity_m_s", [0.0, 0.0, 0.0])) for p in particles]
        self.omega = [list(p.get("angular_velocity_rad_s", [0.0, 0.0, 0.0])) for p in particles]
        self.grid = None

    def properties(self):
        vol = [4.0 / 3.0 * math.pi * r ** 3 for r in self.radius]
        return {
            "ids": u32s(self.ids),
            "density_kg_m3": f64s(self.density),
            "volume_m3": f64s(vol),
            "mass_kg": f64s([v * d for v, d in zip(vol, self.density)]),
            # No contacts: any sub-step is stable; ask for one per fluid step.
            "stable_dt_sub_s": 1.0,
        }

    def kinematics(self, step):
        flat = lambda rows: [x for row in rows for x in row]
        return {
            "step": step,
            "ids": u32s(self.ids),
            "positions_m": f64s(flat(self.pos)),
            "velocities_m_s": f64s(flat(self.vel)),
            "angular_velocities_rad_s": f64s(flat(self.omega)),
            "orientations": f64s([0.0, 0.0, 0.0, 1.0] * len(self.ids)),
        }

    def occupancy(self, step):
        g = self.grid
        locs = {"centre": None, "face_x": 0, "face_y": 1, "face_z": 2}
        out = {"step": step}
        for name, face in locs.items():
            out[name] = self.fractions(g, face)
        return out

    def fractions(self, g, face):
        n, h, origin, periodic = g["n"], g["spacing_m"], g["origin_m"], g["periodic"]
        dims = list(n)
        if face is not None and not periodic[face]:
            dims[face] += 1
        offset = [0.5, 0.5, 0.5]
        if face is not None:
            offset[face] = 0.0
        # Runs of consecutive cells of one particle (the schema's SparseFractions form):
        # run_particle, run_cell (first cell) and run_len per run, fraction per entry.
        run_p, run_c, run_n, fracs = [], [], [], []
        for p, (c, r) in enumerate(zip(self.pos, self.radius)):
            entries = []
            ranges = []
            for a in range(3):
                x = (c[a] - origin[a]) / h - offset[a] + 0.5
                ranges.append(range(math.floor(x - r / h), math.floor(x + r / h) + 1))
            for k in ranges[2]:
                for j in ranges[1]:
                    for i in ranges[0]:
                        idx = [i, j, k]
                        wrapped = []
                        for a in range(3):
                            if periodic[a]:
                                wrapped.append(idx[a] % dims[a])
                            elif 0 <= idx[a] < dims[a]:
                                wrapped.append(idx[a])
                            else:
                                break
                        if len(wrapped) < 3:
                            continue
                        lo = [origin[a] + (idx[a] + offset[a] - 0.5) * h - c[a] for a in range(3)]
                        f = box_fraction(lo, h, r)
                        if f > 0.0:
                            lin = wrapped[0] + dims[0] * (wrapped[1] + dims[1] * wrapped[2])
                            entries.append((lin, f))
            entries.sort()
            for lin, f in entries:
                if run_p and run_p[-1] == p and run_c[-1] + run_n[-1] == lin:
                    run_n[-1] += 1
                else:
                    run_p.append(p)
                    run_c.append(lin)
                    run_n.append(1)
                fracs.append(f)
        return {"dims": dims, "run_particle": u32s(run_p), "run_cell": u32s(run_c),
                "run_len": u32s(run_n), "fraction": f64s(fracs)}

    def advance(self, control):
        dt = control["dt_s"]
        for x, v in zip(self.pos, self.vel):
            for a in range(3):
                x[a] += v[a] * dt
        return {
            "kinematics": self.kinematics(control["step"] + 1),
            "occupancy": self.occupancy(control["step"] + 1),
            "diagnostics": {
                "step": control["step"],
                "contact_count": 0,
                "max_overlap_ratio": 0.0,
                "n_sub": control["n_sub"],
                "stage_time_s": {},
            },
        }


def box_fraction(lo, h, r):
    """Fraction of the cube [lo, lo + h]^3 (relative to the sphere centre) inside radius r."""
    near = far = 0.0
    for a in range(3):
        l, u = lo[a], lo[a] + h
        d = l if l > 0 else (-u if u < 0 else 0.0)
        near += d * d
        far += max(abs(l), abs(u)) ** 2
    r2 = r * r
    if near >= r2:
        return 0.0
    if far <= r2:
        return 1.0
    s = h / SAMPLES
    inside = 0
    for c in range(SAMPLES):
        z = lo[2] + (c + 0.5) * s
        for b in range(SAMPLES):
            y = lo[1] + (b + 0.5) * s
            for a in range(SAMPLES):
                x = lo[0] + (a + 0.5) * s
                if x * x + y * y + z * z <= r2:
                    inside += 1
    return inside / SAMPLES ** 3


def serve(backend_factory=PrescribedDem):
    """The protocol loop: hello → welcome, then one reply per request until shutdown."""
    dem = None
    step = 0
    for line in sys.stdin:
        frame = json.loads(line)
        kind = frame["type"]
        try:
            if kind == "hello":
                if frame["side"] != "dem":
                    raise ValueError("this backend serves the dem side, not " + frame["side"])
                dem = backend_factory(frame["particles"])
                send({
                    "type": "welcome",
                    "hello": {
                        "schema_version": SCHEMA_VERSION,
                        "side": "dem",
                        "backend": "prescribed_dem.py",
                        "backend_version": "1",
                    },
                    "properties": dem.properties(),
                })
            elif kind == "start_dem":
                dem.grid = frame["grid"]
                send({"type": "dem_started", "kinematics": dem.kinematics(0),
                      "occupancy": dem.occupancy(0)})
            elif kind == "advance_dem":
                step = frame["control"]["step"]
                reply = dem.advance(frame["control"])
                reply["type"] = "dem_advanced"
                send(reply)
            elif kind == "shutdown":
                send({"type": "bye"})
                return
            else:
                raise ValueError("unexpected request " + kind)
        except Exception as e:  # report, and let the coupler stop the run
            send({"type": "error", "step": step, "detail": "%s: %s" % (type(e).__name__, e)})


if __name__ == "__main__":
    serve()
