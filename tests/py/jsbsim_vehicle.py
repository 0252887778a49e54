#!/usr/bin/env python3
"""A vehicle that flies a JSBSim aircraft (tests/py/jsbsim_flight.py) and
speaks only keepsight's documented wire contract (docs/PROTOCOL.md), with
the eclipse-zenoh Python package and nothing from keepsight.

It flies the airframe's own inner loop (coordinated-turn bank tracking the
commanded yaw rate; pitch for height, throttle for airspeed), moves a rate-
and angle-limited pan-tilt, and moves a ground target along a scenario's
motion (`[target]` of config/scenarios/*.toml), projected into its camera
(docs/MODEL.md) with the scenario's sensor errors (`[camera]`, `[sensors]`
with keepsight's simulator's defaults): pixel noise, dropouts, latency,
focal-length error, attitude and gimbal biases and noise. It publishes
`state` at 40 Hz and `pixels` at 16 Hz of its own simulated clock, applies
each `cmd` under the vehicle's rule (an answer to one of its recent frames,
newer than the last applied: PROTOCOL.md, "Who may command a vehicle"), and
flies the failsafe loiter (`-V_t / R_d`, gimbal held) when no command is
valid.

Pacing: the clock is simulated. JSBSim runs as fast as it goes; after each
frame the vehicle simulates on until the frame's command is due (capture +
detection latency + `--link-s`), then waits (wall clock, at most
`--wait-s`) for the station's answer. So the loop runs at the station's
pace, far faster than real time, and no frame goes unanswered for lack of
time. It prints one JSON summary line on stdout.
"""

import argparse
import json
import math
import os
import random
import sys
import threading
import time
import tomllib

import jsonschema
import zenoh

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from jsbsim_flight import Aircraft, Gimbal, Target  # noqa: E402
# The pinhole projection of docs/MODEL.md (Eq. 4), as the contract's first
# Python vehicle has it.
from vehicle_client import open_client, pixel as project  # noqa: E402

ROOT = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "..")
SCHEMAS = os.path.join(ROOT, "docs", "schemas")
# keepsight's simulator's sensor-error defaults (docs/REPRODUCTION.md,
# "Sensor and calibration errors"); a scenario's [camera] / [sensors] override them.
CAMERA = {"rate_hz": 16.0, "latency_s": 0.06, "pixel_noise_px": 2.0, "dropout_prob": 0.03, "focal_error": 0.02}
SENSORS = {"attitude_noise_rad": [0.0035, 0.0035, 0.0087], "attitude_bias_rad": [0.0087, -0.0052, 0.0175],
           "gimbal_bias_rad": [0.0087, -0.0087], "airspeed_noise_mps": 0.3, "altitude_noise_m": 0.3,
           "ground_velocity_noise_mps": 0.1, "wind_estimate_noise_mps": 0.3,
           "wind_estimate_lag_s": 5.0}
PARAMS = {"camera": {"focal_px": 700.0, "width_px": 1280, "height_px": 720},
          "uav": {"airspeed_mps": 16.0, "altitude_m": 50.0, "yaw_rate_max": 0.5, "yaw_rate_step_max": 0.05},
          "perception": {"range_limit_m": 100.0, "desired_radius_m": 70.0},
          "gimbal": {"pan_rate_max": 1.5, "tilt_rate_max": 1.5, "tilt_min": -1.55, "tilt_max": 0.17}}
STATE_PERIOD = 4  # JSBSim steps of 1/160 s: 40 Hz
FRAME_PERIOD = 10  # 16 Hz
CMD_WINDOW_S = 1.0
MAX_VALID_S = 1.0


def validator(stem):
    with open(os.path.join(SCHEMAS, f"{stem}.schema.json"), encoding="utf-8") as f:
        doc = json.load(f)
    cls = jsonschema.validators.validator_for(doc)
    cls.check_schema(doc)
    return cls(doc)


def load_params(path):
    p = {k: dict(v) for k, v in PARAMS.items()}
    if path:
        with open(path, "rb") as f:
            for table, values in tomllib.load(f).items():
                if isinstance(values, dict):
                    p.setdefault(table, {}).update(values)
    return p


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--endpoint", required=True)
    ap.add_argument("--prefix", default="keepsight")
    ap.add_argument("--id", default="jsb1")
    ap.add_argument("--scenario", required=True, help="a scenario TOML (config/scenarios/): target motion, start, sensors")
    ap.add_argument("--params", default=None, help="keepsight's params file for the airframe (config/jsbsim-j3cub.toml)")
    ap.add_argument("--duration", type=float, default=None, help="simulated seconds (default: the scenario's)")
    ap.add_argument("--settle-s", type=float, default=30.0, help="the turn-in: range and image shares count after it")
    ap.add_argument("--wind", type=float, nargs=2, default=[0.0, 0.0], help="steady wind, ENU m/s (towards)")
    ap.add_argument("--turbulence-w20", type=float, default=0.0,
                    help="JSBSim Milspec Dryden turbulence, wind at 20 ft in m/s (15.4 moderate)")
    ap.add_argument("--air-data", action="store_true", help="state carries ground_vx/vy and wind_x/wind_y")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--link-s", type=float, default=0.02, help="simulated link delay of a command, s")
    ap.add_argument("--wait-s", type=float, default=1.0, help="wall-clock wait for a frame's command, s")
    ap.add_argument("--model", default="J3Cub")
    ap.add_argument("--trace", default=None, help="write a CSV trace (one row per frame) here")
    a = ap.parse_args()

    with open(a.scenario, "rb") as f:
        scen = tomllib.load(f)
    prm = load_params(a.params)
    cam = dict(CAMERA, **scen.get("camera", {}))
    sen = dict(SENSORS, **scen.get("sensors", {}))
    duration = a.duration if a.duration is not None else scen.get("duration_s", 200.0)
    V, H = prm["uav"]["airspeed_mps"], prm["uav"]["altitude_m"]
    u_max, a_max = prm["uav"]["yaw_rate_max"], prm["uav"]["yaw_rate_step_max"]
    R_M, R_d = prm["perception"]["range_limit_m"], prm["perception"]["desired_radius_m"]
    F, W, HH = prm["camera"]["focal_px"], prm["camera"]["width_px"], prm["camera"]["height_px"]
    F_true = F * (1.0 + cam["focal_error"])
    g = prm["gimbal"]
    alpha = math.atan2(H, R_d)
    rng = random.Random(a.seed)

    uav0 = scen.get("uav", {})
    x0, y0 = uav0.get("position_m", [-85.0, 0.0])
    yaw0 = uav0.get("yaw_rad", math.pi / 2)
    target = Target(scen.get("target", {}))
    ac = Aircraft(V, H, x0, y0, yaw0, wind=a.wind, turbulence_w20=a.turbulence_w20,
                  turbulence_seed=a.seed, model=a.model, dt=1.0 / 160.0)
    dx, dy = target.x - x0, target.y - y0
    gim = Gimbal(math.atan2(dy, dx) - yaw0, -math.atan2(H, math.hypot(dx, dy)),
                 rate_max=min(g["pan_rate_max"], g["tilt_rate_max"]), tilt_range=(g["tilt_min"], g["tilt_max"]))

    session = open_client(a.endpoint)
    base = f"{a.prefix}/uav/{a.id}"
    cv = threading.Condition()
    inbox = []

    heard = set()  # seqs answered, for the pacing

    def on_cmd(sample):
        text = sample.payload.to_string()
        try:
            s = json.loads(text).get("seq")
        except (ValueError, AttributeError):
            s = None
        with cv:
            inbox.append(text)
            heard.add(s)
            cv.notify_all()

    stations = []

    def on_station(sample):
        if sample.kind == zenoh.SampleKind.PUT:
            with cv:
                stations.append(str(sample.key_expr))
                cv.notify_all()

    sub = session.declare_subscriber(f"{base}/cmd", on_cmd)
    st_sub = session.liveliness().declare_subscriber(f"{a.prefix}/station/*/alive", on_station, history=True)
    token = session.liveliness().declare_token(f"{base}/alive")
    enc = zenoh.Encoding.APPLICATION_JSON
    check = {stem: validator(stem) for stem in ["cmd", "state", "pixels"]}
    schema_errors = []

    def valid(stem, msg):
        err = next(iter(check[stem].iter_errors(msg)), None)
        if err is not None:
            schema_errors.append(f"{stem}: {err.message}")
        return err is None

    # The station first: a frame it cannot hear is lost.
    wall0 = time.monotonic()
    with cv:
        cv.wait_for(lambda: stations, timeout=20.0)

    cmd = None  # the applied command: rates, arrival time, validity
    last_applied_seq = -1
    sent = {}  # seq -> (t, sim time sent)
    pending = []  # frames captured, not yet delivered: (deliver_at, msg)
    awaiting = []  # (due sim time, seq): frames whose answer the pacing waits for
    st = {"frames": 0, "detections": 0, "in_image": 0, "commands": 0, "bad_commands": 0,
          "refused": {}, "unanswered": 0, "failsafe_s": 0.0, "failsafe_entries": 0,
          "max_abs_yaw_rate": 0.0, "max_yaw_rate_step": 0.0, "max_abs_pan_rate": 0.0, "max_abs_tilt_rate": 0.0,
          "limit_violations": 0, "first_violations": [], "modes": {}}
    n_after = out_after = img_after = 0
    max_r = max_r_after = 0.0
    sq_s2 = 0.0
    n_s2 = 0
    alt_err = air_err = 0.0
    max_bank = 0.0
    prev_rate = None
    in_failsafe = False
    step = 0
    seq = 0
    trace = open(a.trace, "w", encoding="utf-8") if a.trace else None
    if trace:
        trace.write("t,x,y,yaw,roll,pitch,airspeed,altitude,target_x,target_y,range,u_cmd,yaw_rate,mode\n")
    dt = ac.dt
    n_steps = int(round(duration / dt))
    b_att, n_att = sen["attitude_bias_rad"], sen["attitude_noise_rad"]
    b_gim = sen["gimbal_bias_rad"]
    mode = ""
    wind_est = list(ac.wind)
    while step < n_steps:
        t = step * dt
        # 1. Commands that arrived: the vehicle's rule, then the limits.
        with cv:
            got, inbox[:] = list(inbox), []
        for text in got:
            try:
                c = json.loads(text)
                rates = [c["yaw_rate"], c["pan_rate"], c["tilt_rate"]]
                ok = valid("cmd", c) and c["schema"] == 1 and all(
                    isinstance(r, (int, float)) and math.isfinite(r) and abs(r) <= 10.0 for r in rates)
            except (ValueError, KeyError, TypeError):
                ok = False
            if not ok:
                st["bad_commands"] += 1
                continue
            frame = sent.get(c["seq"])
            why = None
            if frame is None or frame[0] != c["t"]:
                why = "not_an_answer"
            elif t - frame[1] > CMD_WINDOW_S:
                why = "too_old"
            elif c["seq"] <= last_applied_seq:
                why = "repeated"
            if why:
                st["refused"][why] = st["refused"].get(why, 0) + 1
                continue
            last_applied_seq = c["seq"]
            cmd = {"rates": rates, "until": t + min(c["valid_ms"] / 1000.0, MAX_VALID_S)}
            st["commands"] += 1
            mode = c["mode"]
            st["modes"][mode] = st["modes"].get(mode, 0) + 1
            u = rates[0]
            st["max_abs_yaw_rate"] = max(st["max_abs_yaw_rate"], abs(u))
            st["max_abs_pan_rate"] = max(st["max_abs_pan_rate"], abs(rates[1]))
            st["max_abs_tilt_rate"] = max(st["max_abs_tilt_rate"], abs(rates[2]))
            bad = abs(u) > u_max + 1e-9 or abs(rates[1]) > g["pan_rate_max"] + 1e-9 \
                or abs(rates[2]) > g["tilt_rate_max"] + 1e-9
            if prev_rate is not None:
                st["max_yaw_rate_step"] = max(st["max_yaw_rate_step"], abs(u - prev_rate))
                bad = bad or abs(u - prev_rate) > a_max + 1e-9
            if bad and len(st["first_violations"]) < 5:
                st["first_violations"].append({"t": t, "seq": c["seq"], "mode": mode, "rates": rates, "prev": prev_rate})
            prev_rate = u
            st["limit_violations"] += int(bad)
        # 2. Fly: the command while valid, else the failsafe loiter.
        live = cmd is not None and t < cmd["until"]
        started = cmd is not None or t >= 1.0  # a first command may take 1 s (startup grace)
        if live:
            u, pan_rate, tilt_rate = cmd["rates"]
        elif started:
            u, pan_rate, tilt_rate = -V / R_d, 0.0, 0.0
        else:
            u, pan_rate, tilt_rate = 0.0, 0.0, 0.0
        failsafe = started and not live
        if failsafe and not in_failsafe:
            st["failsafe_entries"] += 1
        in_failsafe = failsafe
        if failsafe:
            st["failsafe_s"] += dt
        ac.step(dt, yaw_rate=u)
        # The autopilot's wind estimate: the air mass's total velocity
        # (steady wind and gusts) through a first-order lag.
        w_now, k_w = ac.wind, dt / sen["wind_estimate_lag_s"]
        wind_est = [wind_est[i] + (w_now[i] - wind_est[i]) * k_w for i in range(2)]
        gim.step(dt, pan_rate, tilt_rate)
        target.step(dt)
        step += 1
        t = step * dt
        r = math.hypot(target.x - ac.x, target.y - ac.y)
        max_r = max(max_r, r)
        max_bank = max(max_bank, abs(ac.roll))
        # 3. State, with the sensors' errors.
        if step % STATE_PERIOD == 0:
            state = {"schema": 1, "t": t,
                     "roll": ac.roll + b_att[0] + rng.gauss(0, n_att[0]),
                     "pitch": ac.pitch + b_att[1] + rng.gauss(0, n_att[1]),
                     "yaw": ac.yaw + b_att[2] + rng.gauss(0, n_att[2]),
                     "pan": gim.pan + b_gim[0], "tilt": gim.tilt + b_gim[1],
                     "airspeed": ac.airspeed + rng.gauss(0, sen["airspeed_noise_mps"]),
                     "altitude": ac.altitude + rng.gauss(0, sen["altitude_noise_m"]),
                     "x": ac.x, "y": ac.y, "target_x": target.x, "target_y": target.y, "failsafe": failsafe}
            if a.air_data:
                gv, wv = ac.ground_velocity, wind_est
                ng, nw = sen["ground_velocity_noise_mps"], sen["wind_estimate_noise_mps"]
                state.update(ground_vx=gv[0] + rng.gauss(0, ng), ground_vy=gv[1] + rng.gauss(0, ng),
                             wind_x=wv[0] + rng.gauss(0, nw), wind_y=wv[1] + rng.gauss(0, nw))
            if step == STATE_PERIOD:
                valid("state", state)
            session.put(f"{base}/state", json.dumps(state), encoding=enc)
        # 4. A frame: captured now (truth attitude), delivered after the latency.
        if step % FRAME_PERIOD == 0:
            seq += 1
            st["frames"] += 1
            d = [target.x - ac.x, target.y - ac.y, -ac.altitude]
            p = project(ac.roll, ac.pitch, ac.yaw, gim.pan, gim.tilt, d, F_true)
            seen = p is not None and abs(p[0]) <= W / 2 and abs(p[1]) <= HH / 2
            msg = {"schema": 1, "t": t, "seq": seq, "detected": False, "f": F, "width": W, "height": HH}
            if seen:
                st["in_image"] += 1
                if rng.random() >= cam["dropout_prob"]:
                    pu = p[0] + rng.gauss(0, cam["pixel_noise_px"])
                    pv = p[1] + rng.gauss(0, cam["pixel_noise_px"])
                    pu, pv = max(-W / 2, min(W / 2, pu)), max(-HH / 2, min(HH / 2, pv))
                    msg.update(detected=True, u=pu, v=pv)
                    st["detections"] += 1
            # The truth ideal-state pixel s2 (true heading, nominal f and alpha).
            s2 = project(0.0, 0.0, ac.yaw, -math.pi / 2, -alpha, d, F)
            if s2 is not None:
                sq_s2 += s2[0] ** 2 + s2[1] ** 2
                n_s2 += 1
            if t >= a.settle_s:
                n_after += 1
                out_after += int(r > R_M)
                img_after += int(seen)
                max_r_after = max(max_r_after, r)
                alt_err = max(alt_err, abs(ac.altitude - H))
                air_err = max(air_err, abs(ac.airspeed - V))
            if seq == 1:
                valid("pixels", msg)
            pending.append((t + cam["latency_s"], msg))
            if trace:
                trace.write(f"{t:.4f},{ac.x:.2f},{ac.y:.2f},{ac.yaw:.4f},{ac.roll:.4f},{ac.pitch:.4f},"
                            f"{ac.airspeed:.2f},{ac.altitude:.2f},{target.x:.2f},{target.y:.2f},{r:.2f},"
                            f"{u:.4f},{ac.yaw_rate:.4f},{mode}\n")
        while pending and pending[0][0] <= t + 1e-9:
            _, msg = pending.pop(0)
            sent[msg["seq"]] = (msg["t"], t)
            if len(sent) > 256:
                sent.pop(min(sent))
            session.put(f"{base}/pixels", json.dumps(msg), encoding=enc)
            awaiting.append((t + a.link_s, msg["seq"]))
        # 5. Pacing: a command due now waits for the station (wall clock, bounded).
        while awaiting and awaiting[0][0] <= t + 1e-9:
            _, want = awaiting.pop(0)
            with cv:
                if not cv.wait_for(lambda: want in heard, timeout=a.wait_s):
                    st["unanswered"] += 1
                heard.discard(want)

    wall = time.monotonic() - wall0
    out = dict(st)
    out.update({
        "sim_s": n_steps * dt, "wall_s": wall, "speedup": n_steps * dt / max(wall, 1e-9),
        "max_range_m": max_r, "max_range_after_m": max_r_after, "range_limit_m": R_M,
        "share_outside_after": out_after / max(1, n_after),
        "share_in_image_after": img_after / max(1, n_after),
        "share_in_image": st["in_image"] / max(1, st["frames"]),
        "rmse_s2_px": math.sqrt(sq_s2 / max(1, n_s2)),
        "max_bank_rad": max_bank, "stations": sorted(set(stations)),
        "schema_errors": len(schema_errors), "first_schema_errors": schema_errors[:5],
        "max_altitude_error_m": alt_err, "max_airspeed_error_mps": air_err,
    })
    if trace:
        trace.close()
    print(json.dumps(out))
    token.undeclare()
    st_sub.undeclare()
    sub.undeclare()
    session.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
