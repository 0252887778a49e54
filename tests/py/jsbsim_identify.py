#!/usr/bin/env python3
"""Identify the JSBSim aircraft's yaw-rate response to a commanded yaw rate.

It flies the same aircraft and inner loop as the JSBSim vehicle
(tests/py/jsbsim_flight.py) in calm air, steps the commanded ENU yaw rate
(from level flight, and reversals between turns, as the controller's
orbit and its corrections ask), records the heading rate at JSBSim's step,
and fits each step's response with numpy least squares:

  - first order plus delay (FOPDT):
        r(t) = r0 + K (u1 - u0) (1 - exp(-(t - d) / tau)),  t >= d
  - first order without delay (the form of keepsight's simulator's
    `uav.yaw_lag_s`): the same with d = 0;
  - second order plus delay (natural frequency wn, damping zeta).

Each fit is a grid over the time parameters with the gain K solved in
closed form (linear least squares) at each grid point; the pooled fit
shares one (tau, d) over every step. It prints one JSON object: per step
and pooled parameters and RMS residuals (rad/s).

  python3 tests/py/jsbsim_identify.py [--airspeed 25.7 --altitude 80 --model J3Cub]
"""

import argparse
import json
import math
import os
import sys

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from jsbsim_flight import Aircraft  # noqa: E402

# (from, to) commanded yaw rates, rad/s: roll-ins both ways, and reversals.
STEPS = [(0.0, -0.1), (0.0, -0.2), (0.0, -0.3), (0.0, 0.2), (-0.2, 0.2), (0.2, -0.2), (-0.3, -0.1)]
HOLD_S, RECORD_S = 12.0, 8.0


def record(a, u0, u1):
    """Settle at u0, step to u1; time since the step and the heading rate."""
    ac = Aircraft(a.airspeed, a.altitude, 0.0, 0.0, math.pi / 2, model=a.model, dt=1.0 / 160.0)
    ac.step(HOLD_S, yaw_rate=u0)
    r0 = ac.yaw_rate
    ts, rs, banks = [], [], []
    n = int(round(RECORD_S / ac.dt))
    for k in range(n):
        ac.step(ac.dt, yaw_rate=u1)
        ts.append((k + 1) * ac.dt)
        rs.append(ac.yaw_rate)
        banks.append(ac.roll)
    return np.array(ts), np.array(rs), r0, np.array(banks), ac


def shape_fo(t, tau, d):
    s = np.clip(t - d, 0.0, None)
    return 1.0 - np.exp(-s / tau)


def shape_so(t, wn, zeta, d):
    s = np.clip(t - d, 0.0, None)
    if zeta < 1.0:
        wd = wn * math.sqrt(1 - zeta * zeta)
        return 1.0 - np.exp(-zeta * wn * s) * (np.cos(wd * s) + zeta / math.sqrt(1 - zeta * zeta) * np.sin(wd * s))
    if zeta == 1.0:
        return 1.0 - np.exp(-wn * s) * (1 + wn * s)
    r1 = -wn * (zeta - math.sqrt(zeta * zeta - 1))
    r2 = -wn * (zeta + math.sqrt(zeta * zeta - 1))
    return 1.0 + (r2 * np.exp(r1 * s) - r1 * np.exp(r2 * s)) / (r1 - r2)


def fit_gain(shapes, ys):
    """K minimising sum |y - K shape|^2 over all the steps, and the RMS residual."""
    num = sum(float(np.dot(s, y)) for s, y in zip(shapes, ys))
    den = sum(float(np.dot(s, s)) for s in shapes)
    k = num / den if den > 0 else 0.0
    sq = sum(float(np.sum((y - k * s) ** 2)) for s, y in zip(shapes, ys))
    n = sum(len(y) for y in ys)
    return k, math.sqrt(sq / n)


def fit(runs, form):
    """Grid search over the time parameters; per-step data already
    normalised by the commanded change, so the gain is dimensionless."""
    best = None
    ys = [y for _, y in runs]
    ts = [t for t, _ in runs]
    if form == "fo":
        grid = [(tau, d) for tau in np.arange(0.05, 3.0, 0.01) for d in np.arange(0.0, 1.0, 0.01)]
        shapef = shape_fo
    elif form == "fo0":
        grid = [(tau, 0.0) for tau in np.arange(0.05, 4.0, 0.005)]
        shapef = shape_fo
    else:
        grid = [(wn, z, d) for wn in np.arange(0.5, 8.0, 0.1) for z in np.arange(0.3, 2.0, 0.1)
                for d in np.arange(0.0, 0.6, 0.04)]
        shapef = shape_so
    for g in grid:
        k, rms = fit_gain([shapef(t, *g) for t in ts], ys)
        if best is None or rms < best[0]:
            best = (rms, k, g)
    rms, k, g = best
    names = {"fo": ("tau_s", "delay_s"), "fo0": ("tau_s", "_"), "so": ("wn_radps", "zeta", "delay_s")}[form]
    out = {n: round(float(v), 4) for n, v in zip(names, g) if n != "_"}
    out.update(gain=round(k, 4), rms_normalised=round(rms, 4))
    return out


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--airspeed", type=float, default=25.7)
    ap.add_argument("--altitude", type=float, default=80.0)
    ap.add_argument("--model", default="J3Cub")
    a = ap.parse_args()
    per_step, pooled = [], []
    for u0, u1 in STEPS:
        t, r, r0, banks, ac = record(a, u0, u1)
        du = u1 - u0
        y = (r - r0) / du  # the normalised response: 0 -> gain
        pooled.append((t, y))
        # Time to reach 63 % and 90 % of the change, straight from the data.
        reach = {q: next((float(tt) for tt, yy in zip(t, y) if yy >= q), None) for q in (0.63, 0.9)}
        e = {"from": u0, "to": u1, "t63_s": reach[0.63], "t90_s": reach[0.9],
             "overshoot": round(float(max(0.0, y.max() - 1.0)), 4),
             "final_rate": round(float(r[-1]), 4), "final_bank_rad": round(float(banks[-1]), 4),
             "altitude_drop_m": round(a.altitude - float(ac.altitude), 2)}
        e["fopdt"] = fit([(t, y)], "fo")
        per_step.append(e)
        print(json.dumps(e), file=sys.stderr)
    out = {"model": a.model, "airspeed_mps": a.airspeed, "altitude_m": a.altitude,
           "steps": per_step,
           "pooled": {"fopdt": fit(pooled, "fo"), "first_order": fit(pooled, "fo0"), "second_order": fit(pooled, "so")}}
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
