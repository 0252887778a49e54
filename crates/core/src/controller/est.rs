//! `proposed+est`: the paper's switching MPC (Algorithm 1, Eqs. 40-43
//! unchanged) predicting with the target's estimated motion.
//!
//! Per frame: the observation is validated, the [`VelocityEstimator`]
//! predicts and fuses it (relative flat-ground position, no GPS), and the
//! estimated ground velocity, turned into the UAV's heading frame at the
//! frame's capture time, becomes the motion term of the extended prediction
//! model (`docs/MODEL.md`, "Target motion"; `costs::Problem::motion`). The
//! velocity is used only while its 1-sigma is below
//! `estimator.trust_std_mps`; otherwise the solve predicts a still target,
//! exactly as the paper's method does. Everything else, the costs, the
//! switching counter, the warm start, the coasting through dropouts and the
//! pan-tilt law on all but steep detections (below), is the proposed
//! method's own code ([`Mpc`]).
//!
//! In wind the whole picture is the air mass's (`docs/MODEL.md`, "Wind"):
//! the [`WindEstimator`] takes the autopilot's wind from `state` (case (a))
//! or makes one from the ground velocity (case (b)); the estimator then
//! tracks the target over the ground, and the prediction and the escort
//! take its velocity relative to the air, `v_T - w`. With neither (case
//! (c)) the estimator tracks `v_T - w` directly, which is what they need.
//!
//! A target too fast to orbit (the tightest orbit that keeps up with it
//! through the air needs `escort.enter_orbit_share` of `R_M`) hands the yaw
//! rate to the [`Escort`] law, a weaving standoff behind the target on the
//! same estimate, until it falls below `escort.exit_orbit_share` while the
//! orbit sees the target (its ideal-state pixel exists: the target on the
//! UAV's right); a detection the orbit cannot take is flown with the
//! escort law too, since the paper's MPC would fly its lost-target circle
//! with the target on the left (`docs/REPRODUCTION.md`, "What limits it in
//! wind, and what was tried"); the limits of Eqs. 12-13 stay the same, and
//! the MPC is primed with the escort's last command so that it takes over
//! smoothly.
//!
//! A detection seen steeply (more than 0.8 rad, `STEEP_RAD`, below the body's
//! horizontal: the escort's weave and gusty orbits pass the target under a
//! banked wing) is followed by keepsight's look-ahead pan
//! ([`gimbal::follow`], `docs/MODEL.md`, "The look-ahead pan") instead of
//! Eq. 9, in the escort's frames and the MPC's alike; every other frame
//! keeps Eq. 9.
//!
//! With `orbit.adaptive` on (off by default: `config/default.toml` gives
//! the measured figures), the orbit's radius follows the estimate: the
//! tightest orbit that keeps up with the target's speed through the air
//! (`controller::feasible`), kept inside `[R_d, R_M - dR]` and filtered
//! over `orbit.time_s`, replaces `R_d` in the ideal state's `alpha` (Eqs.
//! 17-18) and the lost-target circle.
//!
//! In a team (`team`, `sim::team`) the team's fused estimate, given for one
//! step through `Controller::share_estimate`, stands in for the
//! estimator's own in everything above; the time since the vehicle's own
//! last detection stays its own.
//!
//! This module owns only the coupling of the estimator to the MPC and the
//! escort; it never changes the paper's costs.

use crate::config::Params;
use crate::controller::escort::Escort;
use crate::controller::estimator::{TargetEstimate, VelocityEstimator};
use crate::controller::feasible::tightest_orbit_m;
use crate::controller::mpc::{Mpc, Variant};
use crate::controller::wind::{WindEstimate, WindEstimator};
use crate::controller::{
    Command, Controller, Observation, ObservationError, Step, enforce_yaw_limits, gimbal, perceive,
};
use crate::geometry::{self, Attitude, Pixel};
use crate::model::TargetMotion;
use crate::wire::Mode;
use nalgebra::Vector3;

/// A dropout longer than this (seconds: 4 frames at 16 Hz) points the
/// gimbal at the estimate; a shorter one holds it, as the paper's method
/// does, since the estimate's own bias would move a camera that still has
/// the target in view.
const POINT_AFTER_S: f64 = 0.2;

/// A detection more than this below the body's horizontal (radians, 46 deg)
/// is followed by [`gimbal::follow`] rather than Eq. 9. The paper's orbit
/// sees the target about 35 deg down (`atan(H / R_d)`), less the roll of its
/// turn, so still air never reaches it on the paper's scenarios; the
/// escort's weave and gusty orbits pass the target under the wing. Reduced
/// wind sweep (`docs/REPRODUCTION.md`, "What limits it in wind"), cells
/// below 99 % in the image / above 2 % outside R_M after 10 s: Eq. 9
/// everywhere 27 / 11; this law from 0 (always) 6 / 14, from 0.6 rad
/// 5 / 12, 0.8 rad 6 / 8, 0.9 rad 6 / 10, 1.1 rad 20 / 9.
const STEEP_RAD: f64 = 0.8;

/// How far ahead (seconds) [`ProposedEst::steep_follow`] looks: about half
/// the time the pan's half turn takes at 1.5 rad/s. On the same sweep, at
/// 0.8 rad: 0.7 s 6 / 11 (least share in the image 95.5 %), 1.0 s 6 / 8
/// (97.6 %), 1.3 s 3 / 15 (98.2 %).
const LOOK_AHEAD_S: f64 = 1.0;

/// The `proposed+est` controller of one vehicle.
#[derive(Debug)]
pub struct ProposedEst {
    params: Params,
    mpc: Mpc,
    estimator: VelocityEstimator,
    last: Option<TargetEstimate>,
    escort: Escort,
    wind: WindEstimator,
    last_wind: Option<WindEstimate>,
    /// A team's fused estimate for the next step (`share_estimate`).
    shared: Option<TargetEstimate>,
    /// The configured `R_d` (metres); `params` and the MPC carry the
    /// adapted radius (`ProposedEst::adapt_radius`).
    base_radius: f64,
    /// The capture time of the last adaptation, seconds.
    radius_t: Option<f64>,
}

impl ProposedEst {
    /// A new controller with validated parameters.
    pub fn new(params: &Params) -> Self {
        Self {
            params: params.clone(),
            mpc: Mpc::new(params, Variant::Switching),
            estimator: VelocityEstimator::new(&params.estimator, params.camera.focal_px),
            last: None,
            escort: Escort::new(),
            wind: WindEstimator::new(&params.wind),
            last_wind: None,
            shared: None,
            base_radius: params.perception.desired_radius_m,
            radius_t: None,
        }
    }

    /// The orbit radius `proposed+est` flies now, metres (`R_d` unless
    /// `ProposedEst::adapt_radius` raised it).
    pub fn desired_radius(&self) -> f64 {
        self.mpc.desired_radius()
    }

    /// The radius the orbit should fly for `estimate` at `airspeed` (m/s):
    /// the tightest orbit that keeps up with the target's speed through
    /// the air plus `orbit.speed_margin_mps` (`controller::feasible`), kept
    /// inside `[R_d, R_M - dR]`; `R_d` without a trusted estimate or with
    /// `orbit.adaptive` off.
    pub fn wanted_radius(params: &Params, base_radius: f64, airspeed: f64, estimate: Option<&TargetEstimate>) -> f64 {
        let o = &params.orbit;
        let top = params.perception.range_limit_m - params.perception.range_margin_m;
        match estimate {
            Some(e) if o.adaptive && top > base_radius => {
                let [vx, vy] = e.air_velocity();
                let speed = vx.hypot(vy) + o.speed_margin_mps;
                let r = tightest_orbit_m(speed, airspeed, params.uav.yaw_rate_max);
                if r.is_finite() {
                    r.clamp(base_radius, top)
                } else {
                    base_radius
                }
            }
            _ => base_radius,
        }
    }

    /// Move the orbit radius towards [`ProposedEst::wanted_radius`] through
    /// a first-order filter of `orbit.time_s` (on the capture times, so a
    /// dropout does not jump it), and give it to the MPC.
    fn adapt_radius(&mut self, obs: &Observation, estimate: Option<&TargetEstimate>) {
        if !self.params.orbit.adaptive {
            // `R_d` stays what `set_params` put in force: nothing to do
            // on the frame path.
            return;
        }
        let want = Self::wanted_radius(&self.params, self.base_radius, obs.airspeed, estimate);
        let now = self.params.perception.desired_radius_m;
        let dt = self.radius_t.map_or(0.0, |t| (obs.t - t).clamp(0.0, 1.0));
        self.radius_t = Some(obs.t);
        let r = now + (want - now) * (1.0 - (-dt / self.params.orbit.time_s).exp());
        let r = if r.is_finite() { r } else { self.base_radius };
        self.params.perception.desired_radius_m = r;
        self.mpc.set_desired_radius(r);
    }

    /// The inner MPC (the proposed method's state), e.g. for its last problem.
    pub fn mpc(&self) -> &Mpc {
        &self.mpc
    }

    /// The motion the prediction takes from `estimate` (heading frame, m/s):
    /// the estimate while its velocity's 1-sigma is below
    /// `trust_std_mps`, a still target otherwise.
    pub fn motion_for(params: &Params, estimate: Option<&TargetEstimate>) -> TargetMotion {
        match estimate {
            Some(e) if e.velocity_std().iter().all(|s| *s < params.estimator.trust_std_mps) => e.motion(),
            _ => TargetMotion::default(),
        }
    }

    /// Gimbal rates towards the estimated target (`estimate.relative` on
    /// the ground, `obs.altitude` below), for a frame without a detection.
    fn point_at(obs: &Observation, estimate: &TargetEstimate, yaw_rate: f64, p: &Params) -> (f64, f64) {
        let los = [estimate.relative[0], estimate.relative[1], -obs.altitude];
        gimbal::point(los, obs.attitude, obs.gimbal, yaw_rate, p.mpc.dt_s, &p.gimbal)
    }

    /// keepsight's pan-tilt rates for a detection seen steeply (more than
    /// [`STEEP_RAD`] below the body's horizontal), or `None` for Eq. 9's.
    /// The measured pixel's ray meets the flat ground at the target's
    /// relative position; the estimate's velocity through the air, less the
    /// UAV's own, carries it [`LOOK_AHEAD_S`] ahead, seen from the attitude
    /// the commanded yaw rate gives then (heading turned, coordinated-turn
    /// roll); [`gimbal::follow`] pans towards that bearing and tilts
    /// towards the ray now. So the pan starts its half turn before the
    /// target passes under the banked wing, not after
    /// (`docs/REPRODUCTION.md`, "What limits it in wind, and what was tried").
    fn steep_follow(
        obs: &Observation,
        pixel: Pixel,
        estimate: &TargetEstimate,
        yaw_rate: f64,
        p: &Params,
    ) -> Option<(f64, f64)> {
        let now = geometry::body_from_camera(obs.gimbal) * Vector3::new(pixel.u, pixel.v, p.camera.focal_px);
        if -now.z.atan2(now.x.hypot(now.y)) < STEEP_RAD {
            return None;
        }
        let world = geometry::world_from_body(obs.attitude) * now;
        let ahead = if world.z < -1e-6 {
            let down = obs.altitude / -world.z;
            let [vx, vy] = estimate.air_velocity();
            let (s, c) = obs.attitude.yaw.sin_cos();
            let there = Vector3::new(
                down * world.x + (vx - obs.airspeed * c) * LOOK_AHEAD_S,
                down * world.y + (vy - obs.airspeed * s) * LOOK_AHEAD_S,
                -obs.altitude,
            );
            let then = Attitude {
                roll: geometry::coordinated_roll(yaw_rate, obs.airspeed),
                pitch: obs.attitude.pitch,
                yaw: obs.attitude.yaw + yaw_rate * LOOK_AHEAD_S,
            };
            geometry::world_from_body(then).transpose() * there
        } else {
            now
        };
        Some(gimbal::follow(now, ahead, obs.gimbal, yaw_rate, p.mpc.dt_s, &p.gimbal))
    }

    /// One frame under the escort law: its yaw rate within Eqs. 12-13, the
    /// pan-tilt law of Eq. 9 on a detection (the look-ahead pan on a steep
    /// one; the gimbal points at the estimate without one), and the MPC
    /// primed with the command.
    fn escort_step(&mut self, obs: &Observation, estimate: &TargetEstimate) -> Step {
        let started = std::time::Instant::now();
        let p = &self.params;
        let wanted = self.escort.yaw_rate(estimate, obs.attitude.yaw, obs.airspeed, p);
        let previous = self.mpc.previous();
        let yaw_rate = enforce_yaw_limits(wanted, previous, p.uav.yaw_rate_max, p.uav.yaw_rate_step_max);
        let (pan_rate, tilt_rate) = match obs.pixel {
            Some(pixel) => Self::steep_follow(obs, pixel, estimate, yaw_rate, p).unwrap_or_else(|| {
                gimbal::pan_tilt_rates(pixel, p.camera.focal_px, obs.gimbal, yaw_rate, p.mpc.dt_s, &p.gimbal)
            }),
            None => Self::point_at(obs, estimate, yaw_rate, p),
        };
        let seen = obs.pixel.and_then(|_| perceive(obs, p));
        // The MPC takes over from this command, with a fresh switching
        // counter, when the escort stops.
        self.mpc.reset();
        self.mpc.prime(yaw_rate);
        Step::closed_form(
            Command {
                yaw_rate,
                pan_rate,
                tilt_rate,
            },
            Mode::Escort,
            seen,
            started,
        )
    }
}

impl Controller for ProposedEst {
    fn name(&self) -> &'static str {
        "proposed+est"
    }

    fn step(&mut self, obs: &Observation) -> Result<Step, ObservationError> {
        // Refused observations change nothing, the estimator included.
        obs.validate(self.params.camera.width_px, self.params.camera.height_px)?;
        self.last_wind = self.wind.observe(obs);
        let wind = self.last_wind.map(|w| w.wind);
        let own = self.estimator.observe_in_wind(obs, wind);
        // A team's fused estimate stands in for the own one for this step,
        // in this frame's wind and heading; the time since a fix stays
        // this vehicle's own, so its camera still looks for the target.
        self.last = match self.shared.take() {
            Some(s) => Some(TargetEstimate {
                wind,
                yaw: obs.attitude.yaw,
                since_fix_s: own.map_or(self.params.estimator.max_gap_s, |o| o.since_fix_s),
                ..s
            }),
            None => own,
        };
        let trusted = self.last.filter(|e| {
            e.velocity_std()
                .iter()
                .all(|s| *s < self.params.estimator.trust_std_mps)
        });
        self.adapt_radius(obs, trusted.as_ref());
        // The orbit sees the target when its ideal-state pixel exists (the
        // target on the UAV's right); a detection on the left leaves the
        // paper's MPC nothing to track (it flies its lost-target circle,
        // which keeps the target on the left), so the escort law, which
        // works from the estimate in any geometry, brings it round.
        let orbit_sees = obs.pixel.is_some() && perceive(obs, &self.params).is_some();
        let escorting = self
            .escort
            .update(self.last.as_ref(), obs.airspeed, orbit_sees, &self.params);
        let recover = self.params.escort.enabled && obs.pixel.is_some() && !orbit_sees;
        if let (true, Some(estimate)) = (escorting || recover, trusted) {
            return Ok(self.escort_step(obs, &estimate));
        }
        let motion = Self::motion_for(&self.params, self.last.as_ref());
        self.mpc.set_target_motion(motion);
        let mut step = self.mpc.step(obs)?;
        // A steep detection: keepsight's look-ahead pan, not Eq. 9's.
        if let (Some(pixel), Some(estimate)) = (obs.pixel, trusted)
            && let Some((pan_rate, tilt_rate)) =
                Self::steep_follow(obs, pixel, &estimate, step.command.yaw_rate, &self.params)
        {
            step.command.pan_rate = pan_rate;
            step.command.tilt_rate = tilt_rate;
        }
        // Without a detection the MPC coasts or orbits with the gimbal held;
        // past a few frames the estimate still knows where the target should
        // be, so the camera looks there.
        if let (None, Some(estimate)) = (obs.pixel, self.last.filter(|e| e.since_fix_s > POINT_AFTER_S)) {
            let (pan_rate, tilt_rate) = Self::point_at(obs, &estimate, step.command.yaw_rate, &self.params);
            step.command.pan_rate = pan_rate;
            step.command.tilt_rate = tilt_rate;
        }
        Ok(step)
    }

    fn reset(&mut self) {
        self.mpc.reset();
        self.estimator.reset();
        self.last = None;
        self.escort.reset();
        self.wind.reset();
        self.last_wind = None;
        self.shared = None;
        self.radius_t = None;
        self.params.perception.desired_radius_m = self.base_radius;
        self.mpc.set_desired_radius(self.base_radius);
    }

    fn set_params(&mut self, params: &Params) {
        self.params = params.clone();
        self.base_radius = params.perception.desired_radius_m;
        self.radius_t = None;
        self.mpc.set_params(params);
        self.estimator.set_params(&params.estimator, params.camera.focal_px);
        self.wind.set_params(&params.wind);
    }

    fn prime(&mut self, previous_yaw_rate: f64) {
        self.mpc.prime(previous_yaw_rate);
    }

    fn target_estimate(&self) -> Option<TargetEstimate> {
        self.last
    }

    fn wind_estimate(&self) -> Option<WindEstimate> {
        self.last_wind
    }

    fn share_estimate(&mut self, shared: Option<TargetEstimate>) {
        self.shared = shared;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn moving(vx: f64, vy: f64) -> TargetEstimate {
        TargetEstimate::settled([50.0, 0.0], [vx, vy])
    }

    #[test]
    fn the_orbit_widens_to_keep_up_with_a_fast_target_inside_r_m_less_the_margin() {
        let mut p = Params::default(); // 16 m/s, 0.5 rad/s, R_d 70, R_M 100, dR 12
        p.orbit.adaptive = true;
        let r = |e: Option<&TargetEstimate>| ProposedEst::wanted_radius(&p, 70.0, 16.0, e);
        // A still target, or none trusted: R_d.
        assert_eq!(r(None), 70.0);
        assert_eq!(r(Some(&moving(0.0, 0.0))), 70.0);
        // 4 m/s (+1 to spare): (16 + 5)^2 / 8 = 55 m, inside R_d: R_d.
        assert_eq!(r(Some(&moving(4.0, 0.0))), 70.0);
        // 9 m/s, paper-4.2's target: (16 + 10)^2 / 8 = 84.5 m.
        assert!((r(Some(&moving(0.0, 9.0))) - 84.5).abs() < 1e-9);
        // 12 m/s: wider than R_M - dR = 88 m, which caps it.
        assert_eq!(r(Some(&moving(12.0, 0.0))), 88.0);
        // In wind it is the speed through the air: 5 m/s over the ground
        // into a 4 m/s headwind is 9 m/s through the air.
        let mut headwind = moving(5.0, 0.0);
        headwind.wind = Some([-4.0, 0.0]);
        assert!((r(Some(&headwind)) - 84.5).abs() < 1e-9);
        // Off, the paper's fixed R_d.
        let mut off = p.clone();
        off.orbit.adaptive = false;
        assert_eq!(
            ProposedEst::wanted_radius(&off, 70.0, 16.0, Some(&moving(0.0, 9.0))),
            70.0
        );
    }

    #[test]
    fn the_radius_follows_through_its_filter_and_returns_to_r_d_on_reset() {
        let mut p = Params::default();
        p.orbit.adaptive = true;
        let mut c = ProposedEst::new(&p);
        let obs = |t: f64| Observation {
            t,
            pixel: None,
            attitude: Attitude::default(),
            gimbal: Default::default(),
            airspeed: 16.0,
            altitude: 50.0,
            gps_position: None,
            ground_velocity: None,
            wind: None,
        };
        let fast = moving(0.0, 9.0);
        c.adapt_radius(&obs(0.0), Some(&fast));
        assert_eq!(c.desired_radius(), 70.0, "no time has passed");
        // One time constant (3 s) in 1/16 s steps: 63 % of the way.
        for k in 1..=48 {
            c.adapt_radius(&obs(f64::from(k) / 16.0), Some(&fast));
        }
        let expected = 70.0 + (84.5 - 70.0) * (1.0 - (-1.0_f64).exp());
        assert!((c.desired_radius() - expected).abs() < 1e-6, "{}", c.desired_radius());
        assert_eq!(c.params.perception.desired_radius_m, c.desired_radius());
        // A dropout of 10 s moves it at most one second's worth.
        c.adapt_radius(&obs(13.0), None);
        assert!(c.desired_radius() > 70.0 + 0.5 * (expected - 70.0));
        c.reset();
        assert_eq!(c.desired_radius(), 70.0);
    }
}
