//! The rates for ArduPilot's servo mount ([`MountReport::ServoJoints`]):
//! its targets recovered from a report, the camera's body direction as a
//! map of them, and the solve, with the servos' stops when the limits are
//! known. Pure arithmetic, as its parent.
//!
//! The mount (`AP_Mount_Backend::update_angle_target_from_rate`,
//! `AP_Mount_Servo::update_angle_outputs`, Plane 4.6) integrates the pitch
//! rate into an earth-frame target `P` and the yaw rate into a body-frame
//! pan `Y`, each held to its MNT1 limits, keeps the roll target `R0`, and
//! levels: roll servo `R0 - L_x`, tilt servo `P - L_y`, the lean `(L_x,
//! L_y)` turned by the pan; each servo then stops at its limit
//! (`SRV_Channels::move_servo`). A rate that drives a joint further into
//! its stop moves nothing and winds the target past it, a dead band the
//! camera must come back through; none is asked:
//!
//! - the pan at a yaw limit: no yaw rate into it (the mount ignores it);
//! - the pitch target at a pitch limit: no pitch rate into it (likewise);
//! - the tilt servo at a pitch limit while the target is within them (the
//!   levelling carries it there): the pitch rate that holds the servo
//!   where it is, `P' = L_y'`, the target following the lean.
//!
//! The rate left free is then solved alone on the mechanism as it is at
//! the stop.

use super::{JointLimits, Lean, servo_joints, servo_lean, solve, solve_one, yaw_pitch_of};
use crate::geometry::{rot_x as rx, rot_y as ry, rot_z as rz};
use nalgebra::Vector3;
use std::f64::consts::TAU;

/// How close to a limit a joint counts as at its stop, rad (0.06 deg: the
/// report's f32 and the relevelling are far finer).
const AT_STOP: f64 = 1e-3;

/// Whether the rate `rate` drives the joint at `x` further into a stop of
/// `(lo, hi)`.
fn into_stop(x: f64, rate: f64, (lo, hi): (f64, f64)) -> bool {
    (x >= hi - AT_STOP && rate > 0.0) || (x <= lo + AT_STOP && rate < 0.0)
}

/// The rates `(Y', P')` for the servo mount's report `q` (see
/// [`super::mount_rates`]).
pub(super) fn rates(
    q: [f64; 4],
    lean: Lean,
    body_rates: (f64, f64),
    limits: Option<&JointLimits>,
) -> Option<(f64, f64)> {
    let (roll_s, tilt_s, pan) = servo_joints(q)?;
    // The roll target and the earth-frame pitch target.
    let (lean_x, lean_y) = servo_lean(pan, (lean.roll, lean.pitch));
    let (roll_target, pitch_target) = (roll_s + lean_x, tilt_s + lean_y);
    let roll_joint = |r: f64| limits.map_or(r, |l| r.clamp(l.roll.0, l.roll.1));
    // The body direction for (Y, P, roll, pitch); the tilt servo levelled,
    // or held at `held` (at its stop).
    let direction = |held: Option<f64>| {
        move |[y, p, roll, pitch]: [f64; 4]| {
            let (lx, ly) = servo_lean(y, (roll, pitch));
            let t = held.unwrap_or(p - ly);
            yaw_pitch_of(&(rz(y) * rx(roll_joint(roll_target - lx)) * ry(t) * Vector3::x()))
        }
    };
    let at = [pan, pitch_target, lean.roll, lean.pitch];
    let free = solve(direction(None), at, lean, body_rates)?;
    let Some(l) = limits else { return Some(free) };
    // L_y' for a pan rate: the tilt servo's levelling moves at it.
    let (s, c) = pan.sin_cos();
    let lean_y_rate =
        |yaw_rate: f64| (-lean.roll * c - lean.pitch * s) * yaw_rate - s * lean.roll_rate + c * lean.pitch_rate;
    // A pan range of a whole turn has no stop a report can place: its two
    // ends are one direction.
    let pan_stops = l.yaw.1 - l.yaw.0 < TAU - AT_STOP;
    let pan_stopped = |yaw_rate: f64| pan_stops && into_stop(pan, yaw_rate, l.yaw);
    let target_stopped = into_stop(pitch_target, free.1, l.pitch);
    let servo_stopped = !target_stopped && into_stop(tilt_s, free.1 - lean_y_rate(free.0), l.pitch);
    if !(pan_stopped(free.0) || target_stopped || servo_stopped) {
        return Some(free);
    }
    if !(target_stopped || servo_stopped) {
        // Only the pan stopped: the pitch rate alone.
        let pitch_rate = solve_one(direction(None), at, (1, 0.0), lean, body_rates)?;
        return Some((0.0, pitch_rate));
    }
    // The tilt stopped: the pan rate alone (on the servo held where it is,
    // if it is the servo), unless the pan is stopped too.
    let held = servo_stopped.then(|| tilt_s.clamp(l.pitch.0, l.pitch.1));
    let yaw_rate = solve_one(direction(held), at, (0, 0.0), lean, body_rates)?;
    let yaw_rate = if pan_stopped(yaw_rate) { 0.0 } else { yaw_rate };
    let pitch_rate = if servo_stopped { lean_y_rate(yaw_rate) } else { 0.0 };
    Some((yaw_rate, pitch_rate))
}
