#!/usr/bin/env python3
"""A camera and ground-target stand-in for keepsight's SITL tests: an
independent peer (pymavlink, the eclipse-zenoh client, its own pinhole;
nothing from keepsight) between a real autopilot SITL (ArduPlane 4.6.3 or
PX4 1.15 SIH) and `keepsight onboard`.

It flies the pre-flight as a ground operator would (tests/py/sitl_autopilot.py:
arm, take off, loiter at the tracking altitude beside the target, --loiter-away-m
from it, the mount pointed at the target with an ROI), then hands over: from then on it
simulates a ground target (static, straight at --target-speed, or
manoeuvring), projects it through the simulator's true pose and the
gimbal's true pointing into a pinhole camera, and sends the box to the
bridge as the detector JSON lines of docs/ONBOARD.md. The bridge's link
to the autopilot runs through its tap, so every message the bridge sent
and every answer it got is seen as it was on the wire. Through Zenoh it
reads the bridge's `state` and the station's `cmd` (docs/PROTOCOL.md).

Everything runs on the autopilot's clock (its boot time): the frame rate,
the target's motion and the phases, so a SITL faster than real time
(--speedup) keeps the geometry right; the detector's "t" is the Unix time
at which the truth of the frame arrived (the bridge's `clock = "unix"`), or
with --detector-clock autopilot the autopilot's boot time of the frame.

Phases (autopilot seconds, --phases): `track` after the hand-over, then
for example `loiter` (the test kills the station) and `return` (it starts
it again). Each phase starts with a line {"event": "phase", "name": ...}
on stdout; the test acts on them. At the end one line {"summary": {...}}
holds the figures the tests assert (the `summary` function says what each
means); --truth FILE keeps every frame's truth as JSON lines.

Conventions: keepsight's pan/tilt (docs/MODEL.md): pan about the body's
up axis, positive towards the left wing, tilt positive up, the optical axis
Rz(pan) Ry(-tilt) x in FLU. Ranges are horizontal, as keepsight's R.
"""

import argparse
import json
import math
import os
import socket
import sys
import threading
import time

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import sitl_autopilot as sa  # noqa: E402
import sitl_metrics  # noqa: E402

MAV = sa.MAV


def emit(obj):
    print(json.dumps(obj), flush=True)


def log_to_stderr(event, **kw):
    print(json.dumps({"log": event, **kw}), file=sys.stderr, flush=True)


class Target:
    """The ground target, ENU metres from its start, on autopilot seconds
    since the hand-over; it stands still for the first `start` seconds.
    `manoeuvre`: straight 25 s, a turn left at 0.05 rad/s for 35 s
    (100 degrees) while speeding up by 2 m/s, then straight, slowing back
    (paper-4.3's phases, compressed)."""

    def __init__(self, kind, speed, heading, start=0.0):
        self.kind, self.speed, self.heading, self.start = kind, speed, heading, start

    def at(self, t):
        t -= self.start
        if self.kind == "static" or t <= 0:
            return (0.0, 0.0), (0.0, 0.0)
        if self.kind == "straight":
            c, s = math.cos(self.heading), math.sin(self.heading)
            return (self.speed * t * c, self.speed * t * s), (self.speed * c, self.speed * s)
        return self.manoeuvre(t)

    def manoeuvre(self, t, step=0.05):
        x = y = 0.0
        psi, v, k = self.heading, self.speed, 0.0
        while k < t:
            h = min(step, t - k)
            if k < 25:
                rate, accel = 0.0, 0.0
            elif k < 60:
                rate, accel = 0.05, 2.0 / 35.0
            else:
                rate, accel = 0.0, -2.0 / 35.0 if v > self.speed else 0.0
            x += v * math.cos(psi) * h
            y += v * math.sin(psi) * h
            psi += rate * h
            v += accel * h
            k += h
        return (x, y), (v * math.cos(psi), v * math.sin(psi))


def project(truth, d_ned, cam):
    """Pinhole (u right, v down, pixels from the image's top-left) of the
    world vector d (NED, camera to target); None behind the camera."""
    r_world_body = sa.euler_zyx(truth.roll, truth.pitch, truth.yaw)
    r = sa.mul(r_world_body, truth.r_body_cam)
    # camera axes: z_c along the gimbal's x (optical axis), x_c its y (right), y_c its z (down)
    g = [sum(r[i][j] * d_ned[i] for i in range(3)) for j in range(3)]
    if g[0] <= 1e-6:
        return None
    w, h, f = cam
    return w / 2 + f * g[1] / g[0], h / 2 + f * g[2] / g[0], g[0]


def optical_axis(truth):
    """The camera's optical axis, ENU, and keepsight's (pan, tilt) of it."""
    a_body = [truth.r_body_cam[i][0] for i in range(3)]
    r_wb = sa.euler_zyx(truth.roll, truth.pitch, truth.yaw)
    a_ned = [sum(r_wb[i][k] * a_body[k] for k in range(3)) for i in range(3)]
    pan = math.atan2(-a_body[1], a_body[0])
    tilt = math.atan2(-a_body[2], math.hypot(a_body[0], a_body[1]))
    return (a_ned[1], a_ned[0], -a_ned[2]), pan, tilt


def reported_axis(truth):
    """The optical axis (ENU) that the gimbal's reported quaternion gives
    when read as the camera's attitude in the body (None without one)."""
    if truth.r_reported is None:
        return None
    as_body = sa.Truth(roll=truth.roll, pitch=truth.pitch, yaw=truth.yaw, r_body_cam=truth.r_reported)
    return optical_axis(as_body)[0]


class Recorder:
    """Everything the summary needs, appended from the autopilot loop, the
    tap's thread and Zenoh's callbacks (hence the lock)."""

    def __init__(self, clock):
        self.lock = threading.Lock()
        self.clock = clock
        self.truth = []  # every truth sample: t, axis, pan, tilt, roll, e, n, h, airspeed, phase
        self.frames = []  # every camera frame
        self.states = []
        self.cmds = []
        self.tap = []  # (t, direction, kind, fields)
        self.events = []
        self.bridge_ids = None
        self.pixels = []  # (wall arrival, pixels.t): the bridge's capture times

    def on_tap(self, direction, m, wall):
        t = self.clock.now(wall)
        kind = m.get_type()
        row = None
        if direction == "to_autopilot":
            if kind == "HEARTBEAT" and self.bridge_ids is None:
                self.bridge_ids = (m.get_srcSystem(), m.get_srcComponent())
            if kind == "SET_ATTITUDE_TARGET":
                w, x, y, z = m.q
                roll = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
                row = {"mask": m.type_mask, "roll": roll, "thrust": m.thrust}
            elif kind == "GIMBAL_MANAGER_SET_PITCHYAW":
                row = {"pitch_rate": m.pitch_rate, "yaw_rate": m.yaw_rate, "flags": m.flags}
            elif kind == "GIMBAL_MANAGER_SET_ATTITUDE":
                row = {"pitch_rate": m.angular_velocity_y, "yaw_rate": m.angular_velocity_z, "flags": m.flags}
            elif kind == "COMMAND_LONG":
                row = {"command": m.command, "params": [m.param1, m.param2, m.param3, m.param4, m.param5, m.param6, m.param7]}
            elif kind == "COMMAND_INT":
                row = {"command": m.command, "frame": m.frame, "params": [m.param1, m.param2, m.param3, m.param4], "x": m.x, "y": m.y, "z": m.z}
            elif kind.startswith("SET_POSITION_TARGET"):
                row = {"mask": m.type_mask, "fields": m.to_dict()}
        else:
            if kind == "COMMAND_ACK":
                row = {"command": m.command, "result": m.result}
            elif kind == "HEARTBEAT" and m.autopilot != MAV.MAV_AUTOPILOT_INVALID:
                row = {"mode": m.custom_mode, "armed": bool(m.base_mode & MAV.MAV_MODE_FLAG_SAFETY_ARMED)}
            elif kind == "GIMBAL_MANAGER_STATUS":
                row = {"primary": [m.primary_control_sysid, m.primary_control_compid]}
            elif kind == "GIMBAL_DEVICE_ATTITUDE_STATUS":
                row = {"flags": m.flags}
            elif kind == "STATUSTEXT":
                row = {"text": m.text}
        if row is not None:
            # Before the autopilot's clock is known (the first second) a row
            # has no time: it counts for the whole flight, in no phase.
            with self.lock:
                self.tap.append((t, direction, kind, row))

    def on_state(self, sample):
        try:
            s = json.loads(sample.payload.to_string())
        except ValueError:
            return
        with self.lock:
            self.states.append(s)

    def on_pixels(self, sample):
        wall = time.time()
        try:
            p = json.loads(sample.payload.to_string())
        except ValueError:
            return
        with self.lock:
            self.pixels.append((wall, p.get("t")))

    def on_cmd(self, sample):
        try:
            c = json.loads(sample.payload.to_string())
        except ValueError:
            return
        t = self.clock.now()
        with self.lock:
            self.cmds.append((t, c))


def open_zenoh(endpoint, prefix, vid, rec):
    import zenoh

    conf = zenoh.Config()
    conf.insert_json5("mode", '"client"')
    conf.insert_json5("connect/endpoints", json.dumps([endpoint]))
    conf.insert_json5("scouting/multicast/enabled", "false")
    session = zenoh.open(conf)
    subs = [
        session.declare_subscriber(f"{prefix}/uav/{vid}/state", rec.on_state),
        session.declare_subscriber(f"{prefix}/uav/{vid}/cmd", rec.on_cmd),
        session.declare_subscriber(f"{prefix}/uav/{vid}/pixels", rec.on_pixels),
    ]
    return session, subs


def parse_phases(text):
    """`name:secs[:turn_in],...`: each phase's autopilot seconds and, for a
    tracking phase, the seconds at its start not scored (default: the
    first phase `--turn-in-s`, the others none)."""
    phases = []
    for part in text.split(","):
        name, secs, *turn_in = part.split(":")
        phases.append((name.strip(), float(secs), float(turn_in[0]) if turn_in else None))
    return phases


def run(args):
    ap = (sa.ArduPlane if args.autopilot == "ardupilot" else sa.Px4)(args, log_to_stderr)
    rec = Recorder(ap.clock)
    tap = sa.Tap(args.tap_listen, args.bridge_port, rec.on_tap)
    session = open_zenoh(args.zenoh, args.prefix, args.id, rec) if args.zenoh else None
    det = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    det_host, det_port = args.detector.rsplit(":", 1)
    cam = (args.camera[0], args.camera[1], args.camera[2])
    target = Target(args.target, args.target_speed, math.radians(args.target_heading_deg), args.target_start_s)
    state = {"phase": "pre", "handover": None, "next_frame": None}

    def on_truth(tr):
        if ap.home is None:
            return
        axis, pan, tilt = optical_axis(tr)
        e, n = sa.enu_of(tr.lat, tr.lon, ap.home)
        h = tr.alt - ap.home_alt
        row = {"t": tr.t, "axis": axis, "pan": pan, "tilt": tilt, "roll": tr.roll, "e": e, "n": n, "h": h,
               "airspeed": tr.airspeed, "phase": state["phase"], "flags": tr.flags,
               "pitch": tr.pitch, "yaw": tr.yaw, "a_body": [tr.r_body_cam[i][0] for i in range(3)],
               "ekf": tr.ekf, "servo_t": tr.servo_t, "joints": tr.joints, "reported_t": tr.reported_t,
               "reported_zyx": sa.matrix_euler(tr.r_reported) if tr.r_reported else None,
               # The optical axis if the reported quaternion were the camera's attitude in the body.
               "reported_body_axis": reported_axis(tr)}
        with rec.lock:
            rec.truth.append(row)
        if state["handover"] is None:
            return
        if state["next_frame"] is not None and tr.t < state["next_frame"]:
            return
        # Keep the frame clock's phase; start again after a gap (truth comes at 40-50 Hz).
        nxt = (state["next_frame"] or tr.t) + 1.0 / args.fps
        state["next_frame"] = nxt if nxt > tr.t else tr.t + 1.0 / args.fps
        k = tr.t - state["handover"]
        (te, tn), (tve, tvn) = target.at(k)
        te, tn = te + state["target0"][0], tn + state["target0"][1]
        d_ned = (tn - n, te - e, h)  # the target on the home's ground
        px = project(tr, d_ned, cam)
        inside = px is not None and 0 <= px[0] < cam[0] and 0 <= px[1] < cam[1]
        boxes = []
        if inside:
            size = max(4.0, cam[2] * 4.0 / px[2])
            boxes = [{"x": px[0] - size / 2, "y": px[1] - size / 4, "w": size, "h": size / 2, "confidence": 0.9, "label": "car"}]
        stamp = tr.t if args.detector_clock == "autopilot" else tr.wall
        det.sendto((json.dumps({"t": stamp, "boxes": boxes}) + "\n").encode(), (det_host, int(det_port)))
        frame = {**row, "wall": tr.wall, "k": k, "target": (te, tn), "target_v": (tve, tvn), "range": math.hypot(te - e, tn - n),
                 "in_image": inside, "u": px[0] if px else None, "v": px[1] if px else None}
        with rec.lock:
            rec.frames.append(frame)
        if args.truth_file:
            args.truth_file.write(json.dumps(frame) + "\n")

    ap.on_truth = on_truth
    target_ll = ap.preflight((args.target_east_m, args.target_north_m), args.altitude, args.radius, args.loiter_away_m)
    state["target0"] = sa.enu_of(target_ll[0], target_ll[1], ap.home)
    # Settle on the loiter, the mount on the ROI (the bridge already publishes state).
    t_settle = ap.clock.now() + args.settle_s
    ap.wait_until("the settled loiter", lambda: ap.clock.now() >= t_settle, args.settle_s + 5)
    t0 = ap.clock.now()
    state["handover"] = t0
    state["phase"] = args.phases[0][0]
    rec.events.append({"t": t0, "event": "handover"})
    emit({"event": "phase", "name": args.phases[0][0], "t": t0})
    t_end = t0
    for i, (name, secs, _) in enumerate(args.phases):
        if i > 0:
            state["phase"] = name
            rec.events.append({"t": ap.clock.now(), "event": name})
            emit({"event": "phase", "name": name, "t": ap.clock.now()})
        t_end += secs
        ap.wait_until(f"the end of phase {name}", lambda: ap.clock.now() >= t_end, secs + 10)
    tap.stop = True
    if args.truth_path:
        # Every state and truth sample beside the frames, to read a flight back.
        with open(args.truth_path + ".samples.jsonl", "w") as f, rec.lock:
            for s in rec.states:
                f.write(json.dumps({"state": s}) + "\n")
            for r in rec.truth:
                f.write(json.dumps({"truth": r}) + "\n")
    summary = sitl_metrics.summary(rec, args, ap.home, ap.home_alt, state)
    emit({"summary": summary})
    if session is not None:
        session[0].close()


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--autopilot", choices=["ardupilot", "px4"], required=True)
    p.add_argument("--instance", type=int, default=0, help="ArduPlane -I / PX4 -i")
    p.add_argument("--gcs-port", type=int, default=0, help="PX4: our UDP port for its GCS link (default 24550 + instance)")
    p.add_argument("--sysid", type=int, default=1, help="the autopilot's MAVLink system id (PX4: instance + 1)")
    p.add_argument("--speedup", type=float, default=1.0, help="the SITL's speed-up (autopilot time per wall second)")
    p.add_argument("--tap-listen", type=int, required=True, help="UDP port the autopilot's companion link sends to")
    p.add_argument("--bridge-port", type=int, required=True, help="the bridge's udpin port")
    p.add_argument("--detector", required=True, help="HOST:PORT of the bridge's detector input")
    p.add_argument("--detector-clock", choices=["unix", "autopilot"], default="unix",
                   help="the detector lines' t: Unix time of the truth's arrival, or the autopilot's boot time (s)")
    p.add_argument("--zenoh", help="a Zenoh endpoint to read state and cmd from (the bridge's listen endpoint)")
    p.add_argument("--prefix", default="keepsight")
    p.add_argument("--id", default="uav1")
    p.add_argument("--target", choices=["static", "straight", "manoeuvre"], default="static")
    p.add_argument("--target-speed", type=float, default=7.0, help="m/s")
    p.add_argument("--target-start-s", type=float, default=0.0,
                   help="autopilot seconds after the hand-over the target stands still before it moves")
    p.add_argument("--target-heading-deg", type=float, default=0.0, help="from east, counter-clockwise")
    p.add_argument("--target-east-m", type=float, default=0.0, help="the target's start, from home")
    p.add_argument("--target-north-m", type=float, default=350.0)
    p.add_argument("--loiter-away-m", type=float, default=0.0,
                   help="the pre-flight loiter's centre, metres east of the target (the bridge must fly to it)")
    p.add_argument("--altitude", type=float, default=100.0, help="tracking altitude above home, m")
    p.add_argument("--radius", type=float, default=105.0, help="R_d of the pre-flight loiter, m")
    p.add_argument("--range-limit", type=float, default=160.0, help="R_M, m")
    p.add_argument("--airspeed-min", type=float, default=10.0, help="the airframe's minimum airspeed, m/s")
    p.add_argument("--camera", type=float, nargs=3, default=[1280, 720, 700.0], metavar=("W", "H", "F"))
    p.add_argument("--fps", type=float, default=16.0, help="camera frames per autopilot second")
    p.add_argument("--settle-s", type=float, default=10.0, help="autopilot seconds on the ROI before the hand-over")
    p.add_argument("--turn-in-s", type=float, default=30.0, help="autopilot seconds after the hand-over not scored")
    p.add_argument("--phases", type=parse_phases, default=parse_phases("track:60"))
    p.add_argument("--truth", dest="truth_path", help="write every frame's truth here (JSON lines)")
    args = p.parse_args()
    args.gcs_port = args.gcs_port or 24550 + args.instance
    args.truth_file = open(args.truth_path, "w") if args.truth_path else None
    try:
        run(args)
    finally:
        if args.truth_file:
            args.truth_file.close()


if __name__ == "__main__":
    main()
