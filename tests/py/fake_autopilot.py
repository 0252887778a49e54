#!/usr/bin/env python3
"""A simulated fixed-wing autopilot, gimbal, tracking camera and target
detector that speaks MAVLink 2 through pymavlink (not keepsight's code) to
`keepsight onboard`.

Truth model (an independent reading of docs/MODEL.md):
  - ENU world; the UAV flies at airspeed V and height H; its roll follows
    the roll setpoint with a 0.3 s lag, and its heading turns as a
    coordinated turn: yaw_dot = -g tan(roll) / V (times --turn-efficiency:
    ArduPlane's SITL plane turns at 0.70 of it); the ground velocity is the
    air velocity plus the wind (--wind);
  - the gimbal integrates the accepted rate setpoints (yaw rate positive
    right, so pan_dot = -yaw_rate; tilt_dot = pitch_rate);
  - setpoints older than 0.5 s fall back to wings level and a still gimbal
    (with --strict: see G4 and A2 for the real timeouts);
  - in a loiter the aircraft circles its loiter centre clockwise (or as
    commanded) at the loiter radius, with a vector-field course law.

It streams HEARTBEAT (1 Hz), ATTITUDE and GIMBAL_DEVICE_ATTITUDE_STATUS
(50 Hz), VFR_HUD, GLOBAL_POSITION_INT, LOCAL_POSITION_NED, the wind
(WIND_COV on PX4, WIND on ArduPilot) and GIMBAL_MANAGER_STATUS (10 Hz), and,
as the detector, one JSON line per frame (16 Hz) to the bridge's detector
port, from the pinhole projection of the target with the truth attitude:
    R_wc = Rz(yaw) Ry(-pitch) Rx(roll) Rz(pan) Ry(-tilt) R_gc
    (u, v) = f (x_c, y_c) / z_c  for the camera-frame vector R_wc^T d.
With --camera the same frames go out as CAMERA_TRACKING_IMAGE_STATUS from
component 100 (MAV_COMP_ID_CAMERA) instead, as a tracking gimbal-camera
(or QGroundControl's click-to-track) reports them.

--strict enforces what each firmware's sources say (each rule names its
source; the tests check the bridge against these rules):

  PX4 (PX4-Autopilot):
  G1 src/modules/gimbal/common.h: ControlData starts with primary control
     0/0 ("no one"); src/modules/gimbal/input_mavlink.cpp,
     InputMavlinkGimbalV2, applies
     GIMBAL_MANAGER_SET_ATTITUDE (_process_set_attitude) and
     MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW only from the primary control
     sysid/compid; MAV_CMD_DO_GIMBAL_MANAGER_CONFIGURE sets it (param1/2:
     0..255 an id, -1 unchanged, -2 the autopilot itself, -3 release if the
     sender holds it); GIMBAL_MANAGER_STATUS reports it
     (_stream_gimbal_manager_status).
  G2 src/modules/mavlink/mavlink_receiver.cpp handles
     GIMBAL_MANAGER_SET_ATTITUDE and _SET_MANUAL_CONTROL, not
     GIMBAL_MANAGER_SET_PITCHYAW: that one is ignored.
  L1 src/modules/navigator/navigator_main.cpp: MAV_CMD_DO_ORBIT on a fixed
     wing is a Hold (AUTO.LOITER) around (param5, param6) at |param1|,
     counter-clockwise if param1 < 0; MAV_CMD_DO_REPOSITION loiters at the
     default NAV_LOITER_RAD (param3 is not a radius there).
  A1 no altitude or airspeed target rides with an offboard attitude
     setpoint: GUIDED_CHANGE_* are unsupported (COMMAND_ACK UNSUPPORTED).
  O1 commander's offboardCheck: DO_SET_MODE OFFBOARD is
     TEMPORARILY_REJECTED unless an offboard setpoint arrived within
     COM_OF_LOSS_T (0.5 s); src/modules/mavlink/mavlink_receiver.cpp uses
     SET_POSITION_TARGET_GLOBAL_INT only in OFFBOARD (outside it the stream
     only keeps OFFBOARD available). Without --strict OFFBOARD is always
     granted.
  O2 src/modules/fw_pos_control/FixedwingPositionControl.cpp (1.15),
     offboard: position + velocity + acceleration is the path through the
     point tangent to v with the signed loiter radius
     -(v^ x a_n^) |v|^2 / |a_n| (positive clockwise: the sign of 1.15, the
     reverse of the acceleration's), flown by NPFG (course rate
     V_ground / radius) with TECS holding the setpoint's altitude and the
     cruise airspeed (the kinematic truth keeps both). Always applied.

  ArduPilot Plane (ArduPilot/ardupilot):
  G3 libraries/AP_Mount/AP_Mount.cpp: GIMBAL_MANAGER_SET_PITCHYAW rates are
     applied when both rates are finite and the angles NaN;
     AP_Mount_Backend::handle_command_do_gimbal_manager_configure records
     the primary controller (-2: the sender) and GIMBAL_MANAGER_STATUS
     reports it; the rate handlers themselves do not check it, so a GCS and
     the bridge would fight: after a GCS takes control its own operator
     drives the gimbal here, and any bridge setpoint is counted.
  L2 ArduPlane/GCS_Mavlink.cpp, handle_command_int_do_reposition:
     DO_REPOSITION arrives as COMMAND_INT only (COMMAND_LONG: UNSUPPORTED);
     CHANGE_MODE (param2 bit 0) or GUIDED switches to GUIDED and loiters at
     (x, y); param3 > 0 is the radius, param4 != 0 counter-clockwise.
     DO_ORBIT is not a Plane command (UNSUPPORTED).
  A2 ArduPlane/GCS_Mavlink.cpp, handle_set_attitude_target (GUIDED only):
     the type_mask is inverted; with the attitude used, roll, pitch and yaw
     are all forced; with ATTITUDE_IGNORE, the body-rate bits select which
     Euler angles of the quaternion are forced (roll rate bit clear: roll);
     the thrust is forced unless THROTTLE_IGNORE. ArduPlane/mode_guided.cpp:
     a forced value holds for 3 s, else TECS (calc_nav_pitch, calc_throttle)
     flies the guided altitude and airspeed.
  A3 handle_command_int_guided_slew_commands: MAV_CMD_GUIDED_CHANGE_SPEED
     (param1 0 airspeed, param2 within AIRSPEED_MIN..MAX; --deny-guided-speed:
     outside them, DENIED) and
     _CHANGE_ALTITUDE (frame GLOBAL or GLOBAL_RELATIVE_ALT, z not 0 or -1)
     only in GUIDED (else FAILED); COMMAND_INT only.

  I1 GCS_Common.cpp, handle_command_set_message_interval: an interval
     faster than 0.8 x SCHED_LOOP_RATE (40 Hz at the default 50) is DENIED
     ("Requested rate for message ID N too fast"); measured on ArduPlane
     4.6.3 SITL for messages 30, 285, 164, 36 and 33.

  Both: G4 gimbal rate setpoints never expire: ArduPlane 4.6.3's servo
  mount and PX4 1.15's AUX gimbal keep slewing at the last rates after the
  stream stops (measured on both SITLs, 8 s and 4 s); only a new setpoint
  (zero rates) stops them.
  Both: T1 TIMESYNC requests (tc1 = 0) are answered with tc1 = the
  autopilot's boot time in ns and ts1 echoed (PX4 mavlink_timesync.cpp,
  ArduPilot GCS_Common.cpp handle_timesync).

Without --strict the autopilot accepts every setpoint and command (and
still reports the gimbal manager and answers configure), as before.

With --fdm jsbsim the truth is not the kinematic model above but a JSBSim
aircraft (tests/py/jsbsim_flight.py, the J3Cub by default, the same inner
loop as the JSBSim vehicle of the Zenoh tests): the roll setpoint, the
loiter's roll and wings-level go to its bank loop (aileron and rudder), and
its own TECS-like loops hold --altitude and --airspeed (the bridge's pitch
and thrust are not flown: the airframe's autopilot owns the longitudinal
axis, as ArduPlane's TECS does in GUIDED); attitude, airspeed, height,
ground velocity and wind come from JSBSim, in its atmosphere with the
steady --wind and, with --turbulence-w20, its MIL-F-8785C turbulence.

At exit it prints one JSON summary on stdout.
"""

import argparse
import json
import math
import os
import socket
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from ardupilot_mount import SITL_LIMITS_DEG, ServoMount  # noqa: E402
from double_geometry import euler, project, quat, wrap  # noqa: E402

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
M = mavutil.mavlink
MAV_CMD_DO_ORBIT = 34
GIMBAL_MANAGER_CONFIGURE = 1001
GCS = (255, 190)  # a ground station (MAV_COMP_ID_MISSIONPLANNER)
CAMERA_COMPONENT = 100
EARTH_R = 6371000.0
NAV_LOITER_RAD = 80.0  # PX4 default
TECS_CRUISE = 16.0


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--bridge", required=True, help="HOST:PORT of the bridge's udpin")
    p.add_argument("--detector", required=True, help="HOST:PORT of the bridge's detector input")
    p.add_argument("--autopilot", choices=[PX4, ARDUPILOT], default=PX4)
    p.add_argument("--strict", action="store_true", help="enforce the firmware's rules (see the docstring)")
    p.add_argument("--mode", default=None, help="flight mode at start (default: the command mode)")
    p.add_argument("--disarmed", action="store_true")
    p.add_argument("--duration", type=float, default=30.0)
    p.add_argument("--target-velocity", type=float, nargs=2, default=[0.0, 0.0])
    p.add_argument("--signing-key", default=None, help="64 hex digits: sign and accept only signed")
    p.add_argument("--signing-ahead-s", type=float, default=0.0,
                   help="the signing clock this far ahead of the host's (an autopilot whose time came from "
                        "GPS beside a companion without RTC or NTP); pymavlink refuses a new stream more "
                        "than a minute behind it, as mavlink_helpers.h does")
    p.add_argument("--no-distractor", action="store_true")
    p.add_argument("--camera", action="store_true",
                   help="frames as CAMERA_TRACKING_IMAGE_STATUS from component 100, no detector lines")
    p.add_argument("--gcs-takes-gimbal", type=float, default=None,
                   help="seconds after start: a GCS takes primary gimbal control")
    p.add_argument("--gcs-releases-gimbal", type=float, default=None,
                   help="seconds after start: the GCS releases it again")
    p.add_argument("--wind", type=float, nargs=2, default=[0.0, 0.0], help="air mass velocity ENU, m/s")
    p.add_argument("--downdraft", type=float, default=0.0, help="sink of the air mass, m/s")
    p.add_argument("--drag-deficit", type=float, default=0.0,
                   help="extra deceleration at the trim throttle, m/s^2 (a heavier airframe)")
    p.add_argument("--fdm", choices=["kinematic", "jsbsim"], default="kinematic",
                   help="the truth: the kinematic model, or a JSBSim aircraft (see the docstring)")
    p.add_argument("--model", default="J3Cub", help="the JSBSim aircraft (--fdm jsbsim)")
    p.add_argument("--airspeed", type=float, default=None, help="cruise airspeed, m/s (default 16)")
    p.add_argument("--altitude", type=float, default=None, help="height above the target's ground, m (default 50)")
    p.add_argument("--turbulence-w20", type=float, default=0.0,
                   help="--fdm jsbsim: MIL-F-8785C wind at 20 ft, m/s (15.4 moderate)")
    p.add_argument("--seed", type=int, default=1, help="--fdm jsbsim: the turbulence's seed")
    p.add_argument("--range-limit", type=float, default=100.0, help="R_M for the summary's share outside, m")
    p.add_argument("--deny-guided-speed", action="store_true",
                   help="--strict ArduPilot: GUIDED_CHANGE_SPEED DENIED (outside AIRSPEED_MIN..MAX)")
    p.add_argument("--turn-efficiency", type=float, default=1.0,
                   help="the yaw rate flown per coordinated rate g tan(roll)/V (ArduPlane's SITL plane: 0.70)")
    p.add_argument("--foreign-system", action="store_true",
                   help="a second vehicle (system 2, disarmed, FBWA) on the same link, rolled 1 rad")
    p.add_argument("--settle-s", type=float, default=30.0, help="the summary's shares count after this, s")
    p.add_argument("--mount-rate-timeout", type=float, default=None,
                   help="ArduPilot: zero the mount's rates this long after the last (master's 3 s; 4.6: none)")
    p.add_argument("--mount-limits", type=float, nargs=6, default=list(SITL_LIMITS_DEG),
                   metavar=("ROLL_MIN", "ROLL_MAX", "PITCH_MIN", "PITCH_MAX", "YAW_MIN", "YAW_MAX"),
                   help="ArduPilot: MNT1_*_MIN/MAX, degrees (the SITL's plane-mount.parm)")
    p.add_argument("--lose-gimbal-information", type=int, default=0,
                   help="ArduPilot: the first N GIMBAL_MANAGER_INFORMATION requests go unanswered (a lossy link)")
    a = p.parse_args()

    cmd_mode = "OFFBOARD" if a.autopilot == PX4 else "GUIDED"
    mode = a.mode or cmd_mode
    modes = MODES[a.autopilot]
    armed = not a.disarmed
    px4 = a.autopilot == PX4
    ap_type = M.MAV_AUTOPILOT_PX4 if px4 else M.MAV_AUTOPILOT_ARDUPILOTMEGA

    conn = mavutil.mavlink_connection("udpout:" + a.bridge, source_system=1, source_component=1,
                                      dialect="ardupilotmega")
    if a.signing_key:
        # pymavlink's signing time: 10 us units since 2015-01-01.
        ahead = int((time.time() - 1420070400 + a.signing_ahead_s) * 1e5) if a.signing_ahead_s else None
        conn.setup_signing(bytes.fromhex(a.signing_key), sign_outgoing=True,
                           allow_unsigned_callback=None, initial_timestamp=ahead, link_id=7)
    det = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    dhost, dport = a.detector.rsplit(":", 1)
    det_addr = (dhost, int(dport))

    H0 = a.altitude if a.altitude is not None else 50.0
    cruise = a.airspeed if a.airspeed is not None else TECS_CRUISE
    F, W, HH = 700.0, 1280, 720
    uav = {"x": -85.0, "y": 0.0, "h": H0, "v": cruise, "yaw": math.pi / 2, "roll": 0.0, "pitch": 0.0,
           "pan": -math.pi / 2, "tilt": -math.atan2(H0, 85.0)}
    fdm = None
    if a.fdm == "jsbsim":
        sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
        from jsbsim_flight import Aircraft
        # One JSBSim step per 10 ms loop.
        fdm = Aircraft(cruise, H0, uav["x"], uav["y"], uav["yaw"], wind=a.wind, turbulence_w20=a.turbulence_w20,
                       turbulence_seed=a.seed, model=a.model, dt=0.01)
    home_msl = 400.0
    target = [0.0, 0.0]
    lat0, lon0 = 47.0, 8.0
    roll_sp, roll_sp_at = 0.0, -1e9
    pitch_sp, pitch_sp_at = 0.0, -1e9
    thrust_sp, thrust_sp_at = 0.5, -1e9
    gim_rates, gim_at = (0.0, 0.0), -1e9
    # ArduPilot: the servo mount (ardupilot_mount.py), out of the right wing.
    servo = None if px4 else ServoMount(-uav["pan"], uav["tilt"], a.mount_limits, a.mount_rate_timeout)
    last_euler = None  # (roll, pitch, yaw NED) of the previous step: ATTITUDE's body rates
    primary = (0, 0)  # G1: no primary controller at start
    guided = {"alt": None, "airspeed": None}
    loiter = None  # {"x", "y", "r", "cw"}
    tecs_i = tecs_iv = 0.0

    s = {"attitude_setpoints": 0, "position_setpoints": 0, "keepalive_setpoints": 0, "gimbal_setpoints": 0, "setpoints_when_not_allowed": 0,
         "setpoints_after_loiter": 0, "loiter_requests": [], "mode_requests": [],
         "interval_requests": 0, "max_abs_roll_sp": 0.0, "max_abs_gimbal_rate": 0.0,
         "first_setpoint_unix": None, "last_setpoint_unix": None, "frames": 0, "detections": 0,
         "bad_messages": 0, "range_max": 0.0, "range_sum": 0.0, "range_n": 0, "swept_rad": 0.0,
         "gimbal_ignored": 0, "gimbal_applied": 0, "first_gimbal_move_unix": None,
         "configure_requests": [], "primary_history": [], "gimbal_setpoints_after_gcs": 0,
         "loiters": [], "forced_pitch_or_thrust": 0, "guided_changes": [], "acks": {},
         "timesync_answers": 0, "camera_frames": 0, "alt_err_max": 0.0, "airspeed_err_max": 0.0,
         "hold_samples": 0, "loiter_range_sum": 0.0, "loiter_range_n": 0, "fdm": a.fdm,
         "frames_after": 0, "detections_after": 0, "samples_after": 0, "outside_after": 0,
         "intervals": [], "turns": [], "gimbal_zeroed_after_loiter": 0, "to_foreign_system": 0, "pan_at_loiter": None,
         "range_max_after": 0.0, "max_abs_roll": 0.0, "max_alt_err": 0.0,
         "gimbal_information_requests": 0, "camera": [], "gimbal_moves": []}
    gcs_took_at = None
    offboard_seen = -1e9  # O1: the last offboard setpoint

    start = time.time()
    boot = start - 1000.0  # the autopilot booted 1000 s ago: its clock is not ours
    dt = 0.01
    k = 0
    last_bearing = None
    next_frame = start + 0.5
    end = start + a.duration

    def path_roll(m):
        """O2: the bank PX4 1.15 flies for a path setpoint (NPFG on the
        path's curvature, course rate V_ground / R), or None."""
        if m.type_mask & 8 or m.type_mask & 16:  # VX/VY ignored: a point
            return None
        vn, ve = m.vx, m.vy
        sp = math.hypot(vn, ve)
        if sp < 1e-3:
            return None
        if m.type_mask & 64 or m.type_mask & 128:
            return 0.0
        un, ue = vn / sp, ve / sp
        along = m.afx * un + m.afy * ue
        an, ae = m.afx - along * un, m.afy - along * ue
        norm = math.hypot(an, ae)
        if norm < 1e-9:
            return 0.0
        direction = -(un * ae - ue * an) / norm
        radius = direction * sp * sp / norm  # positive clockwise
        course_rate = sp / radius  # the path's speed is the ground speed sent
        bank = math.atan(uav["v"] * course_rate / G)
        return max(-0.873, min(0.873, bank))  # FW_R_LIM 50 deg

    def ack(m, result):
        s["acks"].setdefault(str(m.command), []).append(int(result))
        conn.mav.command_ack_send(m.command, result)

    def to_enu(lat_e7, lon_e7):
        lat, lon = lat_e7 * 1e-7, lon_e7 * 1e-7
        return (math.radians(lon - lon0) * EARTH_R * math.cos(math.radians(lat0)),
                math.radians(lat - lat0) * EARTH_R)

    def start_loiter(now, cmd, x, y, r, cw, new_mode):
        nonlocal loiter, mode
        loiter = {"x": x, "y": y, "r": r, "cw": cw}
        s["pan_at_loiter"] = uav["pan"]
        s["mount_at_loiter"] = [servo.yaw_t, servo.pitch_t] if servo is not None else None
        err = math.hypot(x - target[0], y - target[1])
        s["loiters"].append({"command": cmd, "t": now, "x": x, "y": y, "radius": r, "clockwise": cw,
                             "centre_error_m": err, "mode": new_mode})
        s["loiter_requests"].append(now)
        mode = new_mode

    while True:
        now = time.time()
        if now >= end:
            break
        rel = now - start
        # The GCS (QGroundControl, Mission Planner) takes and releases the gimbal.
        if a.gcs_takes_gimbal is not None and gcs_took_at is None and rel >= a.gcs_takes_gimbal:
            primary, gcs_took_at = GCS, now
            s["primary_history"].append([rel, list(primary)])
        if a.gcs_releases_gimbal is not None and gcs_took_at is not None and primary == GCS \
                and rel >= a.gcs_releases_gimbal:
            primary = (0, 0)
            s["primary_history"].append([rel, list(primary)])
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
            src = (m.get_srcSystem(), m.get_srcComponent())
            if getattr(m, "target_system", 1) == 2:
                s["to_foreign_system"] += 1
            allowed = armed and mode == cmd_mode
            if t == "SET_ATTITUDE_TARGET":
                s["attitude_setpoints"] += 1
                s["first_setpoint_unix"] = s["first_setpoint_unix"] or now
                s["last_setpoint_unix"] = now
                if s["loiter_requests"]:
                    s["setpoints_after_loiter"] += 1
                r, pch, _ = euler(list(m.q))
                s["max_abs_roll_sp"] = max(s["max_abs_roll_sp"], abs(r))
                if not allowed:
                    s["setpoints_when_not_allowed"] += 1
                    continue
                if a.strict and not px4:
                    # A2: ArduPlane's inverted type_mask.
                    use = m.type_mask ^ 0xFF
                    att = use & 0b10000111
                    if (att & 0b10000001) or att == 0b10000000:
                        roll_sp, roll_sp_at = r, now
                    if (att & 0b10000010) or att == 0b10000000:
                        pitch_sp, pitch_sp_at = pch, now
                    if use & 0b01000000:
                        thrust_sp, thrust_sp_at = m.thrust, now
                    if (att & 0b10000010) or att == 0b10000000 or (use & 0b01000000):
                        s["forced_pitch_or_thrust"] += 1
                else:
                    roll_sp, roll_sp_at = r, now
                    pitch_sp, pitch_sp_at = pch, now
                    thrust_sp, thrust_sp_at = m.thrust, now
            elif t == "SET_POSITION_TARGET_GLOBAL_INT" and px4:
                s["position_setpoints"] += 1
                offboard_seen = now
                if not allowed:
                    s["keepalive_setpoints"] += 1  # O1: ignored, keeps OFFBOARD available
                    continue
                s["first_setpoint_unix"] = s["first_setpoint_unix"] or now
                s["last_setpoint_unix"] = now
                if s["loiter_requests"]:
                    s["setpoints_after_loiter"] += 1
                bank = path_roll(m)
                if bank is not None:
                    roll_sp, roll_sp_at = bank, now
                    s["max_abs_roll_sp"] = max(s["max_abs_roll_sp"], abs(bank))
            elif t in ("GIMBAL_MANAGER_SET_PITCHYAW", "GIMBAL_MANAGER_SET_ATTITUDE"):
                s["gimbal_setpoints"] += 1
                zero = t == "GIMBAL_MANAGER_SET_PITCHYAW" and m.yaw_rate == 0.0 and m.pitch_rate == 0.0 \
                    or t == "GIMBAL_MANAGER_SET_ATTITUDE" and m.angular_velocity_z == 0.0 \
                    and m.angular_velocity_y == 0.0
                if s["loiter_requests"]:
                    # Zero rates stop the camera (G4); they steer nothing.
                    if zero:
                        s["gimbal_zeroed_after_loiter"] += 1
                    else:
                        s["setpoints_after_loiter"] += 1
                if gcs_took_at is not None and primary == GCS and now - gcs_took_at > 0.3:
                    s["gimbal_setpoints_after_gcs"] += 1
                if t == "GIMBAL_MANAGER_SET_PITCHYAW":
                    rates = (m.yaw_rate, m.pitch_rate)
                    ok = not (a.strict and px4)  # G2: PX4 has no handler for it
                    ok = ok and not (a.strict and not (math.isfinite(m.yaw_rate) and math.isfinite(m.pitch_rate)))
                else:
                    rates = (m.angular_velocity_z, m.angular_velocity_y)
                    ok = True
                if a.strict and px4 and src != primary:  # G1
                    ok = False
                if a.strict and not px4 and primary == GCS:
                    ok = False  # G3: the GCS operator drives it now (counted above)
                s["max_abs_gimbal_rate"] = max(s["max_abs_gimbal_rate"], *(abs(x) for x in rates if math.isfinite(x)))
                if not ok:
                    s["gimbal_ignored"] += 1
                elif allowed:
                    gim_rates, gim_at = rates, now
                    if servo is not None:
                        servo.set_rates(rates[0], rates[1], now)  # M1
                    s["gimbal_applied"] += 1
                    if any(abs(x) > 1e-6 for x in rates):
                        s["first_gimbal_move_unix"] = s["first_gimbal_move_unix"] or now
                        s["gimbal_moves"] = [s["gimbal_moves"][0] if s["gimbal_moves"] else rel, rel]
                else:
                    s["setpoints_when_not_allowed"] += 1
            elif t == "TIMESYNC" and a.strict and m.tc1 == 0:  # T1
                conn.mav.timesync_send(int((now - boot) * 1e9), m.ts1)
                s["timesync_answers"] += 1
            elif t in ("COMMAND_LONG", "COMMAND_INT"):
                is_int = t == "COMMAND_INT"
                c = m.command
                if c == M.MAV_CMD_SET_MESSAGE_INTERVAL:
                    s["interval_requests"] += 1
                    hz = 1e6 / m.param2 if m.param2 > 0 else 0.0
                    # I1: ArduPlane refuses anything faster than 40 Hz.
                    result = M.MAV_RESULT_DENIED if a.strict and not px4 and hz > 40.0 + 1e-6 \
                        else M.MAV_RESULT_ACCEPTED
                    s["intervals"].append([int(m.param1), round(hz, 3), int(result)])
                    ack(m, result)
                elif c == M.MAV_CMD_DO_SET_MODE:
                    wanted = int(m.param2) << 16 | int(m.param3) << 24 if px4 else int(m.param2)
                    name = next((n for n, v in modes.items() if v == wanted), None)
                    s["mode_requests"].append(name)
                    if a.strict and px4 and name == "OFFBOARD" and now - offboard_seen > 0.5:
                        ack(m, M.MAV_RESULT_TEMPORARILY_REJECTED)  # O1
                        continue
                    if name == LOITER[a.autopilot]:
                        s["loiter_requests"].append(now)
                        loiter = None
                    if name:
                        mode = name
                    ack(m, M.MAV_RESULT_ACCEPTED)
                elif c == GIMBAL_MANAGER_CONFIGURE:
                    s["configure_requests"].append([rel, list(src)])

                    def pick(v, cur, own):
                        v = int(round(v))
                        if 0 <= v <= 255:
                            return v
                        if v == -2:
                            return own
                        if v == -3:
                            return 0 if cur == own else cur
                        return cur
                    own = (1, 1) if px4 else src  # -2: PX4 itself; ArduPilot the sender
                    new = (pick(m.param1, primary[0], own[0]), pick(m.param2, primary[1], own[1]))
                    if new != primary:
                        primary = new
                        s["primary_history"].append([rel, list(primary)])
                    ack(m, M.MAV_RESULT_ACCEPTED)
                elif c == M.MAV_CMD_REQUEST_MESSAGE and int(m.param1) == 280 and servo is not None:
                    # M6: GIMBAL_MANAGER_INFORMATION on request.
                    s["gimbal_information_requests"] += 1
                    if s["gimbal_information_requests"] <= a.lose_gimbal_information:
                        continue  # lost on the way
                    ack(m, M.MAV_RESULT_ACCEPTED)
                    caps = (M.GIMBAL_MANAGER_CAP_FLAGS_HAS_RETRACT | M.GIMBAL_MANAGER_CAP_FLAGS_HAS_NEUTRAL
                            | M.GIMBAL_MANAGER_CAP_FLAGS_HAS_RC_INPUTS
                            | M.GIMBAL_MANAGER_CAP_FLAGS_CAN_POINT_LOCATION_LOCAL
                            | M.GIMBAL_MANAGER_CAP_FLAGS_CAN_POINT_LOCATION_GLOBAL)
                    for axis in ("ROLL", "PITCH", "YAW"):
                        for what in ("AXIS", "FOLLOW", "LOCK"):
                            caps |= getattr(M, "GIMBAL_MANAGER_CAP_FLAGS_HAS_%s_%s" % (axis, what))
                    conn.mav.gimbal_manager_information_send(int((now - boot) * 1000), caps, 1, *servo.information())
                elif c == MAV_CMD_DO_ORBIT:
                    if a.strict and not px4:
                        ack(m, M.MAV_RESULT_UNSUPPORTED)  # L2
                        continue
                    if is_int:
                        x, y = to_enu(m.x, m.y)
                    else:
                        x, y = to_enu(m.param5 * 1e7, m.param6 * 1e7)
                    radius = abs(m.param1) if math.isfinite(m.param1) else NAV_LOITER_RAD
                    start_loiter(now, "DO_ORBIT", x, y, radius, not m.param1 < 0, "AUTO.LOITER" if px4 else "LOITER")
                    ack(m, M.MAV_RESULT_ACCEPTED)
                elif c == M.MAV_CMD_DO_REPOSITION:
                    if a.strict and not px4 and not is_int:
                        ack(m, M.MAV_RESULT_UNSUPPORTED)  # L2: COMMAND_INT only
                        continue
                    if is_int:
                        x, y = to_enu(m.x, m.y)
                    else:
                        x, y = to_enu(m.param5 * 1e7, m.param6 * 1e7)
                    if px4:
                        # L1: PX4 loiters at its default radius, clockwise.
                        radius, cw = (NAV_LOITER_RAD if a.strict else (m.param3 or NAV_LOITER_RAD)), True
                        start_loiter(now, "DO_REPOSITION", x, y, radius, cw, "AUTO.LOITER")
                    else:
                        radius = m.param3 if m.param3 > 0 else 60.0
                        start_loiter(now, "DO_REPOSITION", x, y, radius, m.param4 == 0, "GUIDED")
                    ack(m, M.MAV_RESULT_ACCEPTED)
                elif c in (M.MAV_CMD_GUIDED_CHANGE_SPEED, M.MAV_CMD_GUIDED_CHANGE_ALTITUDE):
                    name = "speed" if c == M.MAV_CMD_GUIDED_CHANGE_SPEED else "altitude"
                    if a.strict and px4:
                        ack(m, M.MAV_RESULT_UNSUPPORTED)  # A1
                        continue
                    if a.strict and not is_int:
                        ack(m, M.MAV_RESULT_UNSUPPORTED)  # A3: COMMAND_INT only
                        continue
                    if mode != "GUIDED":
                        ack(m, M.MAV_RESULT_FAILED)  # A3
                        continue
                    if name == "speed":
                        if int(m.param1) != 0 or not 10.0 <= m.param2 <= 25.0 or a.deny_guided_speed:
                            ack(m, M.MAV_RESULT_DENIED)
                            continue
                        guided["airspeed"] = m.param2
                    else:
                        if m.z in (0.0, -1.0) or (is_int and m.frame not in (0, 3)):
                            ack(m, M.MAV_RESULT_DENIED)
                            continue
                        guided["alt"] = m.z if (not is_int or m.frame == 3) else m.z - home_msl
                    s["guided_changes"].append([rel, name, guided["airspeed"] if name == "speed" else guided["alt"]])
                    ack(m, M.MAV_RESULT_ACCEPTED)
                else:
                    ack(m, M.MAV_RESULT_UNSUPPORTED)

        # 2. The truth, one step.
        if loiter is not None and mode in ("AUTO.LOITER", "LOITER", "GUIDED") and now - roll_sp_at >= 0.5:
            # Circle the centre: course along a clockwise (or ccw) vector field.
            dx, dy = uav["x"] - loiter["x"], uav["y"] - loiter["y"]
            d = max(1e-6, math.hypot(dx, dy))
            tang = (dy / d, -dx / d) if loiter["cw"] else (-dy / d, dx / d)
            radial = -2.0 * (d - loiter["r"]) / loiter["r"]
            vx, vy = tang[0] + radial * dx / d, tang[1] + radial * dy / d
            err = wrap(math.atan2(vy, vx) - uav["yaw"])
            ff = (-1.0 if loiter["cw"] else 1.0) * uav["v"] / loiter["r"]  # ENU turn rate on the circle
            want = math.atan(-uav["v"] * (ff + 2.0 * err) / G)
            want = max(-0.7, min(0.7, want))
        elif mode == LOITER[a.autopilot] and loiter is None:
            want = math.atan(uav["v"] ** 2 / (G * NAV_LOITER_RAD))
        elif now - roll_sp_at < (3.0 if (a.strict and not px4) else 0.5):
            want = roll_sp
        else:
            want = 0.0
        if fdm is not None:
            # JSBSim: its bank loop flies the roll, its TECS-like loops the
            # height and airspeed (see the docstring); nothing below applies.
            fdm.step(dt, roll=max(-fdm.bank_max, min(fdm.bank_max, want)))
            uav.update(roll=fdm.roll, pitch=fdm.pitch, yaw=fdm.yaw, v=fdm.airspeed, h=fdm.altitude)
        else:
            uav["roll"] += (want - uav["roll"]) * dt / 0.3
        # Longitudinal: a forced pitch/thrust flies as given (within its
        # validity), else the autopilot's TECS holds its altitude and airspeed.
        forced_valid = 3.0 if (a.strict and not px4) else 0.5
        tecs = a.strict and not px4 and mode == "GUIDED"
        if fdm is not None:
            pass
        elif tecs and now - pitch_sp_at >= forced_valid:
            # TECS, as two PI loops on the measured errors (no knowledge of
            # the disturbances): pitch for the height, throttle for the speed.
            h_t = guided["alt"] if guided["alt"] is not None else H0
            e = h_t - uav["h"]
            tecs_i = max(-10.0, min(10.0, tecs_i + e * dt))
            climb = max(-5.0, min(5.0, 0.8 * e + 0.3 * tecs_i))
            uav["pitch"] = math.asin(max(-0.3, min(0.3, climb / max(uav["v"], 1.0))))
        elif now - pitch_sp_at < forced_valid:
            uav["pitch"] += (pitch_sp - uav["pitch"]) * dt / 0.3
        if a.strict and not px4 and fdm is None:
            uav["h"] += (uav["v"] * math.sin(uav["pitch"]) - a.downdraft) * dt
            if tecs and now - thrust_sp_at >= forced_valid:
                v_t = guided["airspeed"] if guided["airspeed"] is not None else cruise
                ev = v_t - uav["v"]
                tecs_iv = max(-10.0, min(10.0, tecs_iv + ev * dt))
                thr = max(0.0, min(1.0, 0.5 + (4.0 * ev + 2.0 * tecs_iv) / 8.0))
            elif now - thrust_sp_at < forced_valid:
                thr = thrust_sp
            else:
                thr = 0.5
            # Thrust beyond the trim 0.5 accelerates; the deficit and the
            # climb decelerate.
            acc = 8.0 * (thr - 0.5) - a.drag_deficit - G * math.sin(uav["pitch"])
            uav["v"] = max(8.0, uav["v"] + acc * dt)
        if guided["alt"] is not None or now - pitch_sp_at < forced_valid:
            h_ref = guided["alt"] if guided["alt"] is not None else H0
            if s["attitude_setpoints"] > 0 and mode == cmd_mode and now - roll_sp_at < 0.5 and rel > 4.0:
                s["hold_samples"] += 1
                s["alt_err_max"] = max(s["alt_err_max"], abs(uav["h"] - h_ref))
                v_ref = guided["airspeed"] if guided["airspeed"] is not None else cruise
                s["airspeed_err_max"] = max(s["airspeed_err_max"], abs(uav["v"] - v_ref))
        V = uav["v"]
        if fdm is not None:
            gvx, gvy = fdm.ground_velocity
            uav["x"], uav["y"] = fdm.x, fdm.y
        else:
            yaw_rate = -a.turn_efficiency * G * math.tan(uav["roll"]) / V
            uav["yaw"] = wrap(uav["yaw"] + yaw_rate * dt)
            if k % 10 == 0 and now - roll_sp_at < 0.5:
                s["turns"].append([round(rel, 3), yaw_rate])
            gvx = V * math.cos(uav["yaw"]) + a.wind[0]
            gvy = V * math.sin(uav["yaw"]) + a.wind[1]
            uav["x"] += gvx * dt
            uav["y"] += gvy * dt
        operator = gcs_took_at is not None and primary == GCS
        if servo is not None:
            if operator:
                servo.set_rates(0.2, 0.0, now)  # the ground operator pans slowly right
            elif not a.strict and now - gim_at >= 0.5:
                servo.set_rates(0.0, 0.0, now)
            servo.update(now, uav["roll"], uav["pitch"])
            roll_s, tilt_s, pan_s = servo.joints()
            uav.update(pan=-pan_s, tilt=tilt_s, cam_roll=roll_s)
        elif operator:
            # The ground operator pans slowly right (GIMBAL_MANAGER_SET_MANUAL_CONTROL).
            uav["pan"] = wrap(uav["pan"] - 0.2 * dt)
        elif now - gim_at < 0.5 or a.strict:  # G4: with --strict they never expire
            uav["pan"] = wrap(uav["pan"] - gim_rates[0] * dt)
            uav["tilt"] = max(-1.55, min(0.17, uav["tilt"] + gim_rates[1] * dt))
        if k % 10 == 0:
            # The camera's optical axis in the body (FLU azimuth, elevation).
            az, el = servo.camera_direction() if servo is not None else (uav["pan"], uav["tilt"])
            s["camera"].append([round(rel, 3), round(az, 5), round(el, 5), round(uav["roll"], 5)])
        target[0] += a.target_velocity[0] * dt
        target[1] += a.target_velocity[1] * dt
        rng = math.hypot(target[0] - uav["x"], target[1] - uav["y"])
        s["range_max"] = max(s["range_max"], rng)
        s["range_sum"] += rng
        s["range_n"] += 1
        s["max_abs_roll"] = max(s["max_abs_roll"], abs(uav["roll"]))
        if rel >= a.settle_s:
            s["samples_after"] += 1
            s["outside_after"] += int(rng > a.range_limit)
            s["range_max_after"] = max(s["range_max_after"], rng)
            s["max_alt_err"] = max(s["max_alt_err"], abs(uav["h"] - H0))
        if loiter is not None and s["loiters"] and now - s["loiters"][-1]["t"] > 12.0:
            s["loiter_range_sum"] += rng
            s["loiter_range_n"] += 1
        bearing = math.atan2(uav["y"] - target[1], uav["x"] - target[0])
        if last_bearing is not None:
            s["swept_rad"] -= wrap(bearing - last_bearing)  # clockwise positive
        last_bearing = bearing

        # 3. Telemetry.
        tb = int((now - boot) * 1000)
        yaw_ned = wrap(math.pi / 2 - uav["yaw"])
        if k % 100 == 0:
            base = M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
            if armed:
                base |= M.MAV_MODE_FLAG_SAFETY_ARMED
            conn.mav.heartbeat_send(M.MAV_TYPE_FIXED_WING, ap_type, base, modes[mode], M.MAV_STATE_ACTIVE)
            if a.camera:
                conn.mav.srcComponent = CAMERA_COMPONENT
                conn.mav.heartbeat_send(M.MAV_TYPE_CAMERA, M.MAV_AUTOPILOT_INVALID, 0, 0, M.MAV_STATE_ACTIVE)
                conn.mav.srcComponent = 1
            if a.foreign_system:
                # Another vehicle on the router: disarmed, in FBWA.
                conn.mav.srcSystem = 2
                conn.mav.heartbeat_send(M.MAV_TYPE_FIXED_WING, ap_type, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
                                        modes.get("FBWA", 0), M.MAV_STATE_ACTIVE)
                conn.mav.srcSystem = 1
        if a.foreign_system and k % 2 == 1:
            conn.mav.srcSystem = 2
            conn.mav.attitude_send(int((now - boot) * 1000) + 5, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0)
            conn.mav.srcSystem = 1
        # The body rates (p, q, r) of the truth's Euler rates, as ATTITUDE has them.
        euler_now = (uav["roll"], uav["pitch"], yaw_ned)
        dr, dp, dy = ((euler_now[i] - last_euler[i]) / dt for i in range(3)) if last_euler else (0.0, 0.0, 0.0)
        dy = wrap(dy * dt) / dt
        last_euler = euler_now
        cr, sr, cp, sp = math.cos(uav["roll"]), math.sin(uav["roll"]), math.cos(uav["pitch"]), math.sin(uav["pitch"])
        body_rates = (dr - dy * sp, dp * cr + dy * sr * cp, -dp * sr + dy * cr * cp)
        if k % 2 == 0:
            conn.mav.attitude_send(tb, uav["roll"], uav["pitch"], yaw_ned, *body_rates)
            if servo is not None:
                # M5: the servo outputs before their clamp, body frame, flags 44.
                q_gimbal, gflags = quat(*servo.outputs), servo.flags()
            else:
                # PX4 1.15's AUX gimbal: its outputs, body frame (FRD: yaw right
                # = -pan), flags NEUTRAL | ROLL_LOCK | PITCH_LOCK | YAW_LOCK.
                q_gimbal, gflags = quat(0.0, uav["tilt"], -uav["pan"]), 30
            conn.mav.gimbal_device_attitude_status_send(0, 0, tb, gflags, q_gimbal, math.nan, math.nan, math.nan, 0)
        if k % 10 == 0:
            north, east = uav["y"], uav["x"]
            lat = lat0 + math.degrees(north / EARTH_R)
            lon = lon0 + math.degrees(east / (EARTH_R * math.cos(math.radians(lat0))))
            hdg = int(math.degrees(yaw_ned) % 360 * 100)
            h = uav["h"]
            conn.mav.vfr_hud_send(V, math.hypot(gvx, gvy), hdg // 100, 50, h, 0.0)
            conn.mav.global_position_int_send(tb, int(lat * 1e7), int(lon * 1e7), int((h + home_msl) * 1000),
                                              int(h * 1000), int(gvy * 100), int(gvx * 100), 0, hdg)
            conn.mav.local_position_ned_send(tb, north, east, -h, gvy, gvx, 0.0)
            conn.mav.gimbal_manager_status_send(tb, 0, 0, primary[0], primary[1], 0, 0)
            wn, we = a.wind[1], a.wind[0]
            if px4:
                conn.mav.wind_cov_send(int((now - boot) * 1e6), wn, we, 0.0, 0.1, 0.1, h, 1.0, 1.0)
            else:
                speed = math.hypot(wn, we)
                # WIND.direction: where the wind comes FROM, degrees.
                frm = (math.degrees(math.atan2(-we, -wn)) + 360.0) % 360.0
                conn.mav.wind_send(frm, speed, 0.0)

        # 4. The detector, or the tracking camera.
        if now >= next_frame:
            next_frame += 1.0 / 16.0
            px = project(uav, target, F)
            seen = px is not None and abs(px[0]) < W / 2 and abs(px[1]) < HH / 2
            if rel >= a.settle_s:
                s["frames_after"] += 1
                s["detections_after"] += int(seen)
            if a.camera:
                conn.mav.srcComponent = CAMERA_COMPONENT
                if seen:
                    conn.mav.camera_tracking_image_status_send(
                        M.CAMERA_TRACKING_STATUS_FLAGS_ACTIVE, M.CAMERA_TRACKING_MODE_POINT,
                        M.CAMERA_TRACKING_TARGET_DATA_IN_STATUS,
                        (px[0] + W / 2) / W, (px[1] + HH / 2) / HH, 0.02,
                        math.nan, math.nan, math.nan, math.nan)
                    s["detections"] += 1
                else:
                    conn.mav.camera_tracking_image_status_send(
                        M.CAMERA_TRACKING_STATUS_FLAGS_IDLE, M.CAMERA_TRACKING_MODE_NONE, 0,
                        math.nan, math.nan, math.nan, math.nan, math.nan, math.nan, math.nan)
                conn.mav.srcComponent = 1
                s["camera_frames"] += 1
            else:
                boxes = []
                if seen:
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
    s["loiter_range_mean"] = s["loiter_range_sum"] / max(1, s["loiter_range_n"])
    s["share_outside_after"] = s["outside_after"] / max(1, s["samples_after"])
    s["share_in_image_after"] = s["detections_after"] / max(1, s["frames_after"])
    s["final_mode"] = mode
    s["final_gimbal_rates"] = list(gim_rates)
    s["pan_final"] = uav["pan"]
    s["mount_final"] = [servo.yaw_t, servo.pitch_t] if servo is not None else None  # Y, P (M2)
    s["final_h"] = uav["h"]
    s["final_v"] = uav["v"]
    s["target"] = target
    s["gcs_took_unix"] = gcs_took_at
    sig = getattr(conn.mav, "signing", None)
    s["signed_ok"] = getattr(sig, "goodsig_count", 0) if a.signing_key else 0
    s["signature_rejects"] = (getattr(sig, "badsig_count", 0) + getattr(sig, "reject_count", 0)) if a.signing_key else 0
    # How far ahead of the host's clock the newest signed stamp the bridge
    # sent was, s: a bridge that kept its own clock stays near 0.
    streams = getattr(sig, "stream_timestamps", {}) if a.signing_key else {}
    s["peer_stamp_ahead_s"] = max((ts / 1e5 + 1420070400 - time.time() for ts in streams.values()), default=None)
    json.dump(s, sys.stdout)
    print()


if __name__ == "__main__":
    main()
