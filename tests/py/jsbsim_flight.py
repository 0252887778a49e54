"""A JSBSim fixed-wing aircraft with a small inner-loop autopilot of its own,
shared by the JSBSim vehicle (`jsbsim_vehicle.py`, keepsight's Zenoh
contract) and the pymavlink autopilot (`fake_autopilot.py --fdm jsbsim`,
behind `keepsight onboard`), so the inner loop is written once.

The flight-dynamics model is JSBSim (PyPI `jsbsim`, tests/requirements.txt)
flying one of its shipped airframes (the J3Cub by default: the slowest
fixed-wing in the wheel) in JSBSim's own atmosphere, steady wind and
MIL-F-8785C (Dryden) turbulence. Nothing of keepsight's model is used.

Frames: JSBSim is NED (psi from north, clockwise); this module speaks
keepsight's ENU world of docs/MODEL.md: x east, y north, yaw from east
counter-clockwise, a positive yaw rate turns left, roll positive right wing
down, pitch positive nose up. So yaw = pi/2 - psi and yaw_rate = -psi_dot.

The inner loop (at every JSBSim step: 160 Hz in the vehicle, 100 Hz behind
the MAVLink autopilot):
  - lateral: the commanded ENU yaw rate u becomes the coordinated-turn bank
    phi_c = atan(-V u / g) (or a roll setpoint is given directly, as a
    MAVLink attitude setpoint does), plus a proportional-integral correction
    on the yaw-rate error; aileron = PD on the bank error and the roll rate;
    rudder: a yaw damper plus a sideslip loop (turn coordination);
  - longitudinal: pitch attitude holds the altitude (PI on the height error,
    damped by the climb rate, with the turn's extra lift fed forward), the
    elevator tracks the pitch attitude (PD on pitch and pitch rate); the
    throttle holds the airspeed (PI).
"""

import math
import os

import jsbsim

G = 9.80665
FT = 0.3048
KT = 0.514444


def _clamp(x, lo, hi):
    return lo if x < lo else hi if x > hi else x


def _wrap(a):
    return (a + math.pi) % (2 * math.pi) - math.pi


def _quiet_fdm(root):
    """An FGFDMExec whose start-up banner goes to stderr, not stdout (the
    callers print one JSON summary on stdout)."""
    saved = os.dup(1)
    try:
        os.dup2(2, 1)
        fdm = jsbsim.FGFDMExec(root)
        fdm.set_debug_level(0)
        return fdm, saved
    except BaseException:
        os.dup2(saved, 1)
        os.close(saved)
        raise


class Aircraft:
    """One JSBSim airframe flying keepsight's commands.

    `airspeed` (m/s, true) and `altitude` (m above the flat ground) are the
    autopilot's holds; `x`, `y`, `yaw` the ENU start. `wind` is the steady
    air-mass velocity (ENU m/s, towards); `turbulence_w20` the MIL-F-8785C
    wind speed at 20 ft (m/s, 15.4 for moderate) of JSBSim's Milspec Dryden
    model (turb-type 3), `turbulence_seed` its random seed.
    """

    def __init__(self, airspeed, altitude, x=0.0, y=0.0, yaw=0.0, wind=(0.0, 0.0),
                 turbulence_w20=0.0, turbulence_seed=1, model="J3Cub", bank_max=0.85, dt=1.0 / 120.0):
        self.fdm, saved = _quiet_fdm(None)
        try:
            if not self.fdm.load_model(model):
                raise RuntimeError(f"JSBSim cannot load the aircraft {model!r}")
            f = self.fdm
            f.set_dt(dt)
            f["ic/h-agl-ft"] = altitude / FT
            f["ic/vt-fps"] = airspeed / FT
            f["ic/psi-true-deg"] = math.degrees(math.pi / 2 - yaw) % 360.0
            f["ic/lat-geod-deg"] = 47.0
            f["ic/long-gc-deg"] = 8.0
            f["atmosphere/wind-north-fps"] = wind[1] / FT
            f["atmosphere/wind-east-fps"] = wind[0] / FT
            if not f.run_ic():
                raise RuntimeError("JSBSim refused the initial conditions")
            f["propulsion/set-running"] = -1
            f["simulation/do_simple_trim"] = 1  # steady level flight
        finally:
            os.dup2(saved, 1)
            os.close(saved)
        self.dt = f.get_delta_t()
        self.v_ref, self.h_ref = airspeed, altitude
        self.bank_max = bank_max
        self.x, self.y = x, y
        self.t = 0.0
        self.throttle_trim = f["fcs/throttle-cmd-norm"]
        self.theta_trim = f["attitude/theta-rad"]
        self.elevator_trim = f["fcs/elevator-cmd-norm"]
        self.i_h = self.i_v = self.i_r = 0.0
        self.turbulence_w20 = turbulence_w20
        if turbulence_w20 > 0.0:
            f["simulation/randomseed"] = turbulence_seed
            f["atmosphere/turb-type"] = 3  # MIL-F-8785C Dryden (Milspec)
            f["atmosphere/turbulence/milspec/windspeed_at_20ft_AGL-fps"] = turbulence_w20 / FT
            f["atmosphere/turbulence/milspec/severity"] = 3  # moderate (only used above 2000 ft)
        else:
            f["atmosphere/turb-type"] = 0

    # --- state in keepsight's frames -------------------------------------
    def __getitem__(self, prop):
        """Any JSBSim property, in JSBSim's units."""
        return self.fdm[prop]

    @property
    def roll(self):
        return self.fdm["attitude/phi-rad"]

    @property
    def pitch(self):
        return self.fdm["attitude/theta-rad"]

    @property
    def yaw(self):
        return _wrap(math.pi / 2 - self.fdm["attitude/psi-rad"])

    @property
    def yaw_rate(self):
        """ENU heading rate (positive left), rad/s."""
        return -self.fdm["velocities/psidot-rad_sec"]

    @property
    def airspeed(self):
        return self.fdm["velocities/vtrue-fps"] * FT

    @property
    def altitude(self):
        return self.fdm["position/h-agl-ft"] * FT

    @property
    def ground_velocity(self):
        return self.fdm["velocities/v-east-fps"] * FT, self.fdm["velocities/v-north-fps"] * FT

    @property
    def wind(self):
        """The air mass's total ENU velocity (steady wind plus gusts), m/s."""
        return self.fdm["atmosphere/total-wind-east-fps"] * FT, self.fdm["atmosphere/total-wind-north-fps"] * FT

    # --- the inner loop ------------------------------------------------------
    def step(self, duration, yaw_rate=None, roll=None):
        """Fly `duration` seconds (whole JSBSim steps) tracking either the
        commanded ENU yaw rate or a roll setpoint; returns the steps run."""
        n = max(1, int(round(duration / self.dt)))
        for _ in range(n):
            self._control(yaw_rate, roll)
            self.fdm.run()
            gx, gy = self.ground_velocity
            self.x += gx * self.dt
            self.y += gy * self.dt
            self.t += self.dt
        return n

    def _control(self, yaw_rate, roll_sp):
        f, dt = self.fdm, self.dt
        v = max(self.airspeed, 5.0)
        phi, p, q, r = self.roll, f["velocities/p-rad_sec"], f["velocities/q-rad_sec"], f["velocities/r-rad_sec"]
        theta = self.pitch
        # Lateral: the bank of a coordinated turn at the commanded rate, and a
        # PI correction on the measured heading rate.
        if roll_sp is None:
            u = 0.0 if yaw_rate is None else yaw_rate
            err = u - self.yaw_rate
            if abs(err) < 0.05:  # integrate near the rate only: no wind-up in the roll-in
                self.i_r = _clamp(self.i_r + err * dt, -0.3, 0.3)
            phi_c = math.atan(-v * u / G) - 0.5 * err - 0.5 * self.i_r
        else:
            self.i_r = 0.0
            phi_c = roll_sp
        phi_c = _clamp(phi_c, -self.bank_max, self.bank_max)
        f["fcs/aileron-cmd-norm"] = _clamp(2.5 * (phi_c - phi) - 0.35 * p, -1.0, 1.0)
        # Rudder: +rudder yaws left and raises beta: damp r about the turn's
        # rate and drive the sideslip to zero.
        r_turn = G * math.sin(phi) * math.cos(theta) / v
        f["fcs/rudder-cmd-norm"] = _clamp(1.5 * (r - r_turn) - 2.0 * f["aero/beta-rad"], -1.0, 1.0)
        # Longitudinal: pitch for height, elevator for pitch (+elevator is
        # nose down), throttle for airspeed.
        e_h = self.h_ref - self.altitude
        hdot = f["velocities/h-dot-fps"] * FT
        self.i_h = _clamp(self.i_h + e_h * dt, -30.0, 30.0)
        lift = (1.0 / max(math.cos(phi), 0.5) - 1.0) * 0.6  # more alpha in the turn
        theta_c = _clamp(self.theta_trim + lift + 0.06 * e_h + 0.01 * self.i_h - 0.06 * hdot, -0.25, 0.3)
        f["fcs/elevator-cmd-norm"] = _clamp(self.elevator_trim - 5.0 * (theta_c - theta) + 0.8 * q, -1.0, 1.0)
        e_v = self.v_ref - self.airspeed
        self.i_v = _clamp(self.i_v + e_v * dt, -20.0, 20.0)
        f["fcs/throttle-cmd-norm"] = _clamp(self.throttle_trim + 0.15 * e_v + 0.03 * self.i_v, 0.0, 1.0)


class Gimbal:
    """A rate- and angle-limited pan-tilt (Eq. 2): integrates the commanded
    rates, each clipped to its rate limit, tilt within its stops."""

    def __init__(self, pan, tilt, rate_max=1.5, tilt_range=(-1.55, 0.17)):
        self.pan, self.tilt = pan, tilt
        self.rate_max, self.tilt_range = rate_max, tilt_range

    def step(self, dt, pan_rate, tilt_rate):
        m = self.rate_max
        self.pan += _clamp(pan_rate, -m, m) * dt
        self.tilt = _clamp(self.tilt + _clamp(tilt_rate, -m, m) * dt, *self.tilt_range)


class Target:
    """A scenario's ground target (`[target]` of config/scenarios/*.toml):
    segments of linearly changing speed at a constant turn rate, integrated
    at the midpoint heading as keepsight's simulator does."""

    def __init__(self, spec):
        self.x, self.y = spec.get("position_m", [0.0, 0.0])
        self.heading = spec.get("heading_rad", 0.0)
        self.segments = spec.get("segments", [])
        self.t = 0.0

    def motion_at(self, t):
        t0 = 0.0
        for s in self.segments:
            if t < t0 + s["duration_s"]:
                frac = _clamp((t - t0) / s["duration_s"], 0.0, 1.0)
                end = s.get("speed_end_mps", s["speed_mps"])
                return s["speed_mps"] + frac * (end - s["speed_mps"]), s.get("turn_rate_radps", 0.0)
            t0 += s["duration_s"]
        if self.segments:
            s = self.segments[-1]
            return s.get("speed_end_mps", s["speed_mps"]), s.get("turn_rate_radps", 0.0)
        return 0.0, 0.0

    def step(self, h):
        v, w = self.motion_at(self.t + 0.5 * h)
        mid = self.heading + 0.5 * w * h
        self.x += v * math.cos(mid) * h
        self.y += v * math.sin(mid) * h
        self.heading = _wrap(self.heading + w * h)
        self.t += h
