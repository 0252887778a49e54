"""The truth's geometry for tests/py/fake_autopilot.py: rotations, the
pinhole projection of docs/MODEL.md's chain, and Z-Y-X quaternions."""

import math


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
    """The target's pixel (u, v) from the image centre, or None. The camera
    hangs on pan, then (ArduPilot's servo mount) a roll joint, then tilt."""
    r = R_GC
    for m in (ry(-uav["tilt"]), rx(uav.get("cam_roll", 0.0)), rz(uav["pan"]), rx(uav["roll"]), ry(-uav["pitch"]),
              rz(uav["yaw"])):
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
