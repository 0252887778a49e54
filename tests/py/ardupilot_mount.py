"""ArduPilot's servo mount (MNT1_TYPE 1, AP_Mount_Servo) as ArduPlane 4.6
runs it under GIMBAL_MANAGER_SET_PITCHYAW rates, for tests/py/fake_autopilot.py.
Read from ArduPilot's libraries/AP_Mount (Plane-4.6):

  M1 AP_Mount.cpp, handle_gimbal_manager_set_pitchyaw: finite rates with NaN
     angles become set_rate_target(roll 0, pitch rate, yaw rate,
     yaw_lock = flags & YAW_LOCK); the bridge never sets YAW_LOCK, so the
     yaw rate is body-frame.
  M2 AP_Mount_Backend::update_angle_target_from_rate, at AP_MOUNT_UPDATE_DT
     (0.02 s, 50 Hz): the roll and pitch targets R0, P integrate their rates
     and are constrained to MNT1_ROLL_MIN..MAX and MNT1_PITCH_MIN..MAX; they
     are EARTH-frame angles (set_angle_target: "roll and pitch are in
     earth-frame"). The body-frame yaw target Y integrates its rate and is
     constrained to MNT1_YAW_MIN..MAX (not wrapped: at 180 it stops).
  M3 AP_Mount_Servo::update_angle_outputs: the outputs
     _angle_bf_output_rad are (R0, P, Y clamped to the yaw limits) minus the
     aircraft's lean (ahrs roll, pitch) rotated by -Y (has_pan_control):
         L_x = roll cos Y + pitch sin Y,  L_y = -roll sin Y + pitch cos Y
         roll_s = R0 - L_x,  tilt_s = P - L_y,  pan_s = Y
     (the servo mount requires_stabilization; the *_STB_LEAD lead filters
     default to 0 and are left out).
  M4 AP_Mount_Servo::update, move_servo -> SRV_Channels::move_servo: each
     output is scaled between its MNT1_*_MIN..MAX and constrained to it, so
     the servo stops at its limit. The mechanism carries the tilt on the
     roll on the pan: the camera's body attitude is Rz(pan) Rx(roll) Ry(tilt)
     (FRD) with the joints so clamped.
  M5 AP_Mount_Servo::get_attitude_quaternion: the status quaternion is
     from_euler(_angle_bf_output_rad), the outputs of M3 BEFORE M4's clamp
     (yaw clamped, roll and tilt not), in the body frame whatever the flags.
     AP_Mount_Backend::get_gimbal_device_flags: ROLL_LOCK | PITCH_LOCK |
     YAW_IN_VEHICLE_FRAME (44), YAW_LOCK added when the yaw target is
     earth-frame (60, an ROI), NEUTRAL in the neutral mode.
  M6 AP_Mount_Backend::send_gimbal_manager_information (on request, e.g.
     MAV_CMD_REQUEST_MESSAGE 280): cap flags, gimbal_device_id = instance + 1,
     and the MNT1 limits in radians.
  M7 Rate timeout: Plane 4.6 has none (a rate holds until the next
     setpoint: measured on the 4.6.3 SITL, 8 s); ArduPilot master
     (AP_Mount_Backend::_update_mnt_target, MAVLINK_TARGETING) zeroes the
     rates 3000 ms after the last set_rate_target (--mount-rate-timeout 3).

The plane-mount.parm limits of the SITL: roll -30..30, pitch -90..20,
yaw -180..180 degrees.
"""

import math

# AP_MOUNT_UPDATE_DT
UPDATE_DT = 0.02
# GIMBAL_DEVICE_FLAGS (common.xml)
NEUTRAL, ROLL_LOCK, PITCH_LOCK, YAW_LOCK, YAW_IN_VEHICLE_FRAME = 2, 4, 8, 16, 32
# plane-mount.parm's MNT1_ROLL/PITCH/YAW_MIN/MAX, degrees.
SITL_LIMITS_DEG = (-30.0, 30.0, -90.0, 20.0, -180.0, 180.0)


def clamp(x, lo, hi):
    return max(lo, min(hi, x))


class ServoMount:
    """The servo mount's targets and outputs (M1-M7), radians, FRD body."""

    def __init__(self, yaw, pitch, limits_deg=SITL_LIMITS_DEG, rate_timeout=None):
        lim = [math.radians(d) for d in limits_deg]
        self.roll_lim, self.pitch_lim, self.yaw_lim = (lim[0], lim[1]), (lim[2], lim[3]), (lim[4], lim[5])
        self.limits_deg = tuple(limits_deg)
        self.roll_t = 0.0  # R0, earth frame
        self.pitch_t = clamp(pitch, *self.pitch_lim)  # P, earth frame
        self.yaw_t = clamp(yaw, *self.yaw_lim)  # Y, body frame
        self.rates = (0.0, 0.0)  # (yaw, pitch) rad/s; None: an angle target
        self.rate_at = None
        self.rate_timeout = rate_timeout
        self.next_update = None
        self.outputs = (0.0, self.pitch_t, self.yaw_t)  # M3's (roll_s, tilt_s, pan_s)

    def set_rates(self, yaw_rate, pitch_rate, now):
        """M1: GIMBAL_MANAGER_SET_PITCHYAW's rates (or an operator's)."""
        self.rates, self.rate_at = (yaw_rate, pitch_rate), now

    def update(self, now, roll, pitch):
        """The 50 Hz update (M2, M3) with the aircraft's lean, up to `now`."""
        if self.next_update is None:
            self.next_update = now
        while self.next_update <= now:
            self.next_update += UPDATE_DT
            yaw_rate, pitch_rate = self.rates
            if self.rate_timeout is not None and self.rate_at is not None \
                    and now - self.rate_at > self.rate_timeout:
                yaw_rate = pitch_rate = 0.0  # M7, master only
            self.pitch_t = clamp(self.pitch_t + pitch_rate * UPDATE_DT, *self.pitch_lim)
            self.yaw_t = clamp(self.yaw_t + yaw_rate * UPDATE_DT, *self.yaw_lim)
        y = clamp(self.yaw_t, *self.yaw_lim)
        lx = roll * math.cos(y) + pitch * math.sin(y)
        ly = -roll * math.sin(y) + pitch * math.cos(y)
        self.outputs = (self.roll_t - lx, self.pitch_t - ly, y)

    def joints(self):
        """M4: the servos' angles (roll, tilt, pan), clamped to the limits."""
        r, t, p = self.outputs
        return clamp(r, *self.roll_lim), clamp(t, *self.pitch_lim), clamp(p, *self.yaw_lim)

    def flags(self):
        """M5: GIMBAL_DEVICE_FLAGS of a rate-driven mount, yaw not locked."""
        return ROLL_LOCK | PITCH_LOCK | YAW_IN_VEHICLE_FRAME

    def camera_direction(self):
        """The optical axis in the body frame, FLU: (azimuth positive left,
        elevation positive up), from the clamped joints (M4)."""
        r, t, p = self.joints()
        # Rz(p) Rx(r) Ry(t) x, FRD.
        x, z = math.cos(t), -math.sin(t)
        y, z = -math.sin(r) * z, math.cos(r) * z
        x, y = math.cos(p) * x - math.sin(p) * y, math.sin(p) * x + math.cos(p) * y
        return math.atan2(-y, x), math.asin(clamp(-z, -1.0, 1.0))

    def information(self):
        """M6: GIMBAL_MANAGER_INFORMATION's limits, radians (roll, pitch,
        yaw; min, max)."""
        return [math.radians(d) for d in self.limits_deg]
