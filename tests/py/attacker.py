#!/usr/bin/env python3
"""An attacker on the same network as a keepsight station, in peer mode, as
docs/SECURITY.md says anyone who reaches a peer-mode station can be: it
speaks only the documented wire contract (docs/PROTOCOL.md) through the
eclipse-zenoh Python package, and nothing from keepsight.

One subcommand per attack (tests/it/attacks.rs drives them); each prints one
JSON line with what it did, so the test can say what was tried.

- `forge-state`: overhear a live vehicle's `state` and, every `--period`
  seconds, republish the next one it sends at once, a moment later in its
  own time, saying the vehicle follows station `--station` at term
  `--term`: each forgery lands just after a genuine state, where a station
  that takes the vehicle's word reads it as the newest.
- `state-flood`: one valid `state` on each of `--ids` fresh ids, as fast as
  Zenoh takes them (with `--frames`, a `pixels` frame on each too).
- `garbage-pixels`: `--rate` undecodable `pixels` a second on one vehicle's
  key for `--seconds`.
- `patch`: a `config` get with a JSON patch, printing every reply.
- `rogue-config`: a `config` queryable for one vehicle that answers every
  query with an error reply whose text is `--error` (newlines included).
"""

import argparse
import json
import sys
import threading
import time

import zenoh

ENC = zenoh.Encoding.APPLICATION_JSON


def open_peer(endpoint, listen):
    """A peer that connects to `endpoint`, listens on `listen` (if given:
    so that a vehicle on the same network can reach it too), scouts
    nothing."""
    conf = zenoh.Config()
    conf.insert_json5("mode", '"peer"')
    conf.insert_json5("connect/endpoints", json.dumps([endpoint]))
    conf.insert_json5("listen/endpoints", json.dumps([listen] if listen else []))
    conf.insert_json5("scouting/multicast/enabled", "false")
    conf.insert_json5("scouting/gossip/enabled", "false")
    return zenoh.open(conf)


def state(t):
    """A valid `state` (wings level, gimbal near the ideal state)."""
    return {
        "schema": 1, "t": t, "roll": 0.0, "pitch": 0.0, "yaw": 1.0,
        "pan": -1.5707963, "tilt": -0.62, "airspeed": 16.0, "altitude": 50.0,
        "x": 0.0, "y": 0.0,
    }


def pixels(t, seq):
    return {
        "schema": 1, "t": t, "seq": seq, "detected": True, "u": 40.0, "v": -20.0,
        "f": 700.0, "width": 1280, "height": 720,
    }


def forge_state(s, a):
    newest = {}
    lock = threading.Lock()
    fresh = threading.Event()

    def on_state(sample):
        try:
            msg = json.loads(bytes(sample.payload.to_bytes()))
        except ValueError:
            return
        # Our own forgeries come back too: keep the vehicle's own.
        if msg.get("cmd_station") == a.station:
            return
        with lock:
            if msg.get("t", 0) > newest.get("t", -1):
                newest.clear()
                newest.update(msg)
                fresh.set()

    sub = s.declare_subscriber(f"{a.prefix}/uav/{a.id}/state", on_state)
    sent = 0
    end = time.monotonic() + a.seconds
    while time.monotonic() < end and sent < a.count:
        time.sleep(a.period)
        # The vehicle's next state, answered as soon as it is overheard.
        fresh.clear()
        if not fresh.wait(timeout=1.0):
            continue
        with lock:
            forged = dict(newest)
        # Just after the vehicle's newest state, so that it is in order.
        forged["t"] = forged["t"] + 0.001
        forged["cmd_station"] = a.station
        forged["cmd_term"] = a.term
        s.put(f"{a.prefix}/uav/{a.id}/state", json.dumps(forged), encoding=ENC)
        sent += 1
    sub.undeclare()
    return {"attack": "forge-state", "sent": sent}


def state_flood(s, a):
    start = time.monotonic()
    for i in range(a.ids):
        key = f"{a.prefix}/uav/{a.tag}{i}"
        s.put(f"{key}/state", json.dumps(state(1.0)), encoding=ENC)
        if a.frames:
            s.put(f"{key}/pixels", json.dumps(pixels(1.0, 1)), encoding=ENC)
    return {"attack": "state-flood", "ids": a.ids, "frames": a.frames,
            "seconds": time.monotonic() - start}


def garbage_pixels(s, a):
    key = f"{a.prefix}/uav/{a.id}/pixels"
    sent = 0
    start = time.monotonic()
    period = 1.0 / a.rate
    while time.monotonic() - start < a.seconds:
        s.put(key, b"{\"schema\": 1, \"t\": garbage}", encoding=ENC)
        sent += 1
        # Paced, not bursty: each garbage frame lands between real ones.
        due = start + sent * period
        pause = due - time.monotonic()
        if pause > 0:
            time.sleep(pause)
    return {"attack": "garbage-pixels", "sent": sent}


def patch(s, a):
    out = []
    for reply in s.get(f"{a.prefix}/uav/{a.id}/config", payload=a.json, timeout=3.0):
        if reply.ok is not None:
            out.append({"ok": json.loads(bytes(reply.ok.payload.to_bytes()))})
        else:
            out.append({"err": bytes(reply.err.payload.to_bytes()).decode("utf-8", "replace")})
    return {"attack": "patch", "replies": out}


def rogue_config(s, a):
    asked = [0]

    def on_query(query):
        asked[0] += 1
        query.reply_err(a.error)

    q = s.declare_queryable(f"{a.prefix}/uav/{a.id}/config", on_query)
    print(json.dumps({"ready": True}), flush=True)
    time.sleep(a.seconds)
    q.undeclare()
    return {"attack": "rogue-config", "asked": asked[0]}


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--endpoint", required=True)
    p.add_argument("--prefix", required=True)
    p.add_argument("--listen", default=None)
    p.add_argument("--settle", type=float, default=0.5)
    sub = p.add_subparsers(dest="cmd", required=True)
    f = sub.add_parser("forge-state")
    f.add_argument("--id", required=True)
    f.add_argument("--station", default="evil")
    f.add_argument("--term", type=int, default=2**64 - 1)
    f.add_argument("--period", type=float, default=0.35)
    f.add_argument("--count", type=int, default=34)
    f.add_argument("--seconds", type=float, default=12.0)
    fl = sub.add_parser("state-flood")
    fl.add_argument("--ids", type=int, default=4000)
    fl.add_argument("--tag", default="ghost")
    fl.add_argument("--frames", action="store_true")
    g = sub.add_parser("garbage-pixels")
    g.add_argument("--id", required=True)
    g.add_argument("--rate", type=float, default=200.0)
    g.add_argument("--seconds", type=float, default=10.0)
    pa = sub.add_parser("patch")
    pa.add_argument("--id", required=True)
    pa.add_argument("--json", required=True)
    r = sub.add_parser("rogue-config")
    r.add_argument("--id", required=True)
    r.add_argument("--error", required=True)
    r.add_argument("--seconds", type=float, default=10.0)
    a = p.parse_args()
    s = open_peer(a.endpoint, a.listen)
    # Let the peer links come up before the first put.
    time.sleep(a.settle)
    run = {
        "forge-state": forge_state,
        "state-flood": state_flood,
        "garbage-pixels": garbage_pixels,
        "patch": patch,
        "rogue-config": rogue_config,
    }[a.cmd]
    out = run(s, a)
    s.close()
    print(json.dumps(out), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
