//! The mount readings and the rate conversion against mounts built from
//! their mechanisms: servo chains composed joint by joint, a servo mount
//! and a mount of the specification stepped at ArduPilot's 50 Hz.

use super::*;
use crate::onboard::frames::quaternion_from_euler;

fn deg(d: f64) -> f64 {
    d.to_radians()
}

/// The optical axis of a camera on a pan-roll-tilt servo chain, built
/// from the mechanism itself: each joint rotates the camera's forward
/// axis about the axis it turns on, in the order the servos carry one
/// another (tilt innermost).
fn servo_axis(roll: f64, tilt: f64, pan: f64) -> Vector3<f64> {
    let forward = Vector3::x();
    let after_tilt = nalgebra::Rotation3::from_axis_angle(&Vector3::y_axis(), tilt) * forward;
    let after_roll = nalgebra::Rotation3::from_axis_angle(&Vector3::x_axis(), roll) * after_tilt;
    nalgebra::Rotation3::from_axis_angle(&Vector3::z_axis(), pan) * after_roll
}

fn axis_of(yaw: f64, pitch: f64) -> Vector3<f64> {
    Vector3::new(pitch.cos() * yaw.cos(), pitch.cos() * yaw.sin(), -pitch.sin())
}

#[test]
fn arduplanes_servo_joints_are_composed_in_the_mounts_order() {
    // SITL-FINDINGS 1 (ap_facts): banked under an ROI, servos roll 4.4,
    // pitch -2.8... and the right-wing case: roll servo -4 deg (minus
    // the body pitch), tilt -30, pan 97.
    for (r, p, y) in [
        (4.4, -2.8, 97.2),
        (-4.0, -30.0, 97.0),
        (-30.0, -27.8, 0.0),
        (2.0, -60.0, -120.0),
    ] {
        let (r, p, y) = (deg(r), deg(p), deg(y));
        let q = quaternion_from_euler(r, p, y);
        let truth = servo_axis(r, p, y);
        // Flags 44 and 60 alike: the report is the joints whatever they say.
        for flags in [44, 60] {
            let (gy, gp) = body_direction(MountReport::ServoJoints, q, flags, (0.5, 0.1, 1.0), None).unwrap();
            let err = axis_of(gy, gp).angle(&truth);
            assert!(err < 1e-6, "joints ({r}, {p}, {y}) flags {flags}: off by {err} rad");
        }
    }
    // Reading the joints as a body yaw and pitch (the old bridge) is
    // off by over a degree when the roll servo carries the body pitch.
    let (r, p, y) = (deg(-4.0), deg(-30.0), deg(97.0));
    let naive = axis_of(y, p);
    assert!(naive.angle(&servo_axis(r, p, y)).to_degrees() > 1.0);
}

#[test]
fn a_servo_tilt_beyond_minus_90_is_read_on_its_own_branch() {
    // Levelling carries the tilt servo past -90 deg when the earth-frame
    // target is -90 and the aircraft leans; the quaternion's Z-Y-X
    // extraction then gives roll + 180, 180 - tilt, pan + 180, which the
    // mechanism's order turns into another direction.
    for (r, p, y) in [
        (3.0, -110.0, 80.0),
        (-5.0, -95.0, -100.0),
        (20.0, -90.5, 45.0),
        (-25.0, -170.0, 170.0),
        (10.0, -89.5, -30.0),
    ] {
        let (r, p, y) = (deg(r), deg(p), deg(y));
        let q = quaternion_from_euler(r, p, y);
        let (r2, p2, y2) = servo_joints(q).unwrap();
        assert!((r2 - r).abs() < 1e-9 && (p2 - p).abs() < 1e-9 && wrap_pi(y2 - y).abs() < 1e-9);
        let (gy, gp) = body_direction(MountReport::ServoJoints, q, 44, (0.0, 0.0, 0.0), None).unwrap();
        let err = axis_of(gy, gp).angle(&servo_axis(r, p, y)).to_degrees();
        assert!(err < 1e-6, "joints ({r}, {p}, {y}): off by {err} deg");
    }
    // The extraction's own branch, composed in the mechanism's order,
    // is far off (the bridge before this reading).
    let (r, p, y) = (deg(3.0), deg(-110.0), deg(80.0));
    let (er, ep, ey) = crate::onboard::frames::euler_from_quaternion(quaternion_from_euler(r, p, y)).unwrap();
    let wrong = rz(ey) * rx(er) * ry(ep) * Vector3::x();
    assert!(wrong.angle(&servo_axis(r, p, y)).to_degrees() > 90.0);
}

fn report(q: [f64; 4], lean: (f64, f64)) -> ServoReport {
    ServoReport { q, lean, t: 0.0 }
}

#[test]
fn a_servo_report_is_carried_forward_at_the_rate_its_targets_move() {
    // The mount's earth-frame targets: pan slewing at 0.5 rad/s, the
    // pitch target at -0.2 rad/s, the roll target 0; the aircraft
    // rolling at 45 deg/s. Reports at 1.00 and 1.02 s, read at 1.04.
    let targets = |t: f64| (0.6 + 0.5 * t, -0.7 - 0.2 * t);
    let lean = |t: f64| (deg(20.0) + deg(45.0) * t, deg(2.0));
    let at = |t: f64| {
        let (pan, pitch) = targets(t);
        let (x, y) = servo_lean(pan, lean(t));
        ServoReport {
            q: quaternion_from_euler(-x, pitch - y, pan),
            lean: lean(t),
            t,
        }
    };
    let truth = servo_joints(at(1.04).q).unwrap();
    let axis = |j: (f64, f64, f64)| servo_axis(j.0, j.1, j.2);
    let read = servo_joints(servo_at(at(1.02), Some(at(1.00)), lean(1.04), 1.04).unwrap()).unwrap();
    let err = axis(read).angle(&axis(truth)).to_degrees();
    assert!(err < 1e-3, "carried forward: off by {err} deg");
    // Levelled anew only, the pan's 20 ms of slew is left: about 0.6 deg.
    let kept = servo_joints(servo_at(at(1.02), None, lean(1.04), 1.04).unwrap()).unwrap();
    let off = axis(kept).angle(&axis(truth)).to_degrees();
    assert!(off > 0.4, "levelled only: {off} deg");
    // Reports out of order or far apart give no motion; an old report
    // is carried at most 0.1 s.
    for before in [at(1.03), at(0.5)] {
        let j = servo_joints(servo_at(at(1.02), Some(before), lean(1.04), 1.04).unwrap()).unwrap();
        assert!((axis(j).angle(&axis(kept))).to_degrees() < 1e-9);
    }
    // Near the nadir a small turn of the camera moves the extracted pan
    // by tens of degrees: such a jump is no motion.
    let mut jumped = at(1.00);
    jumped.q = quaternion_from_euler(0.0, deg(-89.0), deg(-40.0));
    let j = servo_joints(servo_at(at(1.02), Some(jumped), lean(1.04), 1.04).unwrap()).unwrap();
    assert!((axis(j).angle(&axis(kept))).to_degrees() < 1e-9);
    let far = servo_joints(servo_at(at(1.02), Some(at(1.00)), lean(1.5), 1.5).unwrap()).unwrap();
    let capped = servo_joints(servo_at(at(1.02), Some(at(1.00)), lean(1.5), 1.12).unwrap()).unwrap();
    assert!((axis(far).angle(&axis(capped))).to_degrees() < 1e-9);
}

#[test]
fn a_servo_report_is_relevelled_with_the_attitude_it_is_read_with() {
    // Pan 80 deg right, the earth-frame pitch target -40, roll target 0;
    // the report levelled for a 20 deg bank, read with a 26 deg one
    // and 2 deg more nose-up (a 240 deg/s roll rate's 25 ms, say).
    let (pan, target) = (deg(80.0), deg(-40.0));
    let joints = |roll: f64, pitch: f64| {
        let (x, y) = servo_lean(pan, (roll, pitch));
        (-x, target - y, pan)
    };
    let (then, now) = ((deg(20.0), deg(1.0)), (deg(26.0), deg(3.0)));
    let (r, p, y) = joints(then.0, then.1);
    let q = quaternion_from_euler(r, p, y);
    let moved = servo_at(report(q, then), None, now, 0.0).unwrap();
    let (r2, p2, y2) = servo_joints(moved).unwrap();
    let (r1, p1, y1) = joints(now.0, now.1);
    assert!((r2 - r1).abs() < 1e-9 && (p2 - p1).abs() < 1e-9 && wrap_pi(y2 - y1).abs() < 1e-9);
    // Unread, the old report is off by most of the change in lean.
    let stale = servo_axis(r, p, y).angle(&servo_axis(r1, p1, y1)).to_degrees();
    assert!(stale > 5.0, "{stale}");
    // The same lean: the same report; a target past -90: still the servos'.
    let same = servo_joints(servo_at(report(q, then), None, then, 0.0).unwrap()).unwrap();
    assert!((same.0 - r).abs() < 1e-9 && (same.1 - p).abs() < 1e-9);
    let q = quaternion_from_euler(0.0, deg(-85.0), deg(90.0));
    let (_, p3, _) = servo_joints(servo_at(report(q, (0.0, 0.0)), None, (deg(-10.0), 0.0), 0.0).unwrap()).unwrap();
    assert!((p3 - deg(-95.0)).abs() < 1e-9, "{}", p3.to_degrees());
    assert!(servo_at(report([0.0; 4], then), None, now, 0.0).is_none());
}

/// A mount under GIMBAL_MANAGER_SET_PITCHYAW rates, stepped at
/// ArduPilot's 50 Hz (`AP_MOUNT_UPDATE_DT`).
#[derive(Clone, Copy)]
enum Sim {
    /// `AP_Mount_Servo`: body yaw `y`, earth-frame pitch target `p`
    /// (limits -90..20 deg), roll target 0, levelled by the lean.
    Servo { y: f64, p: f64 },
    /// The specification: yaw `y` from the heading, pitch `p` from the
    /// horizon.
    Horizon { y: f64, p: f64 },
}

impl Sim {
    fn step(&mut self, (yaw_rate, pitch_rate): (f64, f64), dt: f64) {
        match self {
            Sim::Servo { y, p } => {
                *p = (*p + pitch_rate * dt).clamp(deg(-90.0), deg(20.0));
                *y += yaw_rate * dt;
            }
            Sim::Horizon { y, p } => {
                *p += pitch_rate * dt;
                *y += yaw_rate * dt;
            }
        }
    }

    /// The report (quaternion, flags) and the camera's true axis in the
    /// body, the aircraft at `roll`, `pitch`.
    fn report(&self, roll: f64, pitch: f64) -> ([f64; 4], u16, Vector3<f64>) {
        // GIMBAL_DEVICE_ATTITUDE_STATUS carries f32s.
        let f32s = |q: [f64; 4]| q.map(|c| f64::from(c as f32));
        match *self {
            Sim::Servo { y, p } => {
                let (s, c) = y.sin_cos();
                let roll_s = -(roll * c + pitch * s);
                let tilt_s = p - (-roll * s + pitch * c);
                (
                    f32s(quaternion_from_euler(roll_s, tilt_s, y)),
                    44,
                    servo_axis(roll_s, tilt_s, y),
                )
            }
            Sim::Horizon { y, p } => (
                f32s(quaternion_from_euler(0.0, p, y)),
                32,
                (ry(pitch) * rx(roll)).transpose() * axis_of(y, p),
            ),
        }
    }

    fn report_kind(&self) -> MountReport {
        match self {
            Sim::Servo { .. } => MountReport::ServoJoints,
            Sim::Horizon { .. } => MountReport::Horizon,
        }
    }
}

/// The aircraft banks from level to 35 deg right in 3 s (a roll rate up
/// to 18 deg/s), holds it, its nose swinging 4 deg up and down: roll,
/// pitch and their rates at `t`.
fn swing(t: f64) -> Lean {
    let w = std::f64::consts::PI / 3.0;
    let (roll, roll_rate) = if t < 3.0 {
        (
            deg(35.0) * (1.0 - (w * t).cos()) / 2.0,
            deg(35.0) * w * (w * t).sin() / 2.0,
        )
    } else {
        (deg(35.0), 0.0)
    };
    let v = 2.0 * std::f64::consts::PI / 4.0;
    Lean {
        roll,
        pitch: deg(4.0) * (v * t).sin(),
        roll_rate,
        pitch_rate: deg(4.0) * v * (v * t).cos(),
    }
}

/// Flies `sim` for 5 s under the station's constant body rates
/// (`pan_rate`, `tilt_rate` from pan -90 deg, tilt -30 deg: out of the
/// right wing, below the horizon), the bridge sending at 20 Hz what
/// `convert` makes of the body rates: the largest angle between the
/// camera's true axis and the station's integrated pan/tilt, degrees.
fn fly(sim: Sim, convert: bool) -> f64 {
    fly_every(sim, convert, 5)
}

fn fly_every(mut sim: Sim, convert: bool, every: i32) -> f64 {
    let (pan0, tilt0, pan_rate, tilt_rate) = (deg(-90.0), deg(-30.0), 0.1, -0.05);
    let body = crate::onboard::frames::gimbal_rates_from_pan_tilt(pan_rate, tilt_rate);
    let (dt, mut sent, mut worst) = (0.02, body, 0.0f64);
    for k in 0..250 {
        let t = f64::from(k) * dt;
        let lean = swing(t);
        let (q, flags, truth) = sim.report(lean.roll, lean.pitch);
        let want = axis_of(-(pan0 + pan_rate * t), tilt0 + tilt_rate * t);
        worst = worst.max(truth.angle(&want).to_degrees());
        if k % every == 0 && convert {
            let att = (lean.roll, lean.pitch, 0.3);
            sent = mount_rates(sim.report_kind(), q, flags, att, lean, body, None).unwrap();
        }
        sim.step(sent, dt);
    }
    worst
}

#[test]
fn the_converted_rates_turn_a_levelling_mount_as_the_station_asked() {
    // Both mounts start with the camera out of the right wing, 30 deg
    // below the (level) horizon.
    let servo = Sim::Servo {
        y: deg(90.0),
        p: deg(-30.0),
    };
    let horizon = Sim::Horizon {
        y: deg(90.0),
        p: deg(-30.0),
    };
    for sim in [servo, horizon] {
        // At the mount's own 50 Hz the conversion is exact to first
        // order; the bridge's 20 Hz holds each rate 50 ms while the
        // bank accelerates (up to 19 deg/s^2 here), a lag that builds
        // up to a degree over the 3 s roll-in.
        let every_tick = fly_every(sim, true, 1);
        let converted = fly(sim, true);
        eprintln!(
            "{:?}: {every_tick:.3} deg at 50 Hz, {converted:.3} at 20 Hz",
            sim.report_kind()
        );
        assert!(every_tick < 0.3, "converted at 50 Hz: off by {every_tick:.2} deg");
        assert!(converted < 1.5, "converted at 20 Hz: off by {converted:.2} deg");
        // The body rates sent as they are: the bank's 35 deg levelled
        // away (the camera stays on the horizon's -30 deg, not the
        // body's) is the miss.
        let raw = fly(sim, false);
        assert!(raw > 20.0, "unconverted: off by only {raw:.2} deg");
    }
}

#[test]
fn a_body_report_takes_the_body_rates_and_nothing_is_nan() {
    let lean = swing(1.0);
    let q = quaternion_from_euler(0.1, -0.5, 1.0);
    let att = (lean.roll, lean.pitch, 0.0);
    assert_eq!(
        mount_rates(MountReport::Body, q, 0, att, lean, (0.2, -0.1), None),
        Some((0.2, -0.1))
    );
    assert_eq!(mount_rates(MountReport::Auto, q, 0, att, lean, (0.2, -0.1), None), None);
    assert_eq!(
        mount_rates(MountReport::ServoJoints, [0.0; 4], 0, att, lean, (0.2, 0.1), None),
        None
    );
    let nan = Lean {
        roll_rate: f64::NAN,
        ..lean
    };
    assert_eq!(
        mount_rates(MountReport::ServoJoints, q, 0, att, nan, (0.2, 0.1), None),
        None
    );
    assert_eq!(
        mount_rates(MountReport::ServoJoints, q, 0, att, lean, (f64::INFINITY, 0.1), None),
        None
    );
}

#[test]
fn a_horizon_report_is_turned_into_the_body_frame_with_the_attitude() {
    // The camera 30 deg below the horizon, 90 deg right of the heading;
    // the aircraft banked 30 deg right, heading 60 deg, nose 5 deg up.
    let att = (deg(30.0), deg(5.0), deg(60.0));
    let world_axis = axis_of(deg(150.0), deg(-30.0)); // NED: heading + 90
    let body_truth = (rz(att.2) * ry(att.1) * rx(att.0)).transpose() * world_axis;
    let vehicle = quaternion_from_euler(0.0, deg(-30.0), deg(90.0));
    let earth = quaternion_from_euler(0.0, deg(-30.0), deg(150.0));
    for (q, flags) in [(vehicle, 32 | 16), (vehicle, 0), (earth, 64), (earth, 16)] {
        let (gy, gp) = body_direction(MountReport::Horizon, q, flags, att, None).unwrap();
        let err = axis_of(gy, gp).angle(&body_truth);
        assert!(err < 1e-6, "flags {flags}: off by {err} rad");
    }
    // A body report ignores the attitude.
    let (gy, gp) = body_direction(MountReport::Body, vehicle, 0, att, None).unwrap();
    assert!((gy - deg(90.0)).abs() < 1e-9 && (gp - deg(-30.0)).abs() < 1e-9);
    assert!(body_direction(MountReport::Body, [0.0; 4], 0, att, None).is_none());
    assert!(body_direction(MountReport::Auto, vehicle, 0, att, None).is_none());
}

#[test]
fn gimbal_yaw_frames_follow_the_device_flags_of_common_xml() {
    // ArduPlane's servo mount: 44 (ROLL_LOCK | PITCH_LOCK |
    // YAW_IN_VEHICLE_FRAME), 60 under an ROI (+ YAW_LOCK): the yaw is
    // the vehicle's (measured on its SITL, SITL-FINDINGS section 1).
    assert!(!yaw_in_earth_frame(44));
    assert!(!yaw_in_earth_frame(60), "a yaw lock in the vehicle frame is not earth");
    // YAW_IN_EARTH_FRAME (64), or YAW_LOCK without a frame flag (PX4's
    // AUX gimbal says 30): the specification's earth frame.
    assert!(yaw_in_earth_frame(64) && yaw_in_earth_frame(64 | 16) && yaw_in_earth_frame(30));
    assert!(!yaw_in_earth_frame(0) && !yaw_in_earth_frame(2048 | 16 | 32));
}

/// The SITL's MNT1 limits (`plane-mount.parm`): roll -30..30, pitch
/// -90..20, yaw -180..180 deg.
fn sitl_limits() -> JointLimits {
    JointLimits::new(
        (deg(-30.0), deg(30.0)),
        (deg(-90.0), deg(20.0)),
        (deg(-180.0), deg(180.0)),
    )
    .unwrap()
}

#[test]
fn a_servo_report_beyond_its_limits_is_read_at_the_servos_stops() {
    // ArduPilot reports its outputs before the servos' clamp: a camera
    // forward in a 35 deg bank has a roll output of -35 deg, its servo
    // stops at -30; a levelled tilt of -100 deg is a servo at -90.
    let limits = sitl_limits();
    for ((r, p, y), (rc, pc)) in [
        ((-35.0, -30.0, 0.0), (-30.0, -30.0)),
        ((3.0, -100.0, 80.0), (3.0, -90.0)),
    ] {
        let (r, p, y, rc, pc) = (deg(r), deg(p), deg(y), deg(rc), deg(pc));
        let q = quaternion_from_euler(r, p, y);
        let (gy, gp) = body_direction(MountReport::ServoJoints, q, 44, (0.0, 0.0, 0.0), Some(&limits)).unwrap();
        let err = axis_of(gy, gp).angle(&servo_axis(rc, pc, y)).to_degrees();
        assert!(err < 1e-6, "joints ({r}, {p}, {y}): off the stops by {err} deg");
        // Read unclamped, the direction is the one the servos cannot reach.
        let (gy, gp) = body_direction(MountReport::ServoJoints, q, 44, (0.0, 0.0, 0.0), None).unwrap();
        assert!(axis_of(gy, gp).angle(&servo_axis(rc, pc, y)).to_degrees() > 2.0);
    }
    // Within the limits the clamp changes nothing.
    let q = quaternion_from_euler(deg(4.4), deg(-2.8), deg(97.2));
    let with = body_direction(MountReport::ServoJoints, q, 44, (0.0, 0.0, 0.0), Some(&limits)).unwrap();
    assert_eq!(
        with,
        body_direction(MountReport::ServoJoints, q, 44, (0.0, 0.0, 0.0), None).unwrap()
    );
    // GIMBAL_MANAGER_INFORMATION's numbers are checked.
    assert!(JointLimits::new((0.1, -0.1), (0.0, 0.0), (0.0, 0.0)).is_none());
    assert!(JointLimits::new((0.0, 0.0), (f64::NAN, 0.0), (0.0, 0.0)).is_none());
}

/// The servo mount's report with its pan `y`, earth-frame pitch target
/// `p` and roll target 0, levelled for the lean `(roll, pitch)`.
fn servo_report(y: f64, p: f64, (roll, pitch): (f64, f64)) -> [f64; 4] {
    let (lx, ly) = servo_lean(y, (roll, pitch));
    quaternion_from_euler(-lx, p - ly, y)
}

#[test]
fn at_a_stop_no_rate_drives_a_joint_further_into_it() {
    let limits = sitl_limits();
    let rates = |q, lean: Lean, body, limits| {
        mount_rates(
            MountReport::ServoJoints,
            q,
            44,
            (lean.roll, lean.pitch, 0.0),
            lean,
            body,
            limits,
        )
        .unwrap()
    };
    let level = Lean::default();
    // The pitch target at its -90 deg limit, asked further down and to the
    // right: no pitch rate (the mount would hold its target there), the
    // yaw rate as asked.
    let q = servo_report(deg(45.0), deg(-90.0) + 1e-4, (0.0, 0.0));
    let free = rates(q, level, (0.1, -0.2), None);
    let (yaw_rate, pitch_rate) = rates(q, level, (0.1, -0.2), Some(&limits));
    assert!(free.1 < -0.1, "{free:?}");
    assert!(pitch_rate == 0.0 && yaw_rate > 0.05, "({yaw_rate}, {pitch_rate})");
    // The tilt servo levelled past its stop (a target of 15 deg, the
    // aircraft banked 10 deg right, the camera out of the right wing: 25
    // for a servo that stops at 20), the aircraft rolling back left at
    // 0.1 rad/s. Asked further up, the rate holds the servo where it is
    // (P' = L_y'), where it would have wound the target up with it.
    let rolling = Lean {
        roll: deg(10.0),
        roll_rate: -0.1,
        ..Lean::default()
    };
    let q = servo_report(deg(90.0), deg(15.0), (rolling.roll, 0.0));
    let servo_rate = |(yaw_rate, pitch_rate): (f64, f64)| {
        let (s, c) = deg(90.0_f64).sin_cos();
        let lean_y_rate = (-rolling.roll * c) * yaw_rate - s * rolling.roll_rate;
        pitch_rate - lean_y_rate
    };
    let free = rates(q, rolling, (0.0, 0.2), None);
    let stopped = rates(q, rolling, (0.0, 0.2), Some(&limits));
    assert!(servo_rate(free) > 0.1, "{free:?}");
    assert!(servo_rate(stopped).abs() < 1e-9, "{stopped:?}");
    // Asked down, out of the stop: the rates are the free ones.
    let down = rates(q, rolling, (0.0, -0.2), Some(&limits));
    assert_eq!(down, rates(q, rolling, (0.0, -0.2), None));
    assert!(servo_rate(down) < -0.1, "{down:?}");
    // The pan at a yaw limit of 120 deg, asked further right and up: no
    // yaw rate, the pitch rate solved alone.
    let narrow = JointLimits::new(limits.roll, limits.pitch, (deg(-120.0), deg(120.0))).unwrap();
    let q = servo_report(deg(120.0), deg(-30.0), (0.0, 0.0));
    let free = rates(q, level, (0.2, 0.1), None);
    let (yaw_rate, pitch_rate) = rates(q, level, (0.2, 0.1), Some(&narrow));
    assert!(free.0 > 0.1, "{free:?}");
    assert!(
        yaw_rate == 0.0 && (pitch_rate - 0.1).abs() < 0.01,
        "({yaw_rate}, {pitch_rate})"
    );
    // A pan range of a whole turn has no stop: at 180 deg the rates are free.
    let q = servo_report(deg(180.0), deg(-30.0), (0.0, 0.0));
    assert_eq!(
        rates(q, level, (0.2, 0.1), Some(&limits)),
        rates(q, level, (0.2, 0.1), None)
    );
}

#[test]
fn the_body_direction_held_is_the_leans_rate_not_a_stop() {
    // Why the bridge stops a servo mount with zero rates: holding the body
    // direction out of the right wing while the aircraft rolls at 0.2 rad/s
    // takes a pitch rate of about the roll rate, and the mount keeps the
    // last rate it was sent (Plane 4.6: for good): sent as a last message,
    // it winds the earth-frame target a radian off in 5 s.
    let rolling = Lean {
        roll: deg(10.0),
        roll_rate: 0.2,
        ..Lean::default()
    };
    let q = servo_report(deg(90.0), deg(-30.0), (rolling.roll, 0.0));
    let att = (rolling.roll, 0.0, 0.0);
    let (yaw_rate, pitch_rate) = mount_rates(MountReport::ServoJoints, q, 44, att, rolling, (0.0, 0.0), None).unwrap();
    assert!(
        yaw_rate.abs() < 0.02 && (pitch_rate + 0.2).abs() < 0.02,
        "({yaw_rate}, {pitch_rate})"
    );
    assert!((pitch_rate * 5.0).abs() > 0.9);
}
