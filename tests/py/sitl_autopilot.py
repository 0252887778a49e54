"""The autopilot side of the SITL camera stand-in (tests/py/sitl_camera.py):
talking to a real ArduPlane or PX4 SITL with pymavlink, nothing from
keepsight.

- `ApClock`: the autopilot's boot clock (seconds), estimated from the
  messages that carry it, so that frames, truth and the target's motion run
  on simulated time whatever the SITL's speed-up;
- `ArduPlane` and `Px4`: the ground operator's link (ArduPlane's SERIAL0
  over TCP; PX4's GCS link over UDP and the SIH display link for the truth),
  the pre-flight (EKF and GPS, arming through the start-up refusals,
  takeoff, a loiter at the tracking altitude beside the target, the mount
  pointed at it with an ROI) and the true pose and gimbal pointing;
- `Tap`: a UDP relay between the autopilot's companion link and
  `keepsight onboard` that forwards every datagram unchanged and decodes a
  copy with pymavlink, so the tests see what the bridge really sent
  (SET_ATTITUDE_TARGET masks, gimbal rates, COMMAND_INT/LONG) and what the
  autopilot answered (COMMAND_ACK, HEARTBEAT modes, GIMBAL_MANAGER_STATUS).

Frames: NED world, FRD body (MAVLink's). The ArduPlane servo mount's
mechanism is stated here once: the pan (yaw) servo on the airframe, the
roll servo on it, the tilt (pitch) servo carrying the camera, so the
camera's attitude in the body is Rz(yaw) Rx(roll) Ry(pitch); each servo's
angle is its PWM mapped linearly from SERVOn_MIN..MAX onto the MNT1_*_MIN..MAX
range (ArduPilot's SRV_Channels::move_servo, reversed if SERVOn_REVERSED).
PX4's virtual gimbal has no mechanism: its reported attitude is taken as
the camera's attitude in the body (ZYX Euler angles of its quaternion).
"""

import math
import os
import select
import socket
import threading
import time

os.environ["MAVLINK20"] = "1"
from pymavlink import mavutil  # noqa: E402

MAV = mavutil.mavlink
NAN = float("nan")
EARTH_R = 6378137.0

# ArduPlane modes (custom_mode) and PX4 main modes (custom_mode >> 16 & 0xff).
AP_TAKEOFF, AP_GUIDED, AP_LOITER = 13, 15, 12
PX4_MAIN_AUTO, PX4_MAIN_OFFBOARD = 4, 6
PX4_SUB_LOITER = 3
# Common MAVLink commands the ardupilotmega dialect of pymavlink lacks.
MAV_CMD_DO_ORBIT = 34


def rx(a):
    c, s = math.cos(a), math.sin(a)
    return [[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]]


def ry(a):
    c, s = math.cos(a), math.sin(a)
    return [[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]]


def rz(a):
    c, s = math.cos(a), math.sin(a)
    return [[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]


def mul(a, b):
    return [[sum(a[i][k] * b[k][j] for k in range(3)) for j in range(3)] for i in range(3)]


def euler_zyx(roll, pitch, yaw):
    """R = Rz(yaw) Ry(pitch) Rx(roll): body (FRD) to world (NED)."""
    return mul(mul(rz(yaw), ry(pitch)), rx(roll))


def quat_matrix(q):
    """The rotation of the unit quaternion q = (w, x, y, z) (Hamilton)."""
    w, x, y, z = q
    n = math.sqrt(w * w + x * x + y * y + z * z) or 1.0
    w, x, y, z = w / n, x / n, y / n, z / n
    return [
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ]


def matrix_euler(r):
    """ZYX Euler angles (roll, pitch, yaw) of a rotation matrix."""
    pitch = -math.asin(max(-1.0, min(1.0, r[2][0])))
    return math.atan2(r[2][1], r[2][2]), pitch, math.atan2(r[1][0], r[0][0])


# The slowest a simulator is waited for, of real time x speed-up (PX4's SIH
# ran at 0.37 of real time over 10 s with other builds on the two cores).
SLOWEST = 0.25


class ApClock:
    """The autopilot's boot time in seconds, from (boot time, arrival) pairs.
    A lockstep simulator runs slower than `speedup` times the wall clock
    when the machine is loaded (PX4's SIH at 0.4-1.0 of real time), so one
    offset drifts: the rate is the chord of the last 3 s of pairs (their
    least-delayed ends), and the least-delayed of the last 10 pairs (0.2 s
    at 50 Hz) sets where the line passes."""

    def __init__(self, speedup):
        self.speedup = speedup
        self.samples = []  # (boot, wall) of the last 3 s
        self.rate = float(speedup)
        self.offset = None
        self.pairs = []  # (wall, boot) about once a wall second, for the figures

    def feed(self, boot_s, wall):
        if self.samples and boot_s + 1.0 < self.samples[-1][0]:
            self.samples = []  # a reboot
            self.pairs = []
        self.samples.append((boot_s, wall))
        while wall - self.samples[0][1] > 3.0:
            self.samples.pop(0)
        first, last = self.samples[: len(self.samples) // 2], self.samples[len(self.samples) // 2:]
        if wall - self.samples[0][1] >= 1.0 and first and last:
            # Least-delayed end of each half at the current rate, the chord between them.
            a = max(first, key=lambda p: p[0] - self.rate * p[1])
            b = max(last, key=lambda p: p[0] - self.rate * p[1])
            if b[1] - a[1] > 0.5:
                self.rate = min(20.0 * self.speedup, max(0.05 * self.speedup, (b[0] - a[0]) / (b[1] - a[1])))
        self.offset = max(b - self.rate * w for b, w in self.samples[-10:])
        if not self.pairs or wall - self.pairs[-1][0] >= 1.0:
            self.pairs.append((wall, boot_s))

    def now(self, wall=None):
        if self.offset is None:
            return None
        return self.rate * (time.time() if wall is None else wall) + self.offset


class Truth:
    """One sample of the simulator's truth: position (lat, lon, alt MSL),
    attitude (NED/FRD), the camera's attitude in the body, airspeed; and,
    to compare, the gimbal's reported quaternion as a matrix and its flags."""

    __slots__ = ("t", "lat", "lon", "alt", "roll", "pitch", "yaw", "r_body_cam", "r_reported", "flags", "airspeed", "wall",
                 "ekf", "servo_t", "joints", "reported_t")

    def __init__(self, **kw):
        for k in self.__slots__:
            setattr(self, k, kw.get(k))


class Link:
    """A pymavlink connection and the latest message of each type."""

    def __init__(self, url, sysid, log, source_system=245, source_component=190):
        self.conn = mavutil.mavlink_connection(url, source_system=source_system, source_component=source_component)
        self.target = (sysid, 1)
        self.last = {}
        self.log = log
        self.texts = []
        self.acks = []

    def poll(self, handler=None, timeout=0.0):
        """Read what has arrived (waiting at most `timeout` for the first)."""
        msg = self.conn.recv_match(blocking=timeout > 0, timeout=timeout or None)
        n = 0
        while msg is not None and n < 500:
            n += 1
            kind = msg.get_type()
            if kind != "BAD_DATA" and msg.get_srcSystem() == self.target[0]:
                self.last[kind] = msg
                if kind == "STATUSTEXT":
                    self.texts.append(msg.text)
                    self.log("statustext", text=msg.text)
                elif kind == "COMMAND_ACK":
                    self.acks.append((msg.command, msg.result))
                if handler is not None:
                    handler(msg, time.time())
            msg = self.conn.recv_match(blocking=False)
        return n

    def command_long(self, command, *params):
        p = list(params) + [0.0] * (7 - len(params))
        self.conn.mav.command_long_send(*self.target, command, 0, *p)

    def command_int(self, frame, command, p1, p2, p3, p4, lat, lon, alt):
        self.conn.mav.command_int_send(
            *self.target, frame, command, 0, 0, p1, p2, p3, p4, int(round(lat * 1e7)), int(round(lon * 1e7)), alt
        )

    def interval(self, msg_id, hz):
        self.command_long(MAV.MAV_CMD_SET_MESSAGE_INTERVAL, msg_id, 1e6 / hz)

    def ack(self, command, wait, poll):
        """The next COMMAND_ACK for `command` within `wait` (autopilot-paced)."""
        self.acks = []
        end = time.time() + wait
        while time.time() < end:
            poll(0.05)
            for c, r in self.acks:
                if c == command:
                    return r
        return None


def aim(conn, port):
    """Make a pymavlink `udpin` connection send to 127.0.0.1:port before it
    has heard from it (pymavlink answers the clients it heard)."""
    addr = ("127.0.0.1", port)
    conn.clients.add(addr)
    conn.clients_last_alive[addr] = time.time() + 1e9


def enu_of(lat, lon, home):
    """East, north metres of (lat, lon) from `home` (lat, lon): flat earth."""
    lat0, lon0 = home
    return (
        math.radians(lon - lon0) * EARTH_R * math.cos(math.radians(lat0)),
        math.radians(lat - lat0) * EARTH_R,
    )


def latlon_of(east, north, home):
    lat0, lon0 = home
    return (
        lat0 + math.degrees(north / EARTH_R),
        lon0 + math.degrees(east / (EARTH_R * math.cos(math.radians(lat0)))),
    )


class Autopilot:
    """What both SITLs share: the clock, the handler that keeps the truth,
    and the bounded waits of the pre-flight."""

    def __init__(self, args, log):
        self.args = args
        self.log = log
        self.clock = ApClock(args.speedup)
        self.truth = None
        self.on_truth = None
        self.home = None
        self.home_alt = None
        self.params = {}

    def wait_until(self, what, cond, sim_seconds):
        """Poll until cond(), at most `sim_seconds` of autopilot time (as its
        clock runs: a lockstep simulator on a loaded machine falls behind
        the wall clock) and at most `sim_seconds` / (speed-up x SLOWEST) + 10
        wall seconds."""
        end = time.time() + sim_seconds / (self.args.speedup * SLOWEST) + 10.0
        start = self.clock.now()
        while time.time() < end:
            self.poll(0.05)
            if cond():
                return
            now = self.clock.now()
            if start is not None and now is not None and now - start > sim_seconds + 10.0:
                break
        raise SystemExit(f"sitl_camera: {what} not reached within {sim_seconds} s of autopilot time")


    def param(self, name, wait=10.0):
        """A parameter's value (PARAM_REQUEST_READ; the handler keeps PARAM_VALUE)."""
        self.link.conn.mav.param_request_read_send(*self.link.target, name.encode(), -1)
        end = time.time() + wait
        while time.time() < end and name not in self.params:
            self.poll(0.05)
        if name not in self.params:
            raise SystemExit(f"sitl_camera: no value for the parameter {name}")
        return self.params[name]

    def arm(self, sim_seconds):
        """Arm, asking again every 3 s through the start-up refusals
        (ArduPlane's pre-arm checks and "Gyros inconsistent", PX4's "Resolve
        system health failures first")."""
        end = time.time() + sim_seconds / (self.args.speedup * SLOWEST) + 10
        tries = 0
        while time.time() < end:
            tries += 1
            self.link.command_long(MAV.MAV_CMD_COMPONENT_ARM_DISARM, 1)
            r = self.link.ack(MAV.MAV_CMD_COMPONENT_ARM_DISARM, 2.0, self.poll)
            if r == MAV.MAV_RESULT_ACCEPTED:
                self.log("armed", tries=tries)
                return
            time.sleep(1.0)
        raise SystemExit(f"sitl_camera: arming refused {tries} times: {self.link.texts[-5:]}")


    def loiter_beside(self, target_ll, altitude, radius, away, start):
        """Loiter (`start(centre, altitude, radius)`) at `altitude` around a
        centre `away` metres east of the target, wait until there, then point
        the mount at the target; the target's (lat, lon)."""
        e, n = enu_of(target_ll[0], target_ll[1], self.home)
        centre = latlon_of(e + away, n, self.home)
        start(centre, altitude, radius)
        self.log("loiter", rel_alt=self.rel_alt())
        self.wait_until(
            "the loiter beside the target",
            lambda: abs(self.rel_alt() - altitude) < 5 and self.distance_to(centre) < 1.6 * radius,
            150,
        )
        self.roi(target_ll)
        return target_ll


class ArduPlane(Autopilot):
    """ArduPlane SITL through SERIAL0 (TCP 5760 + 10 I)."""

    def __init__(self, args, log):
        super().__init__(args, log)
        self.link = Link(f"tcp:127.0.0.1:{5760 + 10 * args.instance}", args.sysid, log)
        self.servo = None

    def poll(self, timeout=0.0):
        self.link.poll(self.handle, timeout)

    def handle(self, msg, wall):
        kind = msg.get_type()
        if kind in ("ATTITUDE", "SYSTEM_TIME"):
            self.clock.feed(msg.time_boot_ms / 1000.0, wall)
        elif kind == "PARAM_VALUE":
            self.params[msg.param_id] = msg.param_value
        elif kind == "SIM_STATE" and self.servo is not None and self.clock.offset is not None:
            r_body_cam = self.mount_attitude()
            if r_body_cam is None:
                return
            hud = self.link.last.get("VFR_HUD")
            gdas = self.link.last.get("GIMBAL_DEVICE_ATTITUDE_STATUS")
            att = self.link.last.get("ATTITUDE")
            servo = self.link.last.get("SERVO_OUTPUT_RAW")
            self.truth = Truth(
                # The autopilot's own estimate beside the truth, with its
                # time, and the boot time of the servo outputs read: to split
                # a direction error into the estimate's, the mount's and the
                # sample pairing's parts.
                ekf=(att.time_boot_ms / 1000.0, att.roll, att.pitch, att.yaw) if att else None,
                servo_t=servo.time_usec / 1e6 if servo else None,
                joints=self.servo_angles(),
                reported_t=gdas.time_boot_ms / 1000.0 if gdas else None,
                r_reported=quat_matrix(gdas.q) if gdas else None,
                flags=gdas.flags if gdas else None,
                t=self.clock.now(wall),
                wall=wall,
                lat=msg.lat_int / 1e7 if msg.lat_int else msg.lat,
                lon=msg.lon_int / 1e7 if msg.lon_int else msg.lon,
                alt=msg.alt,
                roll=msg.roll,
                pitch=msg.pitch,
                yaw=msg.yaw,
                r_body_cam=r_body_cam,
                airspeed=hud.airspeed if hud else None,
            )
            if self.on_truth:
                self.on_truth(self.truth)

    def read_mount(self):
        """Each mount servo's output channel, PWM range, direction and angle
        range (degrees), from the autopilot's own parameters."""
        axes = {8: "roll", 7: "tilt", 6: "pan"}  # SERVOn_FUNCTION: mount roll, tilt, pan
        lim = {"roll": "MNT1_ROLL", "tilt": "MNT1_PITCH", "pan": "MNT1_YAW"}
        servo = {}
        for n in range(1, 17):
            f = int(self.param(f"SERVO{n}_FUNCTION"))
            if f in axes:
                axis = axes[f]
                servo[axis] = (
                    n,
                    self.param(f"SERVO{n}_MIN"),
                    self.param(f"SERVO{n}_MAX"),
                    self.param(f"SERVO{n}_REVERSED") != 0,
                    self.param(f"{lim[axis]}_MIN"),
                    self.param(f"{lim[axis]}_MAX"),
                )
        if set(servo) != {"roll", "tilt", "pan"}:
            raise SystemExit(f"sitl_camera: the mount needs roll, tilt and pan servos, found {sorted(servo)}")
        self.servo = servo

    def servo_angles(self):
        """(roll, tilt, pan) of the mount, radians, from SERVO_OUTPUT_RAW."""
        out = self.link.last.get("SERVO_OUTPUT_RAW")
        if out is None:
            return None
        angles = []
        for axis in ("roll", "tilt", "pan"):
            n, lo, hi, rev, amin, amax = self.servo[axis]
            pwm = getattr(out, f"servo{n}_raw", 0)
            if not pwm:
                return None
            v = min(1.0, max(0.0, (pwm - lo) / (hi - lo)))
            v = 1.0 - v if rev else v
            angles.append(math.radians(amin + v * (amax - amin)))
        return angles

    def mount_attitude(self):
        a = self.servo_angles()
        if a is None:
            return None
        roll, tilt, pan = a
        return mul(mul(rz(pan), rx(roll)), ry(tilt))

    def preflight(self, offset, altitude, radius, away):
        """Boot to a clockwise GUIDED loiter of `radius` at `altitude` above
        home, centred `away` metres east of the target at `offset` (east,
        north metres from home), the mount pointed at the target (ROI); the
        target's (lat, lon)."""
        link = self.link
        self.wait_until("the first HEARTBEAT", lambda: "HEARTBEAT" in link.last, 60)
        self.read_mount()
        for msg_id, hz in ((30, 40), (108, 40), (36, 40), (285, 40), (74, 10), (33, 10), (2, 2), (242, 1)):
            link.interval(msg_id, hz)
        self.wait_until("HOME_POSITION", lambda: "HOME_POSITION" in link.last or self.req_home(), 120)
        h = link.last["HOME_POSITION"]
        self.home, self.home_alt = (h.latitude / 1e7, h.longitude / 1e7), h.altitude / 1000.0
        self.log("home", lat=self.home[0], lon=self.home[1], alt=self.home_alt)
        target_ll = latlon_of(offset[0], offset[1], self.home)
        self.arm(90)
        link.command_long(MAV.MAV_CMD_DO_SET_MODE, 1, AP_TAKEOFF)
        tkoff = self.param("TKOFF_ALT")
        self.wait_until("the takeoff altitude", lambda: self.rel_alt() > tkoff - 5, 90)
        return self.loiter_beside(target_ll, altitude, radius, away, self.reposition)

    def req_home(self):
        if not getattr(self, "_home_asked", 0) or time.time() - self._home_asked > 2:
            self._home_asked = time.time()
            self.link.command_long(MAV.MAV_CMD_GET_HOME_POSITION)
        return False

    def rel_alt(self):
        g = self.link.last.get("GLOBAL_POSITION_INT")
        return g.relative_alt / 1000.0 if g else -1e9

    def distance_to(self, ll):
        g = self.link.last.get("GLOBAL_POSITION_INT")
        if g is None:
            return 1e9
        e, n = enu_of(g.lat / 1e7, g.lon / 1e7, ll)
        return math.hypot(e, n)

    def reposition(self, ll, altitude, radius):
        r = None
        for _ in range(5):
            self.link.command_int(
                MAV.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, MAV.MAV_CMD_DO_REPOSITION, -1, 1, radius, 0, ll[0], ll[1], altitude
            )
            r = self.link.ack(MAV.MAV_CMD_DO_REPOSITION, 2.0, self.poll)
            if r == MAV.MAV_RESULT_ACCEPTED:
                return
        raise SystemExit(f"sitl_camera: DO_REPOSITION refused ({r})")

    def roi(self, ll):
        self.link.command_int(MAV.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, MAV.MAV_CMD_DO_SET_ROI_LOCATION, 0, 0, 0, 0, ll[0], ll[1], 0)
        r = self.link.ack(MAV.MAV_CMD_DO_SET_ROI_LOCATION, 2.0, self.poll)
        self.log("roi", result=r)

    def mode(self):
        hb = self.link.last.get("HEARTBEAT")
        return None if hb is None else hb.custom_mode


class Px4(Autopilot):
    """PX4 SIH SITL through its GCS link (UDP 18570 + i) and the display link
    (19410 + i) that carries the SIH truth (HIL_STATE_QUATERNION)."""

    def __init__(self, args, log):
        super().__init__(args, log)
        # PX4 keeps sending to the first address it heard from: a fixed port
        # of ours (not an ephemeral one), told to it by our first datagram.
        self.link = Link(f"udpin:127.0.0.1:{args.gcs_port}", args.sysid, log)
        aim(self.link.conn, 18570 + args.instance)
        self.display = Link(f"udpin:127.0.0.1:{19410 + args.instance}", args.sysid, log)
        aim(self.display.conn, 19450 + args.instance)

    def poll(self, timeout=0.0):
        self.link.poll(self.handle, timeout)
        self.display.poll(self.handle)

    def handle(self, msg, wall):
        kind = msg.get_type()
        if kind == "ATTITUDE":
            self.clock.feed(msg.time_boot_ms / 1000.0, wall)
        elif kind == "PARAM_VALUE":
            self.params[msg.param_id] = msg.param_value
        elif kind == "HIL_STATE_QUATERNION" and self.clock.offset is not None:
            g = self.link.last.get("GIMBAL_DEVICE_ATTITUDE_STATUS")
            if g is None:
                return
            roll, pitch, yaw = matrix_euler(quat_matrix(msg.attitude_quaternion))
            self.truth = Truth(
                r_reported=quat_matrix(g.q),
                flags=g.flags,
                t=self.clock.now(wall),  # its time_usec is 0 in PX4 1.15's SIH stream
                wall=wall,
                lat=msg.lat / 1e7,
                lon=msg.lon / 1e7,
                alt=msg.alt / 1000.0,
                roll=roll,
                pitch=pitch,
                yaw=yaw,
                r_body_cam=quat_matrix(g.q),
                airspeed=self.airspeed(),  # the SIH stream's airspeeds are 0
            )
            if self.on_truth:
                self.on_truth(self.truth)

    def preflight(self, offset, altitude, radius, away):
        """Boot, runway takeoff, then a clockwise orbit of `radius` at
        `altitude` above home in AUTO.LOITER, centred `away` metres east of
        the target at `offset` (east, north metres from home), the gimbal
        pointed at the target (ROI); the target's (lat, lon)."""
        link = self.link
        end = time.time() + 30
        while "HEARTBEAT" not in link.last and time.time() < end:
            link.conn.mav.heartbeat_send(MAV.MAV_TYPE_GCS, MAV.MAV_AUTOPILOT_INVALID, 0, 0, 0)
            self.display.conn.mav.heartbeat_send(MAV.MAV_TYPE_GCS, MAV.MAV_AUTOPILOT_INVALID, 0, 0, 0)
            self.poll(0.5)
        if "HEARTBEAT" not in link.last:
            raise SystemExit("sitl_camera: no HEARTBEAT from PX4")
        for msg_id, hz in ((285, 50), (74, 10), (242, 1)):
            link.interval(msg_id, hz)
        self.display.conn.mav.command_long_send(*link.target, MAV.MAV_CMD_SET_MESSAGE_INTERVAL, 0, 115, 2e4, 0, 0, 0, 0, 0)
        self.wait_until("HOME_POSITION", lambda: "HOME_POSITION" in link.last or self.req_home(), 60)
        h = link.last["HOME_POSITION"]
        self.home, self.home_alt = (h.latitude / 1e7, h.longitude / 1e7), h.altitude / 1000.0
        self.log("home", lat=self.home[0], lon=self.home[1], alt=self.home_alt)
        target_ll = latlon_of(offset[0], offset[1], self.home)
        self.arm(60)
        link.command_long(MAV.MAV_CMD_NAV_TAKEOFF, -1, 0, 0, NAN, NAN, NAN, self.home_alt + altitude)
        self.wait_until("the takeoff", lambda: self.rel_alt() > altitude - 15 and self.in_loiter(), 120)
        return self.loiter_beside(target_ll, altitude, radius, away, self.orbit)

    def airspeed(self):
        hud = self.link.last.get("VFR_HUD")
        return hud.airspeed if hud else None

    req_home = ArduPlane.req_home
    rel_alt = ArduPlane.rel_alt
    distance_to = ArduPlane.distance_to
    mode = ArduPlane.mode

    def in_loiter(self):
        m = self.mode()
        return m is not None and (m >> 16) & 0xFF == PX4_MAIN_AUTO and (m >> 24) & 0xFF == PX4_SUB_LOITER

    def orbit(self, ll, altitude, radius):
        r = None
        for _ in range(5):
            self.link.command_int(MAV.MAV_FRAME_GLOBAL, MAV_CMD_DO_ORBIT, radius, NAN, NAN, 0, ll[0], ll[1], self.home_alt + altitude)
            r = self.link.ack(MAV_CMD_DO_ORBIT, 2.0, self.poll)
            if r == MAV.MAV_RESULT_ACCEPTED:
                return
        raise SystemExit(f"sitl_camera: DO_ORBIT refused ({r})")

    def roi(self, ll):
        self.link.command_int(MAV.MAV_FRAME_GLOBAL, MAV.MAV_CMD_DO_SET_ROI_LOCATION, 0, 0, 0, 0, ll[0], ll[1], self.home_alt)
        r = self.link.ack(MAV.MAV_CMD_DO_SET_ROI_LOCATION, 2.0, self.poll)
        self.log("roi", result=r)


class Tap:
    """A UDP relay between the autopilot's companion link and the bridge:
    datagrams pass unchanged both ways; a copy is decoded with pymavlink and
    handed to `on_message(direction, msg, wall)`, direction "to_autopilot"
    (sent by the bridge) or "to_bridge" (sent by the autopilot).

    `listen` is the port the autopilot sends to (ArduPlane's
    `--serial1 udpclient:127.0.0.1:PORT`, PX4's 14540 + i); `bridge` the
    bridge's `udpin` port."""

    def __init__(self, listen, bridge, on_message):
        self.side_ap = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.side_ap.bind(("127.0.0.1", listen))
        self.side_bridge = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.side_bridge.bind(("127.0.0.1", 0))
        self.bridge = ("127.0.0.1", bridge)
        self.autopilot = None
        self.on_message = on_message
        self.parsers = {d: MAV.MAVLink(None) for d in ("to_autopilot", "to_bridge")}
        for p in self.parsers.values():
            p.robust_parsing = True
        self.stop = False
        self.thread = threading.Thread(target=self.run, daemon=True)
        self.thread.start()

    def decode(self, direction, data, wall):
        try:
            msgs = self.parsers[direction].parse_buffer(data) or []
        except Exception:  # a datagram pymavlink cannot read is still forwarded
            return
        for m in msgs:
            if m.get_type() != "BAD_DATA":
                self.on_message(direction, m, wall)

    def run(self):
        while not self.stop:
            ready, _, _ = select.select([self.side_ap, self.side_bridge], [], [], 0.2)
            for s in ready:
                data, addr = s.recvfrom(65536)
                wall = time.time()
                if s is self.side_ap:
                    self.autopilot = addr
                    self.side_bridge.sendto(data, self.bridge)
                    self.decode("to_bridge", data, wall)
                elif self.autopilot is not None:
                    self.side_ap.sendto(data, self.autopilot)
                    self.decode("to_autopilot", data, wall)
