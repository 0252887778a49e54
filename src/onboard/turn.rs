//! Flying the yaw rate asked: a real autopilot turns at its own fraction
//! of the coordinated rate `g tan(roll) / V` for the roll it holds
//! (ArduPlane's SITL plane 0.70 at every bank, SITL-FINDINGS 3; PX4's SIH
//! airplane 1.0). The bridge measures that fraction, the turn efficiency
//! `eta`: the least-squares slope of the heading's rate against the
//! coordinated rate of the roll flown, from ATTITUDE, with exponential
//! forgetting (a slope, not a mean of ratios: while the roll changes the
//! heading rate lags it, and small rolls would weigh as much as steady
//! turns). It asks the roll of the `eta`-corrected turn,
//! `roll = atan(-V u / (eta g))` for the ENU yaw rate `u`, so that
//! `yaw_rate_max` means what it says. It closes the loop on the measured
//! turn around the autopilot's own bank controller; it does not touch the
//! controller's model (the station still commands yaw rates).
//!
//! Pure: the caller passes each ATTITUDE and the airspeed; no I/O.

use crate::geometry::{GRAVITY, wrap_pi};

/// Below this roll the turn rate says nothing about the efficiency, rad (5 deg).
pub const MIN_ROLL_RAD: f64 = 0.0873;
/// The efficiency is kept within these bounds.
pub const ETA_RANGE: (f64, f64) = (0.4, 1.5);
/// Time constant of the forgetting, s of the autopilot's clock.
pub const TAU_S: f64 = 2.0;

/// The measured turn efficiency (see the module docs); 1 until measured.
#[derive(Debug, Clone, Copy, Default)]
pub struct TurnEfficiency {
    /// Forgetting averages of rate x coordinated and coordinated^2.
    cross: f64,
    square: f64,
    last: Option<(f64, f64)>,
    samples: u64,
}

impl TurnEfficiency {
    /// An ATTITUDE at `t_s` (autopilot clock): roll and NED yaw, rad, at
    /// airspeed `v` m/s.
    pub fn observe(&mut self, t_s: f64, roll: f64, yaw_ned: f64, v: f64) {
        let last = self.last.replace((t_s, yaw_ned));
        let Some((t0, y0)) = last else { return };
        let dt = t_s - t0;
        if !(0.005..=0.5).contains(&dt) || roll.abs() < MIN_ROLL_RAD || v.is_nan() || v <= 5.0 {
            return;
        }
        let rate = wrap_pi(yaw_ned - y0) / dt;
        let coordinated = GRAVITY * roll.tan() / v;
        if !(rate * coordinated).is_finite() || rate * coordinated <= 0.0 {
            return; // a turn against the roll (a gust, a glitch): no evidence
        }
        let alpha = (dt / TAU_S).min(1.0);
        self.cross += alpha * (rate * coordinated - self.cross);
        self.square += alpha * (coordinated * coordinated - self.square);
        self.samples += 1;
    }

    /// The efficiency: the yaw rate flown per coordinated yaw rate asked,
    /// within [`ETA_RANGE`].
    pub fn eta(&self) -> f64 {
        if self.samples == 0 || self.square <= 0.0 {
            return 1.0;
        }
        (self.cross / self.square).clamp(ETA_RANGE.0, ETA_RANGE.1)
    }

    /// ATTITUDE samples that moved it.
    pub fn samples(&self) -> u64 {
        self.samples
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A plane in a steady turn at `roll`, turning at `eta` of the
    /// coordinated rate, sampled at 40 Hz for `seconds`.
    fn turn(est: &mut TurnEfficiency, t0: f64, roll: f64, eta: f64, seconds: f64) -> f64 {
        let v = 22.0;
        let rate = eta * GRAVITY * roll.tan() / v;
        let mut t = t0;
        while t < t0 + seconds {
            est.observe(t, roll, wrap_pi(rate * t), v);
            t += 0.025;
        }
        t
    }

    #[test]
    fn the_efficiency_is_learnt_in_turns_either_way_and_not_in_straight_flight() {
        let mut e = TurnEfficiency::default();
        let t = turn(&mut e, 0.0, 0.0, 0.7, 10.0);
        assert_eq!((e.eta(), e.samples()), (1.0, 0), "wings level say nothing");
        // ArduPlane's plane: 0.70 of the coordinated rate, right and left.
        let t = turn(&mut e, t, 0.5, 0.7, 12.0);
        assert!((e.eta() - 0.7).abs() < 0.01, "{}", e.eta());
        let t = turn(&mut e, t, -0.9, 0.7, 4.0);
        assert!((e.eta() - 0.7).abs() < 0.01, "{}", e.eta());
        // A coordinated airframe: back to 1.
        turn(&mut e, t, 0.4, 1.0, 15.0);
        assert!((e.eta() - 1.0).abs() < 0.01, "{}", e.eta());
        // Rolling in and out (the heading rate lagging the roll by 0.4 s)
        // does not bias it: ten reversals of a 0.7-efficient plane.
        let mut r = TurnEfficiency::default();
        let (mut t, mut yaw, v) = (0.0, 0.0, 22.0);
        while t < 40.0 {
            let roll = 0.8 * (t * std::f64::consts::PI / 4.0).sin();
            let lagged = 0.8 * ((t - 0.4) * std::f64::consts::PI / 4.0).sin();
            yaw += 0.7 * GRAVITY * lagged.tan() / v * 0.025;
            r.observe(t, roll, wrap_pi(yaw), v);
            t += 0.025;
        }
        assert!((r.eta() - 0.7).abs() < 0.05, "{}", r.eta());
        // Gaps, garbage and a turn against the roll move nothing.
        let mut g = TurnEfficiency::default();
        g.observe(0.0, 0.5, 0.0, 22.0);
        g.observe(2.0, 0.5, 1.0, 22.0);
        g.observe(2.025, 0.5, 0.9, 22.0);
        g.observe(2.05, f64::NAN, 0.0, 22.0);
        g.observe(2.075, 0.5, 0.1, f64::NAN);
        assert_eq!((g.eta(), g.samples()), (1.0, 0));
    }
}
