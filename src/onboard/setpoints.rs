//! Station commands to autopilot setpoints, never beyond the config's
//! limits, counting every clip:
//!
//! - the yaw rate `u_psi` (ENU, positive left, Eq. 1) becomes the
//!   coordinated-turn roll `roll = atan(-V_t u_psi / g)` (MODEL.md; positive
//!   right wing down, MAVLink's sign too) at constant airspeed, with a
//!   proportional altitude hold on pitch;
//! - the pan and tilt rates become the gimbal's yaw rate (positive right)
//!   and pitch rate (positive up).
//!
//! Pure arithmetic: no MAVLink types, no I/O.

use super::config::Limits;
use super::frames::gimbal_rates_from_pan_tilt;
use serde::{Deserialize, Serialize};

pub use crate::geometry::coordinated_roll;

/// An attitude setpoint in MAVLink's conventions, radians: roll positive
/// right wing down, pitch positive nose up; thrust 0..1.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct AttitudeSetpoint {
    /// Roll, rad.
    pub roll: f64,
    /// Pitch, rad.
    pub pitch: f64,
    /// Thrust, 0..1.
    pub thrust: f64,
}

/// A gimbal rate setpoint in MAVLink's conventions, rad/s.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct GimbalRates {
    /// Yaw rate, positive right, rad/s.
    pub yaw_rate: f64,
    /// Pitch rate, positive up, rad/s.
    pub pitch_rate: f64,
}

/// How many values were clipped to a limit, per kind.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct Clips {
    /// Commanded yaw rates beyond `limits.yaw_rate_max` (or not finite).
    pub yaw_rate: u64,
    /// Roll setpoints beyond `limits.roll_max_rad`.
    pub roll: u64,
    /// Pan rates beyond `limits.pan_rate_max`.
    pub pan_rate: u64,
    /// Tilt rates beyond `limits.tilt_rate_max`.
    pub tilt_rate: u64,
    /// Altitude-hold pitch setpoints beyond `limits.pitch_max_rad`.
    pub pitch: u64,
}

impl Clips {
    /// All clips together.
    pub fn total(&self) -> u64 {
        self.yaw_rate + self.roll + self.pan_rate + self.tilt_rate + self.pitch
    }
}

fn clip(x: f64, limit: f64, count: &mut u64) -> f64 {
    if !x.is_finite() {
        *count += 1;
        return 0.0;
    }
    if x.abs() > limit {
        *count += 1;
        return x.signum() * limit;
    }
    x
}

/// Turns commands into setpoints within the limits and counts the clips.
#[derive(Debug, Clone)]
pub struct Shaper {
    limits: Limits,
    thrust: f64,
    altitude_gain: f64,
    clips: Clips,
}

impl Shaper {
    /// A shaper with these limits, the cruise `thrust` (0..1) and the
    /// altitude-hold gain (rad of pitch per metre).
    pub fn new(limits: Limits, thrust: f64, altitude_gain: f64) -> Self {
        Self {
            limits,
            thrust: thrust.clamp(0.0, 1.0),
            altitude_gain,
            clips: Clips::default(),
        }
    }

    /// The roll for an ENU yaw rate (rad/s) at `airspeed` (m/s) on an
    /// airframe that turns at `efficiency` of the coordinated rate
    /// (`onboard::turn`; 1 coordinated): the yaw rate clipped to
    /// `yaw_rate_max`, the roll of `rate / efficiency`, clipped to
    /// `roll_max_rad`.
    pub fn roll(&mut self, yaw_rate: f64, airspeed: f64, efficiency: f64) -> f64 {
        let r = clip(yaw_rate, self.limits.yaw_rate_max, &mut self.clips.yaw_rate);
        let v = if airspeed.is_finite() { airspeed.max(0.0) } else { 0.0 };
        let eta = if efficiency.is_finite() && efficiency > 0.1 {
            efficiency
        } else {
            1.0
        };
        clip(
            coordinated_roll(r / eta, v),
            self.limits.roll_max_rad,
            &mut self.clips.roll,
        )
    }

    /// The attitude setpoint for `roll` (from [`Shaper::roll`]) with the
    /// altitude hold: pitch = gain x (held altitude - altitude), clipped.
    pub fn attitude(&mut self, roll: f64, altitude_error_m: f64) -> AttitudeSetpoint {
        let roll = clip(roll, self.limits.roll_max_rad, &mut self.clips.roll);
        let pitch = clip(
            self.altitude_gain * altitude_error_m,
            self.limits.pitch_max_rad,
            &mut self.clips.pitch,
        );
        AttitudeSetpoint {
            roll,
            pitch,
            thrust: self.thrust,
        }
    }

    /// The gimbal rates for keepsight's pan and tilt rates (rad/s), each
    /// clipped to its limit.
    pub fn gimbal(&mut self, pan_rate: f64, tilt_rate: f64) -> GimbalRates {
        let p = clip(pan_rate, self.limits.pan_rate_max, &mut self.clips.pan_rate);
        let t = clip(tilt_rate, self.limits.tilt_rate_max, &mut self.clips.tilt_rate);
        let (yaw_rate, pitch_rate) = gimbal_rates_from_pan_tilt(p, t);
        GimbalRates { yaw_rate, pitch_rate }
    }

    /// The clips so far.
    pub fn clips(&self) -> Clips {
        self.clips
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_right_turn_banks_right() {
        // The equilibrium of MODEL.md: -V/R_d = -16/70 rad/s.
        let r = coordinated_roll(-16.0 / 70.0, 16.0);
        assert!((r - (16.0 * 16.0 / 70.0 / crate::geometry::GRAVITY).atan()).abs() < 1e-12);
        assert!(r > 0.0);
        assert!(coordinated_roll(0.2, 16.0) < 0.0);
        assert_eq!(coordinated_roll(0.0, 16.0), 0.0);
    }

    #[test]
    fn out_of_limit_commands_are_clipped_and_counted() {
        let limits = Limits::default();
        let mut s = Shaper::new(limits.clone(), 0.5, 0.02);
        // Within limits: nothing clipped.
        let r = s.roll(-0.2, 16.0, 1.0);
        assert!((r - coordinated_roll(-0.2, 16.0)).abs() < 1e-12);
        assert_eq!(s.clips().total(), 0);
        // An airframe turning at 0.7 of the coordinated rate is asked the
        // roll of 0.2 / 0.7 rad/s.
        let r = s.roll(-0.2, 16.0, 0.7);
        assert!((r - coordinated_roll(-0.2 / 0.7, 16.0)).abs() < 1e-12);
        assert_eq!(s.clips().total(), 0);
        // 3 rad/s is beyond yaw_rate_max = 0.5; the roll of 0.5 rad/s at
        // 16 m/s (39 deg) is within 0.7 rad.
        let r = s.roll(-3.0, 16.0, 1.0);
        assert!((r - coordinated_roll(-0.5, 16.0)).abs() < 1e-12);
        assert_eq!(s.clips().yaw_rate, 1);
        // At 30 m/s the same yaw rate needs 57 deg: the roll is clipped too.
        let r = s.roll(0.5, 30.0, 1.0);
        assert!((r + limits.roll_max_rad).abs() < 1e-12);
        assert_eq!(s.clips().roll, 1);
        let g = s.gimbal(2.0, -9.0);
        assert_eq!((g.yaw_rate, g.pitch_rate), (-1.5, -1.5));
        assert_eq!((s.clips().pan_rate, s.clips().tilt_rate), (1, 1));
        let a = s.attitude(0.1, 100.0);
        assert!((a.pitch - limits.pitch_max_rad).abs() < 1e-12 && a.thrust == 0.5);
        assert_eq!(s.clips().pitch, 1);
        // Garbage never passes.
        let r = s.roll(f64::NAN, 16.0, 1.0);
        assert_eq!(r, 0.0);
        let g = s.gimbal(f64::INFINITY, 0.0);
        assert!(g.yaw_rate == 0.0 && g.pitch_rate == 0.0);
        assert_eq!(s.clips().total(), 7);
    }
}
