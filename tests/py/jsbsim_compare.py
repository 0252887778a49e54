#!/usr/bin/env python3
"""The "sim against FDM" table of docs/REPRODUCTION.md: the same scenario,
method and keepsight parameters flown in keepsight's own simulator
(`keepsight sim`) and by the JSBSim vehicle (tests/py/jsbsim_vehicle.py)
against `keepsight serve`.

For keepsight's simulator the scenario file gets the airframe's params
file as its `[params]` tables, the identified yaw-rate lag
(tests/py/jsbsim_identify.py) as its truth `uav.yaw_lag_s`, and, for the
turbulent rows, the same steady wind and MIL-F-8785C moderate turbulence
as a `[wind]` table with the autopilot's wind and the ground velocity in
`state`. Both sides report the share of frames with R > R_M and with the
target in the image after the turn-in (the first 30 s), max R and
RMSE(s2) over the whole run (truth ideal-state pixel).

  python3 tests/py/jsbsim_compare.py --keepsight target/debug/keepsight > rows.json

With --lag-sweep it runs keepsight's simulator only, at the Cub's params,
over several truth yaw lags (what a prediction model that carried the
identified lag could at most win back is what the lag costs there).
"""

import argparse
import csv
import json
import math
import os
import subprocess
import sys
import tempfile
import time
import tomllib

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.join(HERE, "..", "..")
WIND_ENU = (4.0, 3.0)  # the turbulent rows' steady wind, m/s towards (5 m/s from 233 deg)
W20_MODERATE = 15.4  # MIL-F-8785C moderate: 30 kt at 20 ft


def toml_value(v):
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, float)):
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, list):
        return "[" + ", ".join(toml_value(x) for x in v) + "]"
    raise TypeError(v)


def to_toml(doc, prefix=""):
    """A minimal TOML writer for scenario files: scalars, arrays, tables,
    arrays of tables."""
    lines, tables = [], []
    for k, v in doc.items():
        if isinstance(v, dict):
            tables.append((k, v))
        elif isinstance(v, list) and v and isinstance(v[0], dict):
            tables.append((k, v))
        else:
            lines.append(f"{k} = {toml_value(v)}")
    for k, v in tables:
        name = f"{prefix}{k}"
        if isinstance(v, dict):
            lines.append(f"\n[{name}]")
            lines.append(to_toml(v, name + "."))
        else:
            for item in v:
                lines.append(f"\n[[{name}]]")
                lines.append(to_toml(item, name + "."))
    return "\n".join(lines)


def sim_row(exe, scenario, params, lag, turbulent, method, seed, settle_s, work):
    with open(os.path.join(ROOT, "config", "scenarios", f"{scenario}.toml"), "rb") as f:
        doc = tomllib.load(f)
    with open(params, "rb") as f:
        doc["params"] = tomllib.load(f)
    doc.setdefault("uav", {})["yaw_lag_s"] = lag
    if turbulent:
        frm = (math.degrees(math.atan2(-WIND_ENU[0], -WIND_ENU[1])) + 360.0) % 360.0
        doc["wind"] = {"speed_mps": math.hypot(*WIND_ENU), "from_deg": frm, "turbulence": "moderate"}
        doc.setdefault("sensors", {}).update(ground_velocity=True, wind_estimate=True)
    path = os.path.join(work, f"{scenario}-{int(turbulent)}.toml")
    with open(path, "w", encoding="utf-8") as f:
        f.write(to_toml(doc) + "\n")
    out = os.path.join(work, f"sim-{scenario}-{int(turbulent)}-{method}-{seed}")
    t0 = time.monotonic()
    res = subprocess.run([exe, "sim", "--scenario", path, "--method", method, "--seed", str(seed), "--json",
                          "--no-figures", "--out", out], capture_output=True, text=True, check=True)
    wall = time.monotonic() - t0
    s = json.loads(res.stdout)
    r_m = s["range_limit_m"]
    with open(os.path.join(out, "timeseries.csv"), encoding="utf-8") as f:
        rows = [r for r in csv.DictReader(f) if float(r["t"]) >= settle_s]
    return {"max_range_m": s["max_range_m"], "rmse_s2_px": s["rmse_s2_px"],
            "share_outside_after": sum(float(r["range_m"]) > r_m for r in rows) / max(1, len(rows)),
            "share_in_image_after": sum(r["in_image"] == "1" for r in rows) / max(1, len(rows)),
            "wall_s": wall}


def free_port():
    import socket
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def fdm_row(exe, scenario, params, turbulent, method, seed, settle_s, work):
    port = free_port()
    prefix = f"cmp{os.getpid()}"
    station = os.path.join(work, f"station-{port}.toml")
    with open(station, "w", encoding="utf-8") as f:
        f.write(f'name = "ground"\nprefix = "{prefix}"\nmethod = "{method}"\nparams_file = {json.dumps(params)}\n'
                f'[zenoh]\nlisten = ["tcp/127.0.0.1:{port}"]\nuse_env = false\n')
    serve = subprocess.Popen([exe, "serve", "--no-record", "--headless", "--config", station],
                             stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        cmd = [sys.executable, os.path.join(HERE, "jsbsim_vehicle.py"), "--endpoint", f"tcp/127.0.0.1:{port}",
               "--prefix", prefix, "--id", "cub1", "--scenario",
               os.path.join(ROOT, "config", "scenarios", f"{scenario}.toml"), "--params", params,
               "--seed", str(seed), "--settle-s", str(settle_s)]
        if turbulent:
            cmd += ["--wind", *map(str, WIND_ENU), "--turbulence-w20", str(W20_MODERATE), "--air-data"]
        res = subprocess.run(cmd, capture_output=True, text=True, check=True, timeout=900)
        return json.loads(res.stdout.strip().splitlines()[-1])
    finally:
        serve.terminate()
        serve.wait(timeout=10)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--keepsight", default="keepsight", help="the keepsight binary")
    ap.add_argument("--params", default=os.path.join(ROOT, "config", "jsbsim-j3cub.toml"))
    ap.add_argument("--yaw-lag-s", type=float, default=0.66,
                    help="the truth yaw lag of keepsight's simulator (jsbsim_identify.py's pooled first-order fit)")
    ap.add_argument("--scenarios", nargs="+", default=["paper-4.1", "paper-4.3"])
    ap.add_argument("--methods", nargs="+", default=["proposed", "proposed+est"])
    ap.add_argument("--seeds", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--settle-s", type=float, default=30.0)
    ap.add_argument("--lag-sweep", type=float, nargs="*", default=None,
                    help="keepsight's simulator only, at these truth yaw lags, s")
    a = ap.parse_args()
    params = os.path.abspath(a.params)
    rows = []
    if a.lag_sweep is not None:
        with tempfile.TemporaryDirectory() as work:
            for scenario in a.scenarios:
                for turbulent in (False, True):
                    for method in a.methods:
                        for lag in a.lag_sweep:
                            for seed in a.seeds:
                                sim = sim_row(a.keepsight, scenario, params, lag, turbulent, method, seed,
                                              a.settle_s, work)
                                row = {"scenario": scenario, "air": "wind+moderate" if turbulent else "calm",
                                       "method": method, "yaw_lag_s": lag, "seed": seed, "sim": sim}
                                print(json.dumps(row), file=sys.stderr)
                                rows.append(row)
        print(json.dumps(rows))
        return 0
    with tempfile.TemporaryDirectory() as work:
        for scenario in a.scenarios:
            for turbulent in (False, True):
                for method in a.methods:
                    for seed in a.seeds:
                        sim = sim_row(a.keepsight, scenario, params, a.yaw_lag_s, turbulent, method, seed,
                                      a.settle_s, work)
                        fdm = fdm_row(a.keepsight, scenario, params, turbulent, method, seed, a.settle_s, work)
                        row = {"scenario": scenario, "air": "wind+moderate" if turbulent else "calm",
                               "method": method, "seed": seed, "sim": sim,
                               "jsbsim": {k: fdm[k] for k in ("max_range_m", "rmse_s2_px", "share_outside_after",
                                                              "share_in_image_after", "wall_s", "sim_s",
                                                              "failsafe_s", "limit_violations",
                                                              "max_altitude_error_m", "max_bank_rad")}}
                        print(json.dumps(row), file=sys.stderr)
                        rows.append(row)
    print(json.dumps(rows))
    return 0


if __name__ == "__main__":
    sys.exit(main())
