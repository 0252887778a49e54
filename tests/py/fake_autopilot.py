#!/usr/bin/env python3
"""A simulated fixed-wing autopilot, gimbal and target detector that speaks
MAVLink 2 through pymavlink (not keepsight's code) to `keepsight onboard`.

Truth model (an independent reading of docs/MODEL.md):
  - ENU world; the UAV flies at constant airspeed V and height H; its roll
    follows the roll setpoint of SET_ATTITUDE_TARGET with a 0.3 s lag, and
    its heading turns as a coordinated turn: yaw_dot = -g tan(roll) / V;
  - the gimbal integrates the GIMBAL_MANAGER_SET_PITCHYAW rates (yaw rate
    positive right, so pan_dot = -yaw_rate; tilt_dot = pitch_rate);
  - setpoints older than 0.5 s fall back to wings level and a still gimbal;
    in the loiter mode the aircraft circles clockwise at 80 m.

It streams HEARTBEAT (1 Hz), ATTITUDE and GIMBAL_DEVICE_ATTITUDE_STATUS
(50 Hz), VFR_HUD, GLOBAL_POSITION_INT and LOCAL_POSITION_NED (10 Hz), and,
as the detector, one JSON line per frame (16 Hz) to the bridge's detector
port, from the pinhole projection of the target with the truth attitude:
    R_wc = Rz(yaw) Ry(-pitch) Rx(roll) Rz(pan) Ry(-tilt) R_gc
    (u, v) = f (x_c, y_c) / z_c  for the camera-frame vector R_wc^T d.
At exit it prints one JSON summary on stdout.
"""

import argparse
import json
import math
import os
import socket
import sys
import time

os.environ["MAVLINK20"] = "1"
from pymavlink import mavutil  # noqa: E402

G = 9.80665
PX4, ARDUPILOT = "px4", "ardupilot"
# HEARTBEAT custom_mode values (PX4: main mode << 16 | sub mode << 24).
MODES = {
    PX4: {"OFFBOARD": 6 << 16, "POSCTL": 3 << 16, "AUTO.LOITER": (4 << 16) | (3 << 24)},
    ARDUPILOT: {"GUIDED": 15, "FBWA": 5, "LOITER": 12},
}
LOITER = {PX4: "AUTO.LOITER", ARDUPILOT: "LOITER"}


def rz(a):
    c, s = math.cos(a), math.sin(a)
    return [[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]


def ry(a):
    c, s = math.cos(a), math.sin(a)
    return [[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]]


def rx(a):
    c, s = math.cos(a), math.sin(a)
    return [[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]]


def mul(a, b):
    return [[sum(a[i][k] * b[k][j] for k in range(3)) for j in range(3)] for i in range(3)]


R_GC = [[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]]


def project(uav, target, f):
    """The target's pixel (u, v) from the image centre, or None."""
    r = R_GC
    for m in (ry(-uav["tilt"]), rz(uav["pan"]), rx(uav["roll"]), ry(-uav["pitch"]), rz(uav["yaw"])):
        r = mul(m, r)
    d = [target[0] - uav["x"], target[1] - uav["y"], -uav["h"]]
    c = [sum(r[k][i] * d[k] for k in range(3)) for i in range(3)]  # R^T d
    if c[2] <= 1e-6:
        return None
    return f * c[0] / c[2], f * c[1] / c[2]


def quat(roll, pitch, yaw):
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    return [cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy]


def euler(q):
    w, x, y, z = q
    roll = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = math.asin(max(-1.0, min(1.0, 2 * (w * y - z * x))))
    yaw = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return roll, pitch, yaw


def wrap(a):
    return (a + math.pi) % (2 * math.pi) - math.pi


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--bridge", required=True, help="HOST:PORT of the bridge's udpin")
    p.add_argument("--detector", required=True, help="HOST:PORT of the bridge's detector input")
    p.add_argument("--autopilot", choices=[PX4, ARDUPILOT], default=PX4)
    p.add_argument("--mode", default=None, help="flight mode at start (default: the command mode)")
    p.add_argument("--disarmed", action="store_true")
    p.add_argument("--duration", type=float, default=30.0)
    p.add_argument("--target-velocity", type=float, nargs=2, default=[0.0, 0.0])
    p.add_argument("--signing-key", default=None, help="64 hex digits: sign and accept only signed")
    p.add_argument("--no-distractor", action="store_true")
    a = p.parse_args()

    cmd_mode = "OFFBOARD" if a.autopilot == PX4 else "GUIDED"
    mode = a.mode or cmd_mode
    modes = MODES[a.autopilot]
    armed = not a.disarmed
    ap_type = (mavutil.mavlink.MAV_AUTOPILOT_PX4 if a.autopilot == PX4
               else mavutil.mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA)

    conn = mavutil.mavlink_connection("udpout:" + a.bridge, source_system=1, source_component=1,
                                      dialect="common")
    if a.signing_key:
        conn.setup_signing(bytes.fromhex(a.signing_key), sign_outgoing=True,
                           allow_unsigned_callback=None, link_id=7)
    det = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    dhost, dport = a.detector.rsplit(":", 1)
    det_addr = (dhost, int(dport))

    V, H, F, W, HH = 16.0, 50.0, 700.0, 1280, 720
    uav = {"x": -85.0, "y": 0.0, "h": H, "yaw": math.pi / 2, "roll": 0.0, "pitch": 0.0,
           "pan": -math.pi / 2, "tilt": -math.atan2(H, 85.0)}
    target = [0.0, 0.0]
    lat0, lon0 = 47.0, 8.0
    roll_sp, roll_sp_at = 0.0, -1e9
    gim_rates, gim_at = (0.0, 0.0), -1e9

    s = {"attitude_setpoints": 0, "gimbal_setpoints": 0, "setpoints_when_not_allowed": 0,
         "setpoints_after_loiter": 0, "loiter_requests": [], "mode_requests": [],
         "interval_requests": 0, "max_abs_roll_sp": 0.0, "max_abs_gimbal_rate": 0.0,
         "first_setpoint_unix": None, "last_setpoint_unix": None, "frames": 0, "detections": 0,
         "bad_messages": 0, "range_max": 0.0, "range_sum": 0.0, "range_n": 0, "swept_rad": 0.0}

    start = time.time()
    boot = start - 1000.0  # the autopilot booted 1000 s ago: its clock is not ours
    dt = 0.01
    k = 0
    last_bearing = None
    next_frame = start + 0.5
    end = start + a.duration
    while True:
        now = time.time()
        if now >= end:
            break
        # 1. What the bridge sent.
        for _ in range(200):
            try:
                m = conn.recv_msg()
            except Exception:  # bad signature, garbage
                s["bad_messages"] += 1
                continue
            if m is None:
                break
            t = m.get_type()
            allowed = armed and mode == cmd_mode
            if t == "SET_ATTITUDE_TARGET":
                s["attitude_setpoints"] += 1
                s["first_setpoint_unix"] = s["first_setpoint_unix"] or now
                s["last_setpoint_unix"] = now
                if s["loiter_requests"]:
                    s["setpoints_after_loiter"] += 1
                r, _, _ = euler(list(m.q))
                s["max_abs_roll_sp"] = max(s["max_abs_roll_sp"], abs(r))
                if allowed:
                    roll_sp, roll_sp_at = r, now
                else:
                    s["setpoints_when_not_allowed"] += 1
            elif t == "GIMBAL_MANAGER_SET_PITCHYAW":
                s["gimbal_setpoints"] += 1
                if s["loiter_requests"]:
                    s["setpoints_after_loiter"] += 1
                s["max_abs_gimbal_rate"] = max(s["max_abs_gimbal_rate"], abs(m.yaw_rate), abs(m.pitch_rate))
                if allowed:
                    gim_rates, gim_at = (m.yaw_rate, m.pitch_rate), now
                else:
                    s["setpoints_when_not_allowed"] += 1
            elif t == "COMMAND_LONG":
                if m.command == mavutil.mavlink.MAV_CMD_SET_MESSAGE_INTERVAL:
                    s["interval_requests"] += 1
                elif m.command == mavutil.mavlink.MAV_CMD_DO_SET_MODE:
                    wanted = int(m.param2) << 16 | int(m.param3) << 24 if a.autopilot == PX4 else int(m.param2)
                    name = next((n for n, v in modes.items() if v == wanted), None)
                    s["mode_requests"].append(name)
                    if name == LOITER[a.autopilot]:
                        s["loiter_requests"].append(now)
                    if name:
                        mode = name
                conn.mav.command_ack_send(m.command, mavutil.mavlink.MAV_RESULT_ACCEPTED)

        # 2. The truth, one step.
        if mode == LOITER[a.autopilot]:
            want = math.atan(V * V / (G * 80.0))
        elif now - roll_sp_at < 0.5:
            want = roll_sp
        else:
            want = 0.0
        uav["roll"] += (want - uav["roll"]) * dt / 0.3
        uav["yaw"] = wrap(uav["yaw"] - G * math.tan(uav["roll"]) / V * dt)
        uav["x"] += V * math.cos(uav["yaw"]) * dt
        uav["y"] += V * math.sin(uav["yaw"]) * dt
        if now - gim_at < 0.5:
            uav["pan"] = wrap(uav["pan"] - gim_rates[0] * dt)
            uav["tilt"] = max(-1.55, min(0.17, uav["tilt"] + gim_rates[1] * dt))
        target[0] += a.target_velocity[0] * dt
        target[1] += a.target_velocity[1] * dt
        rng = math.hypot(target[0] - uav["x"], target[1] - uav["y"])
        s["range_max"] = max(s["range_max"], rng)
        s["range_sum"] += rng
        s["range_n"] += 1
        bearing = math.atan2(uav["y"] - target[1], uav["x"] - target[0])
        if last_bearing is not None:
            s["swept_rad"] -= wrap(bearing - last_bearing)  # clockwise positive
        last_bearing = bearing

        # 3. Telemetry.
        tb = int((now - boot) * 1000)
        yaw_ned = wrap(math.pi / 2 - uav["yaw"])
        if k % 100 == 0:
            base = mavutil.mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
            if armed:
                base |= mavutil.mavlink.MAV_MODE_FLAG_SAFETY_ARMED
            conn.mav.heartbeat_send(mavutil.mavlink.MAV_TYPE_FIXED_WING, ap_type, base, modes[mode],
                                    mavutil.mavlink.MAV_STATE_ACTIVE)
        if k % 2 == 0:
            conn.mav.attitude_send(tb, uav["roll"], uav["pitch"], yaw_ned, 0.0, 0.0, 0.0)
            # Gimbal attitude relative to the vehicle (FRD): yaw right = -pan.
            conn.mav.gimbal_device_attitude_status_send(
                0, 0, tb, mavutil.mavlink.GIMBAL_DEVICE_FLAGS_YAW_IN_VEHICLE_FRAME,
                quat(0.0, uav["tilt"], -uav["pan"]), math.nan, math.nan, math.nan, 0)
        if k % 10 == 0:
            north, east = uav["y"], uav["x"]
            lat = lat0 + math.degrees(north / 6371000.0)
            lon = lon0 + math.degrees(east / (6371000.0 * math.cos(math.radians(lat0))))
            hdg = int(math.degrees(yaw_ned) % 360 * 100)
            conn.mav.vfr_hud_send(V, V, hdg // 100, 50, H, 0.0)
            conn.mav.global_position_int_send(tb, int(lat * 1e7), int(lon * 1e7), int((H + 400) * 1000),
                                              int(H * 1000), 0, 0, 0, hdg)
            conn.mav.local_position_ned_send(tb, north, east, -H, 0.0, 0.0, 0.0)

        # 4. The detector.
        if now >= next_frame:
            next_frame += 1.0 / 16.0
            boxes = []
            px = project(uav, target, F)
            if px is not None and abs(px[0]) < W / 2 and abs(px[1]) < HH / 2:
                cx, cy = px[0] + W / 2, px[1] + HH / 2
                boxes.append({"x": cx - 15, "y": cy - 10, "w": 30, "h": 20, "confidence": 0.9, "label": "car"})
                s["detections"] += 1
            if not a.no_distractor:
                boxes.append({"x": 90, "y": 90, "w": 20, "h": 20, "confidence": 0.6})
                boxes.append({"x": 1100, "y": 600, "w": 20, "h": 20, "confidence": 0.2})
            line = json.dumps({"t": now, "boxes": boxes}) + "\n"
            det.sendto(line.encode(), det_addr)
            s["frames"] += 1

        k += 1
        time.sleep(max(0.0, start + k * dt - time.time()))

    s["range_mean"] = s["range_sum"] / max(1, s["range_n"])
    s["final_mode"] = mode
    sig = getattr(conn.mav, "signing", None)
    s["signed_ok"] = getattr(sig, "goodsig_count", 0) if a.signing_key else 0
    s["signature_rejects"] = (getattr(sig, "badsig_count", 0) + getattr(sig, "reject_count", 0)) if a.signing_key else 0
    json.dump(s, sys.stdout)
    print()


if __name__ == "__main__":
    main()
