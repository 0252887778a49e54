"""The figures of a SITL flight (tests/py/sitl_camera.py), from what the
stand-in recorded: the simulator's truth, the camera's frames, the bridge's
`state`, the station's `cmd` and the tap's copy of the MAVLink link.

Each phase's figures are named for what the tests assert; angles are in
degrees, distances in metres, times in autopilot seconds.
"""

import bisect
import math

import sitl_autopilot as sa

YAW_LOCK = 16  # GIMBAL_DEVICE_FLAGS_YAW_LOCK
THROTTLE_IGNORE = 64  # ATTITUDE_TARGET_TYPEMASK_THROTTLE_IGNORE


def percentile(values, q):
    if not values:
        return None
    v = sorted(values)
    i = min(len(v) - 1, max(0, int(math.ceil(q / 100.0 * len(v))) - 1))
    return v[i]


def corr(a, b):
    n = len(a)
    if n < 3:
        return None
    ma, mb = sum(a) / n, sum(b) / n
    va = sum((x - ma) ** 2 for x in a)
    vb = sum((y - mb) ** 2 for y in b)
    if va <= 0 or vb <= 0:
        return None
    return sum((x - ma) * (y - mb) for x, y in zip(a, b)) / math.sqrt(va * vb)


def wrap(a):
    return (a + math.pi) % (2 * math.pi) - math.pi


def state_axis(s):
    """The optical axis (ENU) of a keepsight `state`: the chain of
    docs/MODEL.md, Rz(yaw) Ry(-pitch) Rx(roll) Rz(pan) Ry(-tilt), applied to x."""
    r = sa.mul(sa.mul(sa.mul(sa.mul(sa.rz(s["yaw"]), sa.ry(-s["pitch"])), sa.rx(s["roll"])), sa.rz(s["pan"])), sa.ry(-s["tilt"]))
    return (r[0][0], r[1][0], r[2][0])


def angle_deg(a, b):
    dot = sum(x * y for x, y in zip(a, b))
    na = math.sqrt(sum(x * x for x in a))
    nb = math.sqrt(sum(x * x for x in b))
    return math.degrees(math.acos(max(-1.0, min(1.0, dot / (na * nb)))))


def fit_circle(points):
    """Least-squares circle (Kasa) through (x, y) points: centre, radius."""
    n = len(points)
    if n < 10:
        return None
    sx = sum(p[0] for p in points) / n
    sy = sum(p[1] for p in points) / n
    u = [(p[0] - sx, p[1] - sy) for p in points]
    suu = sum(a * a for a, _ in u)
    svv = sum(b * b for _, b in u)
    suv = sum(a * b for a, b in u)
    suuu = sum(a**3 for a, _ in u)
    svvv = sum(b**3 for _, b in u)
    suvv = sum(a * b * b for a, b in u)
    svuu = sum(b * a * a for a, b in u)
    det = suu * svv - suv * suv
    if abs(det) < 1e-9:
        return None
    uc = (0.5 * (suuu + suvv) * svv - 0.5 * (svvv + svuu) * suv) / det
    vc = (0.5 * (svvv + svuu) * suu - 0.5 * (suuu + suvv) * suv) / det
    r = math.sqrt(uc * uc + vc * vc + (suu + svv) / n)
    return (uc + sx, vc + sy), r


class Series:
    """Truth samples sorted by time, for interpolation and rates."""

    def __init__(self, rows):
        self.rows = sorted(rows, key=lambda r: r["t"])
        self.ts = [r["t"] for r in self.rows]

    def near(self, t, tol=0.05):
        i = bisect.bisect_left(self.ts, t)
        best = None
        for j in (i - 1, i):
            if 0 <= j < len(self.rows) and abs(self.ts[j] - t) <= tol:
                if best is None or abs(self.ts[j] - t) < abs(best["t"] - t):
                    best = self.rows[j]
        return best

    def axis_at(self, t):
        i = bisect.bisect_left(self.ts, t)
        if i <= 0 or i >= len(self.rows) or self.ts[i] - self.ts[i - 1] > 0.1:
            return None
        a, b = self.rows[i - 1], self.rows[i]
        w = (t - a["t"]) / max(1e-9, b["t"] - a["t"])
        return tuple(x + w * (y - x) for x, y in zip(a["axis"], b["axis"])), a["roll"] + w * (b["roll"] - a["roll"])

    def rate(self, key, t, before=0.05, after=0.15):
        a, b = self.near(t - before), self.near(t + after)
        if a is None or b is None or b["t"] <= a["t"]:
            return None
        return wrap(b[key] - a[key]) / (b["t"] - a["t"])

    def between(self, t0, t1):
        return [r for r in self.rows if t0 <= r["t"] < t1]


def same_loop(truth):
    """The truth samples whose every part the autopilot stamped in one
    cycle, by that cycle's time in ms: the ATTITUDE beside the simulator's
    state and the servo outputs within 1.5 ms of each other. The stamps
    are ArduPilot's own, so a `state` (stamped with its ATTITUDE) pairs
    with the truth of its very cycle, however late either reached us;
    PX4's truth has no such stamps and this is empty."""
    out = {}
    for r in truth.rows:
        ekf, servo_t = r.get("ekf"), r.get("servo_t")
        if ekf is not None and servo_t is not None and abs(ekf[0] - servo_t) < 0.0015:
            out.setdefault(round(ekf[0] * 1000), r)
    return out


def direction_errors(states, truth, t0, t1, flags_at=None, need_flags=None):
    """The angle between each `state`'s optical axis and the true one at
    the state's time, split into all samples and banked ones (|roll| > 10):
    the truth of the state's own autopilot cycle where the autopilot stamps
    it ([`same_loop`]), else the truth interpolated at the state's time."""
    out, banked = [], []
    cycles = same_loop(truth)
    for s in states:
        if not (t0 <= s.get("t", -1) < t1):
            continue
        if need_flags is not None and not (flags_at(s["t"]) & need_flags):
            continue
        if cycles:
            r = cycles.get(round(s["t"] * 1000))
            at = (r["axis"], r["roll"]) if r is not None else None
        else:
            at = truth.axis_at(s["t"])
        if at is None:
            continue
        axis, roll = at
        e = angle_deg(state_axis(s), axis)
        out.append(e)
        if abs(roll) > math.radians(10):
            banked.append(e)
    return out, banked


def frd_to_flu(v):
    """A body vector from FRD (the simulator's) to keepsight's FLU."""
    return (v[0], -v[1], -v[2])


def state_body_axis(s):
    """The optical axis in the body (FLU) of a `state`'s pan and tilt."""
    ct = math.cos(s["tilt"])
    return (ct * math.cos(s["pan"]), ct * math.sin(s["pan"]), math.sin(s["tilt"]))


def ned_axis(att, a_body):
    """The body (FRD) vector `a_body` in NED at attitude (roll, pitch, yaw)."""
    r = sa.euler_zyx(*att)
    return [sum(r[i][k] * a_body[k] for k in range(3)) for i in range(3)]


def direction_parts(states, truth, t0, t1):
    """A `state`'s direction error split into its parts, to say which part
    a direction check measures:
    - `mount`: the state's pan and tilt against the true camera axis in the
      body (the servo outputs), at the state's time: the bridge's reading
      of the mount alone;
    - `attitude`: the autopilot's attitude estimate (ATTITUDE) against the
      simulator's, both turning the same true body axis: what no bridge
      can mend, the estimate's own error;
    - `pairing`: how far apart in time the truth's parts are (the servo
      outputs' boot time against the truth sample's estimated time), ms."""
    # The true body axis on the servo outputs' own clock (their boot time
    # stamps), interpolated to each state's time.
    rows = sorted((r for r in truth.between(t0 - 1, t1 + 1) if r.get("servo_t") is not None and r.get("a_body")),
                  key=lambda r: r["servo_t"])
    ts = [r["servo_t"] for r in rows]

    def body_at(t):
        i = bisect.bisect_left(ts, t)
        if i <= 0 or i >= len(rows) or ts[i] - ts[i - 1] > 0.1 or ts[i] <= ts[i - 1]:
            return None
        a, b = rows[i - 1], rows[i]
        w = (t - ts[i - 1]) / (ts[i] - ts[i - 1])
        return tuple(x + w * (y - x) for x, y in zip(a["a_body"], b["a_body"])), a["roll"]

    def mount_errors(lag):
        out, banked = [], []
        for s in states:
            if not (t0 <= s.get("t", -1) < t1):
                continue
            at = body_at(s["t"] - lag)
            if at is None:
                continue
            e = angle_deg(state_body_axis(s), frd_to_flu(at[0]))
            out.append(e)
            if abs(at[1]) > math.radians(10):
                banked.append(e)
        return out, banked

    mount, mount_banked = mount_errors(0.0)
    # The lag of the state's pan and tilt behind the servos that fits best.
    lags = [k / 1000.0 for k in range(-60, 61, 5)]
    fit = min(lags, key=lambda lag: percentile(mount_errors(lag)[0], 50) or 1e9) if mount else None
    att, pairing = [], []
    for r in truth.between(t0, t1):
        if r.get("ekf") is None or r.get("a_body") is None:
            continue
        t_ekf, roll, pitch, yaw = r["ekf"]
        if abs(t_ekf - r["t"]) > 0.03:
            continue
        att.append(angle_deg(ned_axis((roll, pitch, yaw), r["a_body"]), ned_axis((r["roll"], r["pitch"], r["yaw"]), r["a_body"])))
        if r.get("servo_t") is not None:
            pairing.append(abs(r["t"] - r["servo_t"]) * 1000.0)
    return {
        "mount_lag_fit_ms": fit * 1000.0 if fit is not None else None,
        "mount_err_at_fit_deg_p50": percentile(mount_errors(fit)[0], 50) if fit is not None else None,
        **spread(mount, "mount_err_deg"),
        **spread(mount_banked, "mount_err_banked_deg"),
        **spread(att, "attitude_err_deg"),
        **spread(pairing, "servo_pairing_ms"),
    }


def spread(values, name):
    return {
        f"{name}_n": len(values),
        f"{name}_p50": percentile(values, 50),
        f"{name}_p95": percentile(values, 95),
        f"{name}_max": max(values) if values else None,
    }


def tap_rows(rec, kind, direction, t0=None, t1=None):
    """The tap's rows of `kind` sent `direction`, in [t0, t1) (all without a window)."""
    def inside(t):
        return t0 is None or (t is not None and t0 <= t < t1)

    return [(t, r) for t, d, k, r in rec.tap if k == kind and d == direction and inside(t)]


def commands_sent(rec, t0, t1):
    out = {}
    for kind in ("COMMAND_LONG", "COMMAND_INT"):
        for _, r in tap_rows(rec, kind, "to_autopilot", t0, t1):
            out[str(r["command"])] = out.get(str(r["command"]), 0) + 1
    return out


def acks(rec, t0, t1):
    out = {}
    for _, r in tap_rows(rec, "COMMAND_ACK", "to_bridge", t0, t1):
        key = f"{r['command']}:{r['result']}"
        out[key] = out.get(key, 0) + 1
    return out


def modes(rec, t0, t1):
    seen, last = [], None
    for t, r in tap_rows(rec, "HEARTBEAT", "to_bridge", t0, t1):
        if r["mode"] != last:
            seen.append([round(t - t0, 2), r["mode"]])
            last = r["mode"]
    return seen


def gimbal_follow(rec, truth, t0, t1):
    """The station's pan/tilt rates against the camera's true ones after
    the gimbal manager named the bridge its primary controller."""
    ids = list(rec.bridge_ids) if rec.bridge_ids else None
    hand = [t for t, r in tap_rows(rec, "GIMBAL_MANAGER_STATUS", "to_bridge", t0, t1) if ids and r["primary"] == ids]
    sent = tap_rows(rec, "GIMBAL_MANAGER_SET_PITCHYAW", "to_autopilot", t0, t1) + tap_rows(
        rec, "GIMBAL_MANAGER_SET_ATTITUDE", "to_autopilot", t0, t1
    )
    out = {"handshake_s": (hand[0] - t0) if hand else None, "gimbal_setpoints": len(sent)}
    if not hand:
        return out
    cmds = sorted((t, c) for t, c in rec.cmds if t is not None and hand[0] + 1 <= t < t1)
    cp, mp, ct, mt, tilts = [], [], [], [], []
    ts = [t for t, _ in cmds]
    k = hand[0] + 1.0
    while k < t1:
        i = bisect.bisect_right(ts, k) - 1
        if i >= 0 and k - ts[i] <= 0.5:
            c = cmds[i][1]
            p, q = truth.rate("pan", k), truth.rate("tilt", k)
            if p is not None and q is not None:
                cp.append(c["pan_rate"])
                mp.append(p)
                ct.append(c["tilt_rate"])
                mt.append(q)
                row = truth.near(k)
                tilts.append(row["tilt"] if row else None)
        k += 0.1
    out.update(
        {
            "rate_samples": len(cp),
            "pan_rate_corr": corr(cp, mp),
            "tilt_rate_corr": corr(ct, mt),
            "pan_rate_rms_error": math.sqrt(sum((a - b) ** 2 for a, b in zip(cp, mp)) / len(cp)) if cp else None,
            "cmd_pan_rate_rms": math.sqrt(sum(a * a for a in cp) / len(cp)) if cp else None,
        }
    )
    # The pan of a ray near the body's down axis is singular (its rate grows
    # without bound as the ray nears it): the same figures off the nadir.
    off = [i for i, t in enumerate(tilts) if t is not None and abs(t) <= math.radians(60.0)]
    out.update(
        {
            "rate_samples_off_nadir": len(off),
            "pan_rate_corr_off_nadir": corr([cp[i] for i in off], [mp[i] for i in off]),
            "tilt_rate_corr_off_nadir": corr([ct[i] for i in off], [mt[i] for i in off]),
            "pan_rate_rms_error_off_nadir": math.sqrt(sum((cp[i] - mp[i]) ** 2 for i in off) / len(off)) if off else None,
        }
    )
    return out


def setpoints(rec, t0, t1):
    att = tap_rows(rec, "SET_ATTITUDE_TARGET", "to_autopilot", t0, t1)
    masks = {}
    for _, r in att:
        masks[str(r["mask"])] = masks.get(str(r["mask"]), 0) + 1
    pos = [r for t, d, k, r in rec.tap if d == "to_autopilot" and k.startswith("SET_POSITION_TARGET") and t is not None and t0 <= t < t1]
    return {
        "attitude_setpoints": len(att),
        "attitude_masks": masks,
        "throttle_forced": sum(1 for _, r in att if not r["mask"] & THROTTLE_IGNORE),
        "max_abs_roll_setpoint_deg": max((abs(math.degrees(r["roll"])) for _, r in att), default=None),
        "position_setpoints": len(pos),
    }


def share_in_mode(rec, t0, t1, command_mode):
    """The share of the autopilot's heartbeats in [t0, t1) in the command mode."""
    beats = [command_mode(r["mode"]) for _, r in tap_rows(rec, "HEARTBEAT", "to_bridge", t0, t1)]
    return sum(beats) / len(beats) if beats else None


def phase_figures(rec, args, truth, t0, t1, turn_in, command_mode):
    frames = [f for f in rec.frames if t0 <= f["t"] < t1]
    after = [f for f in frames if f["t"] >= t0 + turn_in]
    tr = truth.between(t0, t1)
    states = [s for s in rec.states if t0 <= s.get("t", -1) < t1]
    errs, banked = direction_errors(rec.states, truth, t0, t1)
    out = {
        "duration_s": t1 - t0,
        "frames": len(frames),
        "frames_after_turn_in": len(after),
        "turn_in_s": turn_in,
        "share_in_image": sum(f["in_image"] for f in frames) / len(frames) if frames else None,
        "share_in_image_after": sum(f["in_image"] for f in after) / len(after) if after else None,
        "share_outside_after": sum(f["range"] > args.range_limit for f in after) / len(after) if after else None,
        "max_range_m": max((f["range"] for f in frames), default=None),
        "max_range_after_m": max((f["range"] for f in after), default=None),
        "mean_range_after_m": sum(f["range"] for f in after) / len(after) if after else None,
        "max_height_error_m": max((abs(r["h"] - args.altitude) for r in tr), default=None),
        "min_airspeed": min((r["airspeed"] for r in tr if r["airspeed"] is not None), default=None),
        "max_airspeed": max((r["airspeed"] for r in tr if r["airspeed"] is not None), default=None),
        "max_abs_roll_deg": max((abs(math.degrees(r["roll"])) for r in tr), default=None),
        "states": len(states),
        "state_rate_hz": len(states) / (t1 - t0) if t1 > t0 else None,
        "cmds": sum(1 for t, _ in rec.cmds if t is not None and t0 <= t < t1),
        "failsafe_states": sum(1 for s in states if s.get("failsafe")),
        "commands_sent": commands_sent(rec, t0, t1),
        "acks": acks(rec, t0, t1),
        "modes": modes(rec, t0, t1),
        "share_in_command_mode_after": share_in_mode(rec, t0 + turn_in, t1, command_mode),
    }
    out.update(spread(errs, "dir_err_deg"))
    out.update(spread(banked, "dir_err_banked_deg"))
    out.update(direction_parts(rec.states, truth, t0, t1))
    out["series"] = phase_series(rec, frames, t0)
    out.update(setpoints(rec, t0, t1))
    out.update(gimbal_follow(rec, truth, t0, t1))
    return out


def phase_series(rec, frames, t0, every=5.0):
    """One row every `every` s of the phase, for reading a flight back:
    seconds into it, range (m), roll (deg), the station's last yaw rate
    (rad/s), the commands of the last `every` s and the height above home
    (m)."""
    cmds = sorted((t, c) for t, c in rec.cmds if t is not None)
    ts = [t for t, _ in cmds]
    rows, next_k = [], 0.0
    for f in frames:
        k = f["t"] - t0
        if k < next_k:
            continue
        next_k = k + every
        i = bisect.bisect_right(ts, f["t"]) - 1
        yaw = cmds[i][1].get("yaw_rate") if i >= 0 else None
        n = i + 1 - bisect.bisect_left(ts, f["t"] - every)
        rows.append([round(k, 1), round(f["range"], 1), round(math.degrees(f["roll"]), 1),
                     round(yaw, 3) if isinstance(yaw, (int, float)) else None, n, round(f["h"], 1)])
    return rows


def loiter_figures(rec, truth, t0, t1, home):
    """The loss-of-command loiter: the requests the bridge sent, the circle
    flown after 15 s, and whether the camera kept slewing."""
    frames = [f for f in rec.frames if t0 <= f["t"] < t1]
    out = {"share_in_image": sum(f["in_image"] for f in frames) / len(frames) if frames else None}
    reqs = []
    for t, d, k, r in rec.tap:
        if t is None or not t0 <= t < t1:
            continue
        if d == "to_autopilot" and k == "COMMAND_INT" and r["command"] in (192, 34):
            f = min(frames, key=lambda f: abs(f["t"] - t)) if frames else None
            e, n = sa.enu_of(r["x"] / 1e7, r["y"] / 1e7, home)
            reqs.append({"after_s": t - t0, "command": r["command"], "radius": r["params"][2 if r["command"] == 192 else 0],
                         "centre": (e, n), "centre_error_m": math.hypot(e - f["target"][0], n - f["target"][1]) if f else None})
        elif d == "to_autopilot" and k == "COMMAND_LONG" and r["command"] == 176:
            reqs.append({"after_s": t - t0, "command": 176, "params": r["params"][:3]})
    out["requests"] = reqs
    settle = min(15.0, 0.5 * (t1 - t0))
    pts = [(r["e"], r["n"]) for r in truth.between(t0 + settle, t1)]
    fit = fit_circle(pts)
    if fit is not None and frames:
        (ce, cn), radius = fit
        te, tn = frames[0]["target"]
        out.update({"flown_radius_m": radius, "flown_centre_error_m": math.hypot(ce - te, cn - tn)})
        centred = [q for q in reqs if q.get("centre") is not None]
        if centred:
            qe, qn = centred[0]["centre"]
            out["flown_centre_to_request_m"] = math.hypot(ce - qe, cn - qn)
    a, b = truth.near(t0 + 1.0, 0.1), truth.near(t1 - 0.2, 0.3)
    out["pan_drift_deg"] = abs(math.degrees(wrap(b["pan"] - a["pan"]))) if a and b else None
    zeroed = [r for t, r in tap_rows(rec, "GIMBAL_MANAGER_SET_PITCHYAW", "to_autopilot", t0, t1)
              + tap_rows(rec, "GIMBAL_MANAGER_SET_ATTITUDE", "to_autopilot", t0, t1)
              if r["pitch_rate"] == 0 and r["yaw_rate"] == 0]
    out["gimbal_zeroed"] = len(zeroed)
    out["modes"] = modes(rec, t0, t1)
    out["acks"] = acks(rec, t0, t1)
    out.update(setpoints(rec, t0, t1))
    return out


def return_figures(rec, t0, t1, command_mode):
    """The station is back: the first command, the first heartbeat in the
    command mode after it and the first setpoint."""
    cmds = sorted(t for t, _ in rec.cmds if t is not None and t0 <= t < t1)
    out = {"first_cmd_s": (cmds[0] - t0) if cmds else None, "cmds": len(cmds), "modes": modes(rec, t0, t1)}
    if cmds:
        hb = [t for t, r in tap_rows(rec, "HEARTBEAT", "to_bridge", cmds[0], t1) if command_mode(r["mode"])]
        out["in_command_mode_after_cmd_s"] = (hb[0] - cmds[0]) if hb else None
        sp = [t for t, d, k, r in rec.tap
              if t is not None and d == "to_autopilot" and (k == "SET_ATTITUDE_TARGET" or k.startswith("SET_POSITION_TARGET")) and t >= cmds[0]]
        out["setpoints_after_cmd_s"] = (sp[0] - cmds[0]) if sp else None
    out["commands_sent"] = commands_sent(rec, t0, t1)
    return out


def intervals(rec):
    """Each SET_MESSAGE_INTERVAL the bridge sent (message id, Hz), and the
    autopilot's answers to them, in order."""
    sent = [(int(r["params"][0]), round(1e6 / r["params"][1], 2) if r["params"][1] > 0 else r["params"][1])
            for _, r in tap_rows(rec, "COMMAND_LONG", "to_autopilot") if r["command"] == 511]
    answers = [r["result"] for _, r in tap_rows(rec, "COMMAND_ACK", "to_bridge") if r["command"] == 511]
    firsts = {}
    for (mid, hz), res in zip(sent, answers):
        firsts.setdefault(f"{mid}@{hz}", res)
    return {"interval_requests": len(sent), "interval_results": firsts, "interval_denied": sum(1 for a in answers if a != 0)}


def flags_timeline(rec):
    rows = [(t, r["flags"]) for t, r in tap_rows(rec, "GIMBAL_DEVICE_ATTITUDE_STATUS", "to_bridge") if t is not None]
    ts = [t for t, _ in rows]

    def at(t):
        i = bisect.bisect_right(ts, t) - 1
        return rows[i][1] if i >= 0 else 0

    seen = {}
    for _, f in rows:
        seen[str(f)] = seen.get(str(f), 0) + 1
    return at, seen


def clock_figures(rec, clock, t_hand):
    """The autopilot's clock against the wall clock, and the bridge's
    capture times against the stand-in's: `rate` is autopilot seconds per
    wall second over the flight divided by the speed-up (1 for a simulator
    that keeps up), `rate_10s` its least and greatest over 10 s windows;
    `capture_err_ms` is each `pixels.t` minus the autopilot time of the
    frame it was made from (the last one sent before it arrived), from
    the hand-over on, with `capture_err_series` one every 10 s."""
    pairs = list(clock.pairs)
    out = {}
    if len(pairs) >= 2:
        (w0, b0), (w1, b1) = pairs[0], pairs[-1]
        out["rate"] = (b1 - b0) / (w1 - w0) / clock.speedup if w1 > w0 else None
        rates = []
        for i in range(len(pairs)):
            j = bisect.bisect_left([p[0] for p in pairs], pairs[i][0] + 10.0)
            if j < len(pairs):
                rates.append((pairs[j][1] - pairs[i][1]) / (pairs[j][0] - pairs[i][0]) / clock.speedup)
        if rates:
            out["rate_10s"] = [min(rates), max(rates)]
    frames = [(f["wall"], f["t"]) for f in rec.frames if f.get("wall") is not None]
    walls = [w for w, _ in frames]
    errs, series, next_k = [], [], 0.0
    for wall, t in rec.pixels:
        i = bisect.bisect_right(walls, wall) - 1
        if t is None or i < 0 or frames[i][1] is None or frames[i][1] < t_hand:
            continue
        e = 1000.0 * (t - frames[i][1])
        errs.append(e)
        k = frames[i][1] - t_hand
        if k >= next_k:
            series.append([round(k, 1), round(e, 1)])
            next_k = k + 10.0
    if errs:
        mags = [abs(e) for e in errs]
        out["capture_err_ms"] = {"n": len(errs), "p50": percentile(mags, 50), "p95": percentile(mags, 95), "max": max(mags),
                                 "mean": sum(errs) / len(errs)}
        out["capture_err_series"] = series
    out["pixels_seen"] = len(rec.pixels)
    try:
        with open("/proc/loadavg") as f:
            out["loadavg"] = [float(x) for x in f.read().split()[:3]]
    except OSError:
        pass
    return out


def summary(rec, args, home, home_alt, state):
    with rec.lock:
        truth = Series(rec.truth)
        t_hand = state["handover"]
        flags_at, flags_seen = flags_timeline(rec)
        px4 = args.autopilot == "px4"

        def command_mode(m):
            return ((m >> 16) & 0xFF) == sa.PX4_MAIN_OFFBOARD if px4 else m == sa.AP_GUIDED

        pre0 = t_hand - args.settle_s
        pre_errs, _ = direction_errors(rec.states, truth, pre0, t_hand, flags_at, YAW_LOCK)
        reported = [angle_deg(r["reported_body_axis"], r["axis"]) for r in truth.rows if r.get("reported_body_axis")]
        out = {
            "autopilot": args.autopilot,
            # The gimbal's reported quaternion read as body angles, against the true camera.
            **spread(reported, "reported_as_body_err_deg"),
            "speedup": args.speedup,
            "target": args.target,
            "target_speed": args.target_speed,
            "target_start_s": args.target_start_s,
            "altitude": args.altitude,
            "range_limit": args.range_limit,
            "bridge_ids": rec.bridge_ids,
            "gimbal_flags_seen": flags_seen,
            "states_total": len(rec.states),
            "cmds_total": len(rec.cmds),
            "pre": {**spread(pre_errs, "yaw_locked_dir_err_deg"), "modes": modes(rec, pre0, t_hand)},
            "clock": clock_figures(rec, rec.clock, t_hand),
        }
        out.update(intervals(rec))
        t = t_hand
        for i, (name, secs, turn_in) in enumerate(args.phases):
            t1 = t + secs
            if name == "loiter":
                out[name] = loiter_figures(rec, truth, t, t1, home)
            elif name == "return":
                out[name] = return_figures(rec, t, t1, command_mode)
            else:
                if turn_in is None:
                    turn_in = args.turn_in_s if i == 0 else 0.0
                out[name] = phase_figures(rec, args, truth, t, t1, turn_in, command_mode)
            t = t1
        return out
