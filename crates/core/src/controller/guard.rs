//! Never a runaway: a guard around every method.
//!
//! The guard keeps its own picture of where the target is, from the image
//! alone (the `estimator`'s relative position and velocity, in the wind
//! the station knows of, `controller::wind`), and dead-reckons it through
//! any dropout, however long: `r` moves at `v - V_t (cos psi, sin psi)`
//! with `v` the target's last estimated velocity relative to the air mass
//! (the UAV's own air velocity is always known). A method that has lost the
//! target circles in the air mass, which drifts with the wind; a method that
//! still sees it may track it from too far. Either way, once the estimated
//! range passes `guard.range_share R_M`, the guard takes the yaw rate,
//! whatever the inner method's mode, and flies a collision course through
//! the air: the heading `psi` with `V_t (cos psi, sin psi) - v` along `r`
//! (straight at the estimate when no heading closes), with the yaw rate
//! `guard.heading_gain` times the heading error, within Eqs. 12-13. The
//! camera follows the detection (Eq. 9) or points at the estimate. It hands
//! back below `guard.release_share R_M`, or at a detection inside `R_M`,
//! priming the method with its last command.
//!
//! In still air no shipped method at the default seed passes 1.5 R_M except
//! LSM on paper-4.3 (`docs/REPRODUCTION.md`), so every other still-air figure
//! is bit for bit the unguarded one. This module never changes the inner
//! method's laws.

use crate::config::Params;
use crate::controller::estimator::{TargetEstimate, VelocityEstimator};
use crate::controller::wind::{WindEstimate, WindEstimator, air_velocity};
use crate::controller::{Command, Controller, Observation, ObservationError, Step, enforce_yaw_limits, gimbal};
use crate::geometry::wrap_pi;
use crate::wire::Mode;

/// The dead-reckoned target: where it is relative to the UAV and how it
/// moves through the air.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Reckoning {
    /// Time, seconds on the vehicle's clock.
    pub t: f64,
    /// `r = target - UAV`, ENU metres.
    pub relative: [f64; 2],
    /// The target's velocity relative to the air mass, ENU m/s.
    pub air_velocity: [f64; 2],
    /// The UAV's air velocity at `t`, ENU m/s.
    uav_air: [f64; 2],
}

/// The heading (radians, ENU) whose air velocity `V_t e` closes on a target
/// at `r` moving at `v` through the air: `V_t e - v` along `r`, or straight
/// at `r` when no heading does.
pub fn collision_heading(r: [f64; 2], v: [f64; 2], airspeed: f64) -> f64 {
    let d = r[0].hypot(r[1]);
    if d < 1e-9 {
        return 0.0;
    }
    let n = [r[0] / d, r[1] / d];
    // V_t e = v + s n with |V_t e| = V_t and s > 0.
    let along = v[0] * n[0] + v[1] * n[1];
    let disc = along * along - (v[0] * v[0] + v[1] * v[1]) + airspeed * airspeed;
    let s = if disc >= 0.0 { -along + disc.sqrt() } else { -1.0 };
    if s > 0.0 {
        (v[1] + s * n[1]).atan2(v[0] + s * n[0])
    } else {
        n[1].atan2(n[0])
    }
}

/// A method behind the no-runaway guard.
pub struct Guarded {
    inner: Box<dyn Controller>,
    params: Params,
    tracker: VelocityEstimator,
    wind: WindEstimator,
    reckoning: Option<Reckoning>,
    returning: bool,
    previous: f64,
}

impl std::fmt::Debug for Guarded {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Guarded")
            .field("inner", &self.inner.name())
            .field("reckoning", &self.reckoning)
            .field("returning", &self.returning)
            .finish()
    }
}

impl Guarded {
    /// Guard `inner` with validated `params`.
    pub fn new(inner: Box<dyn Controller>, params: &Params) -> Self {
        Self {
            inner,
            params: params.clone(),
            tracker: VelocityEstimator::new(&params.estimator, params.camera.focal_px),
            wind: WindEstimator::new(&params.wind),
            reckoning: None,
            returning: false,
            previous: 0.0,
        }
    }

    /// The guard's dead-reckoned target, if it has ever seen one.
    pub fn reckoning(&self) -> Option<Reckoning> {
        self.reckoning
    }

    /// Whether the guard flies the UAV now.
    pub fn returning(&self) -> bool {
        self.returning
    }

    /// Update the reckoning from `estimate` (fresh) or by dead reckoning.
    fn reckon(&mut self, obs: &Observation, estimate: Option<&TargetEstimate>) {
        let uav_air = air_velocity(obs);
        let fresh = estimate.filter(|e| e.since_fix_s <= 0.0 || self.reckoning.is_none());
        self.reckoning = match (fresh, self.reckoning) {
            (Some(e), _) => Some(Reckoning {
                t: obs.t,
                relative: e.relative,
                air_velocity: e.air_velocity(),
                uav_air,
            }),
            (None, Some(k)) if obs.t >= k.t => {
                let dt = obs.t - k.t;
                let shift = |i: usize| (k.air_velocity[i] - 0.5 * (k.uav_air[i] + uav_air[i])) * dt;
                let relative = [k.relative[0] + shift(0), k.relative[1] + shift(1)];
                relative.iter().all(|x| x.is_finite()).then_some(Reckoning {
                    t: obs.t,
                    relative,
                    uav_air,
                    ..k
                })
            }
            (None, other) => other,
        };
    }
}

impl Controller for Guarded {
    fn name(&self) -> &'static str {
        self.inner.name()
    }

    fn step(&mut self, obs: &Observation) -> Result<Step, ObservationError> {
        let p = &self.params;
        obs.validate(p.camera.width_px, p.camera.height_px)?;
        let mut step = self.inner.step(obs)?;
        let wind = self.wind.observe(obs);
        let estimate = self.tracker.observe_in_wind(obs, wind.map(|w| w.wind));
        self.reckon(obs, estimate.as_ref());
        let g = &self.params.guard;
        let limit = self.params.perception.range_limit_m;
        if let (true, Some(k)) = (g.enabled, self.reckoning) {
            let range = k.relative[0].hypot(k.relative[1]);
            let seen_inside =
                estimate.is_some_and(|e| e.since_fix_s <= 0.0 && e.relative[0].hypot(e.relative[1]) < limit);
            if !self.returning && range > g.range_share * limit {
                self.returning = true;
            } else if self.returning && (range < g.release_share * limit || seen_inside) {
                // The inner controller has just stepped from the last
                // return command (primed below on every return step), so
                // its own state is already the one in force.
                self.returning = false;
            }
            if self.returning {
                let started = std::time::Instant::now();
                let pr = &self.params;
                let psi_d = collision_heading(k.relative, k.air_velocity, obs.airspeed);
                let wanted = g.heading_gain * wrap_pi(psi_d - obs.attitude.yaw);
                let yaw_rate = enforce_yaw_limits(wanted, self.previous, pr.uav.yaw_rate_max, pr.uav.yaw_rate_step_max);
                let (pan_rate, tilt_rate) = match obs.pixel {
                    Some(px) => {
                        gimbal::pan_tilt_rates(px, pr.camera.focal_px, obs.gimbal, yaw_rate, pr.mpc.dt_s, &pr.gimbal)
                    }
                    None => {
                        let los = [k.relative[0], k.relative[1], -obs.altitude];
                        gimbal::point(los, obs.attitude, obs.gimbal, yaw_rate, pr.mpc.dt_s, &pr.gimbal)
                    }
                };
                let seen = step.ideal_pixel.zip(step.perception);
                step = Step::closed_form(
                    Command {
                        yaw_rate,
                        pan_rate,
                        tilt_rate,
                    },
                    Mode::Return,
                    seen,
                    started,
                );
                self.inner.prime(yaw_rate);
            }
        }
        self.previous = step.command.yaw_rate;
        Ok(step)
    }

    fn reset(&mut self) {
        self.inner.reset();
        self.tracker.reset();
        self.wind.reset();
        self.reckoning = None;
        self.returning = false;
        self.previous = 0.0;
    }

    fn set_params(&mut self, params: &Params) {
        self.params = params.clone();
        self.inner.set_params(params);
        self.tracker.set_params(&params.estimator, params.camera.focal_px);
        self.wind.set_params(&params.wind);
    }

    fn prime(&mut self, previous_yaw_rate: f64) {
        self.inner.prime(previous_yaw_rate);
        let u_max = self.params.uav.yaw_rate_max;
        self.previous = if previous_yaw_rate.is_finite() {
            previous_yaw_rate.clamp(-u_max, u_max)
        } else {
            0.0
        };
    }

    fn target_estimate(&self) -> Option<TargetEstimate> {
        self.inner.target_estimate()
    }

    fn wind_estimate(&self) -> Option<WindEstimate> {
        self.inner.wind_estimate().or_else(|| self.wind.estimate())
    }

    fn share_estimate(&mut self, shared: Option<TargetEstimate>) {
        self.inner.share_estimate(shared);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_collision_course_closes_through_the_air() {
        // Still target through still air: straight at it.
        let h = collision_heading([0.0, 100.0], [0.0, 0.0], 16.0);
        assert!((h - std::f64::consts::FRAC_PI_2).abs() < 1e-12);
        // A target moving east at 8 m/s relative to the air, 100 m north:
        // lead it so that the relative velocity points north.
        let h = collision_heading([0.0, 100.0], [8.0, 0.0], 16.0);
        assert!((16.0 * h.cos() - 8.0).abs() < 1e-9 && h.sin() > 0.0, "{h}");
        // Too fast to close across: straight at it.
        let h = collision_heading([0.0, 100.0], [20.0, 0.0], 16.0);
        assert!((h - std::f64::consts::FRAC_PI_2).abs() < 1e-12);
    }
}
