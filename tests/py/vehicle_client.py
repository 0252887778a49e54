#!/usr/bin/env python3
"""A simple vehicle that speaks only keepsight's documented wire contract
(docs/PROTOCOL.md), written against the eclipse-zenoh Python package and
nothing from keepsight.

It flies its own kinematics: a unicycle at constant airspeed and altitude, a
coordinated-turn roll, a pan-tilt gimbal that integrates the commanded rates,
and a pinhole camera looking at a still target at the origin, with the frame
and sign conventions of docs/MODEL.md. It publishes `state` at 50 Hz and
`pixels` at 16 Hz (simulated time, `--speed` times faster than real time),
declares its liveliness token, applies every `cmd` it receives, queries the
`config` and `fleet` queryables once, and prints one JSON summary line.

Every message it receives (each `cmd`, the `config` and `fleet` replies)
and the first `state` and `pixels` it sends are validated against the
published JSON Schemas (docs/schemas/, generated from the Rust types) with
the standard `jsonschema` validator: a command that fails counts as a bad
command, a reply that fails is dropped, and `schema_errors` counts them all.
"""

import argparse
import json
import math
import os
import sys
import threading
import time

import jsonschema
import zenoh

G = 9.81


def rx(a):
    c, s = math.cos(a), math.sin(a)
    return [[1, 0, 0], [0, c, -s], [0, s, c]]


def ry(a):
    c, s = math.cos(a), math.sin(a)
    return [[c, 0, s], [0, 1, 0], [-s, 0, c]]


def rz(a):
    c, s = math.cos(a), math.sin(a)
    return [[c, -s, 0], [s, c, 0], [0, 0, 1]]


def mul(a, b):
    return [[sum(a[i][k] * b[k][j] for k in range(3)) for j in range(3)] for i in range(3)]


# Columns are the camera axes in the gimbal's FLU frame: x_c = -y_g, y_c = -z_g, z_c = x_g.
R_GC = [[0, 0, 1], [-1, 0, 0], [0, -1, 0]]


def pixel(roll, pitch, yaw, pan, tilt, d, f):
    """Pinhole projection (Eq. 4) of the world vector d from camera to target."""
    r = mul(mul(mul(mul(mul(rz(yaw), ry(-pitch)), rx(roll)), rz(pan)), ry(-tilt)), R_GC)
    pc = [sum(r[k][i] * d[k] for k in range(3)) for i in range(3)]  # R^T d
    if pc[2] <= 1e-6:
        return None
    return f * pc[0] / pc[2], f * pc[1] / pc[2]


SCHEMAS = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "..", "docs", "schemas")


def validator(stem):
    with open(os.path.join(SCHEMAS, f"{stem}.schema.json"), encoding="utf-8") as f:
        doc = json.load(f)
    cls = jsonschema.validators.validator_for(doc)
    cls.check_schema(doc)
    return cls(doc)


def open_client(endpoint):
    """A Zenoh client session to `endpoint`, multicast scouting off."""
    conf = zenoh.Config()
    conf.insert_json5("mode", '"client"')
    conf.insert_json5("connect/endpoints", json.dumps([endpoint]))
    conf.insert_json5("scouting/multicast/enabled", "false")
    return zenoh.open(conf)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--endpoint", required=True)
    ap.add_argument("--prefix", default="keepsight")
    ap.add_argument("--id", default="py1")
    ap.add_argument("--duration", type=float, default=40.0)
    ap.add_argument("--speed", type=float, default=4.0)
    a = ap.parse_args()

    session = open_client(a.endpoint)
    base = f"{a.prefix}/uav/{a.id}"
    lock = threading.Lock()
    inbox = []

    def on_cmd(sample):
        with lock:
            inbox.append(sample.payload.to_string())

    sub = session.declare_subscriber(f"{base}/cmd", on_cmd)
    token = session.liveliness().declare_token(f"{base}/alive")
    enc = zenoh.Encoding.APPLICATION_JSON
    check = {stem: validator(stem) for stem in ["cmd", "config", "fleet", "state", "pixels"]}
    schema_errors = []

    def valid(stem, msg):
        err = next(iter(check[stem].iter_errors(msg)), None)
        if err is not None:
            schema_errors.append(f"{stem}: {err.message}")
        return err is None

    V, H, F, W, HH = 16.0, 50.0, 700.0, 1280, 720
    x, y, yaw = -85.0, 0.0, math.pi / 2
    pan, tilt = -math.pi / 2, -math.atan2(H, 85.0)
    yaw_rate = pan_rate = tilt_rate = 0.0
    t, dt, seq, step = 0.0, 0.02, 0, 0
    frames, answered, bad, max_range = 0, 0, 0, 0.0
    modes = set()
    next_frame = 0.0
    start = time.monotonic()
    while t < a.duration:
        with lock:
            got, inbox[:] = list(inbox), []
        for text in got:
            try:
                c = json.loads(text)
                rates = [c["yaw_rate"], c["pan_rate"], c["tilt_rate"]]
                ok = valid("cmd", c) and c["schema"] == 1 and all(isinstance(r, (int, float)) and math.isfinite(r) for r in rates)
            except (ValueError, KeyError, TypeError):
                ok = False
            if not ok:
                bad += 1
                continue
            yaw_rate, pan_rate, tilt_rate = rates
            answered += 1
            modes.add(c["mode"])
        # Kinematics (Eq. 1) and the gimbal (Eq. 2), tilt kept in [-1.55, 0.17].
        x += V * math.cos(yaw) * dt
        y += V * math.sin(yaw) * dt
        yaw += yaw_rate * dt
        pan += pan_rate * dt
        tilt = min(max(tilt + tilt_rate * dt, -1.55), 0.17)
        t += dt
        step += 1
        roll = math.atan(-V * yaw_rate / G)
        max_range = max(max_range, math.hypot(x, y))
        state = {"schema": 1, "t": t, "roll": roll, "pitch": 0.0, "yaw": yaw, "pan": pan, "tilt": tilt,
                 "airspeed": V, "altitude": H, "x": x, "y": y, "target_x": 0.0, "target_y": 0.0}
        if step == 1:
            valid("state", state)
        session.put(f"{base}/state", json.dumps(state), encoding=enc)
        if t >= next_frame:
            next_frame += 1.0 / 16.0
            seq += 1
            frames += 1
            p = pixel(roll, 0.0, yaw, pan, tilt, [-x, -y, -H], F)
            msg = {"schema": 1, "t": t, "seq": seq, "detected": False, "f": F, "width": W, "height": HH}
            if p is not None and abs(p[0]) <= W / 2 and abs(p[1]) <= HH / 2:
                msg.update(detected=True, u=p[0], v=p[1])
            if seq == 1:
                valid("pixels", msg)
            session.put(f"{base}/pixels", json.dumps(msg), encoding=enc)
        # Real time divided by --speed.
        delay = start + step * dt / a.speed - time.monotonic()
        if delay > 0:
            time.sleep(delay)

    config = fleet = None
    for reply in session.get(f"{base}/config", timeout=3.0):
        if reply.ok is not None:
            config = json.loads(reply.ok.payload.to_string())
            config = config if valid("config", config) else None
    for reply in session.get(f"{a.prefix}/fleet", timeout=3.0):
        if reply.ok is not None:
            fleet = json.loads(reply.ok.payload.to_string())
            fleet = fleet if valid("fleet", fleet) else None
    out = {
        "frames": frames,
        "commands": answered,
        "bad_commands": bad,
        "max_range_m": max_range,
        "modes": sorted(modes),
        "config_radius_m": (config or {}).get("params", {}).get("perception", {}).get("desired_radius_m"),
        "fleet_ids": [v["id"] for v in (fleet or {}).get("vehicles", [])],
        "schema_errors": len(schema_errors),
        "first_schema_errors": schema_errors[:5],
    }
    print(json.dumps(out))
    token.undeclare()
    sub.undeclare()
    session.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
