//! Phase spacing of a team's orbits at constant airspeed.
//!
//! The members orbit clockwise (the target on their right, as Algorithm 1
//! flies it), so a member's phase `phi_i = -atan2(y_i - y_T, x_i - x_T)`
//! grows as it goes round. Each member's gap ahead `g_i` (to the next
//! member round, mod `2 pi`) should be `2 pi / N`; its phase error is
//! `e_i = g_i - g_(i-1)`, the gap ahead less the gap behind. A member with
//! more room ahead than behind tightens its orbit (a smaller circle at the
//! same airspeed goes round faster), one crowded from behind widens it:
//!
//! ```text
//! R_d,i* = clamp(R_d - k e_i, R_lo, R_hi)      R_lo = max(radius_min_m, (V + v)^2 / (V u_max))
//! R_d,i  follows R_d,i* at most slew_mps       R_hi = radius_max_m
//! ```
//!
//! with `v` the target's estimated speed through the air, so that the
//! tightest circle of the band keeps up with it within the turn-rate limit
//! (`controller::feasible::tightest_orbit_m`). A band that does not hold
//! `R_d` strictly inside (a target too fast to orbit, or fast through the
//! air in wind) asks for no spacing: every member keeps `R_d`. `docs/MODEL.md`, "Teams: phase spacing", proves the
//! convergence (any `N`: `sum g_i^2` falls while any `e_i` is not zero) and
//! what the law asks of the turn rate. This module owns the law only; the
//! member's MPC flies the radius through `alpha = atan(H / R_d,i)`.

use crate::controller::feasible::tightest_orbit_m;
use std::f64::consts::TAU;

/// The phase law's parameters.
#[derive(Debug, Clone, PartialEq)]
pub struct PhaseParams {
    /// Gain `k`, metres of radius per radian of phase error.
    pub gain_m_per_rad: f64,
    /// The band's floor before the target's speed raises it, metres.
    pub radius_min_m: f64,
    /// The band's ceiling, metres (below `R_M` less the range margin).
    pub radius_max_m: f64,
    /// The fastest change of a member's radius, m/s.
    pub slew_mps: f64,
}

impl Default for PhaseParams {
    /// The values `docs/MODEL.md` measures, for the default airframe
    /// (`V_t` 16 m/s, `u_max` 0.5 rad/s, `R_d` 70 m, `R_M` 100 m).
    fn default() -> Self {
        Self {
            gain_m_per_rad: 12.0,
            radius_min_m: 50.0,
            radius_max_m: 85.0,
            slew_mps: 2.0,
        }
    }
}

/// Why the phase parameters are refused.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PhaseError {
    /// A parameter is out of its range.
    #[error("team phase parameter `{field}` = {value}: {reason}")]
    Invalid {
        /// The parameter.
        field: &'static str,
        /// Its value.
        value: f64,
        /// What it must be.
        reason: &'static str,
    },
}

impl PhaseParams {
    /// Check the parameters against the airframe's `params`: a positive
    /// gain and slew, a band inside `[V_t / u_max, R_M - margin]` that holds
    /// `R_d`, and a slew whose turn-rate change `V_t slew / R_lo^2` is within
    /// `yaw_rate_step_max` per control period (Eq. 13).
    ///
    /// # Errors
    /// The first parameter out of its range.
    pub fn check(&self, params: &crate::config::Params) -> Result<(), PhaseError> {
        let bad = |field, value, reason| Err(PhaseError::Invalid { field, value, reason });
        let v = params.uav.airspeed_mps;
        let u_max = params.uav.yaw_rate_max;
        let r_d = params.perception.desired_radius_m;
        let ceiling = params.perception.range_limit_m - params.perception.range_margin_m;
        if !(self.gain_m_per_rad.is_finite() && self.gain_m_per_rad > 0.0) {
            return bad("gain_m_per_rad", self.gain_m_per_rad, "must be positive");
        }
        if !(self.radius_min_m >= v / u_max && self.radius_min_m <= r_d) {
            return bad("radius_min_m", self.radius_min_m, "must be in [V_t / u_max, R_d]");
        }
        if !(self.radius_max_m >= r_d && self.radius_max_m <= ceiling) {
            return bad(
                "radius_max_m",
                self.radius_max_m,
                "must be in [R_d, R_M - range_margin]",
            );
        }
        let step = v * self.slew_mps / (self.radius_min_m * self.radius_min_m) * params.mpc.dt_s;
        if !(self.slew_mps > 0.0 && step <= params.uav.yaw_rate_step_max) {
            return bad(
                "slew_mps",
                self.slew_mps,
                "must be positive with V_t slew / R_lo^2 dt within yaw_rate_step_max",
            );
        }
        Ok(())
    }

    /// The band `[R_lo, R_hi]` (metres) for a target moving at `air_speed`
    /// (m/s through the air) and a UAV at `airspeed` turning at most
    /// `u_max`; `None` when it closes.
    pub fn band(&self, air_speed: f64, airspeed: f64, u_max: f64) -> Option<(f64, f64)> {
        let lo = self.radius_min_m.max(tightest_orbit_m(air_speed, airspeed, u_max));
        (lo <= self.radius_max_m).then_some((lo, self.radius_max_m))
    }
}

/// The phase of a member at `position` round a target at `target` (ENU
/// metres): `-atan2`, growing along the clockwise orbit, radians.
pub fn phase(target: [f64; 2], position: [f64; 2]) -> f64 {
    -(position[1] - target[1]).atan2(position[0] - target[0])
}

/// Steps of the orbit-time integral in [`time_phase`].
const TIME_STEPS: usize = 72;

/// The relative speed (m/s) along a clockwise circle round a target moving
/// at `air_velocity` (ENU m/s through the air) at progress `phi` (radians,
/// [`phase`]), for a UAV at `airspeed`: the `s >= 0` with
/// `|v_a + s t| = V_t`, `t` the circle's tangent; `None` when no such `s`
/// exists (a target as fast as the UAV).
fn orbit_speed(phi: f64, air_velocity: [f64; 2], airspeed: f64) -> Option<f64> {
    // Position angle theta = -phi; clockwise tangent (sin theta, -cos theta).
    let (s, c) = (-phi).sin_cos();
    let along = air_velocity[0] * s - air_velocity[1] * c;
    let vv = air_velocity[0].powi(2) + air_velocity[1].powi(2);
    let disc = airspeed * airspeed - vv + along * along;
    let speed = -along + disc.max(0.0).sqrt();
    (disc >= 0.0 && speed > 1e-3).then_some(speed)
}

/// The orbit-time phase of progress `phi` (radians) round a target moving
/// at `air_velocity` through the air, for a UAV at `airspeed`: `2 pi` times
/// the share of a steady orbit's period spent from progress 0 to `phi`
/// (the period of a circle of radius `R` is `R` times the integral of
/// `1 / s(phi)`, so the share does not depend on `R`). It grows at the
/// constant `2 pi / T` on a steady orbit, where the angle does not: round a
/// moving target the UAV goes round slower against the target's motion.
/// For a still target it is `phi` itself; `None` when `orbit_speed` has no
/// solution somewhere.
pub fn time_phase(phi: f64, air_velocity: [f64; 2], airspeed: f64) -> Option<f64> {
    if air_velocity[0] == 0.0 && air_velocity[1] == 0.0 {
        return Some(phi.rem_euclid(TAU));
    }
    let phi = phi.rem_euclid(TAU);
    let h = TAU / TIME_STEPS as f64;
    let mut total = 0.0;
    let mut upto = 0.0;
    // The midpoint rule over the whole turn, and over the part up to phi.
    for k in 0..TIME_STEPS {
        let a = k as f64 * h;
        let w = 1.0 / orbit_speed(a + 0.5 * h, air_velocity, airspeed)?;
        total += w * h;
        if a + h <= phi {
            upto += w * h;
        } else if a < phi {
            upto += w * (phi - a);
        }
    }
    Some(TAU * upto / total)
}

/// Each member's gap ahead (radians in `[0, 2 pi)`) to the next member
/// round in phase, for phases in any order; ties go by index. One member
/// has the whole circle ahead.
pub fn gaps_ahead(phases: &[f64]) -> Vec<f64> {
    let n = phases.len();
    let mut order: Vec<usize> = (0..n).collect();
    let key = |i: usize| phases[i].rem_euclid(TAU);
    order.sort_by(|&a, &b| key(a).total_cmp(&key(b)).then(a.cmp(&b)));
    let mut gaps = vec![TAU; n];
    if n < 2 {
        return gaps;
    }
    for (k, &i) in order.iter().enumerate() {
        let next = order[(k + 1) % n];
        let mut g = key(next) - key(i);
        if k + 1 == n {
            g += TAU;
        }
        gaps[i] = g;
    }
    gaps
}

/// Each member's phase error `e_i = g_i - g_(i-1)`, radians: the gap ahead
/// less the gap behind (zero for a lone member).
pub fn phase_errors(phases: &[f64]) -> Vec<f64> {
    let gaps = gaps_ahead(phases);
    let n = phases.len();
    if n < 2 {
        return vec![0.0; n];
    }
    let mut order: Vec<usize> = (0..n).collect();
    let key = |i: usize| phases[i].rem_euclid(TAU);
    order.sort_by(|&a, &b| key(a).total_cmp(&key(b)).then(a.cmp(&b)));
    let mut errors = vec![0.0; n];
    for (k, &i) in order.iter().enumerate() {
        let behind = order[(k + n - 1) % n];
        errors[i] = gaps[i] - gaps[behind];
    }
    errors
}

/// The team's spacing error: RMS over the members of `g_i - 2 pi / N`,
/// radians.
pub fn spacing_rms(phases: &[f64]) -> f64 {
    let n = phases.len();
    if n < 2 {
        return 0.0;
    }
    let want = TAU / n as f64;
    let sum: f64 = gaps_ahead(phases).iter().map(|g| (g - want).powi(2)).sum();
    (sum / n as f64).sqrt()
}

/// The team's spacing error in orbit time: [`spacing_rms`] of the
/// members' [`time_phase`]s round `target` (ENU metres) for members at
/// `positions`, the target moving at `air_velocity` through the air and the
/// UAVs at `airspeed`, radians. `None` when the orbit-time phase has no
/// solution.
pub fn time_spacing_rms(
    target: [f64; 2],
    positions: &[[f64; 2]],
    air_velocity: [f64; 2],
    airspeed: f64,
) -> Option<f64> {
    let phases: Option<Vec<f64>> = positions
        .iter()
        .map(|p| time_phase(phase(target, *p), air_velocity, airspeed))
        .collect();
    Some(spacing_rms(&phases?))
}

/// The slewed radii of a team, one per member.
#[derive(Debug, Clone)]
pub struct Spacer {
    params: PhaseParams,
    desired_m: f64,
    radii: Vec<f64>,
    t: Option<f64>,
}

impl Spacer {
    /// `n` members, all starting at `desired_m` (`R_d`, metres).
    pub fn new(params: PhaseParams, desired_m: f64, n: usize) -> Self {
        Self {
            params,
            desired_m,
            radii: vec![desired_m; n],
            t: None,
        }
    }

    /// The radii (metres) at `t` (seconds) for members at `positions` (ENU
    /// metres; `None` for a member out of the team: it gets `R_d` and the
    /// others close ranks) round a target at `target` (`None`: no
    /// estimate, every member `R_d`) moving at `air_velocity` (ENU m/s
    /// through the air), their phases in orbit time ([`time_phase`]), each
    /// radius within the band and at most `slew_mps` from its last.
    pub fn radii(
        &mut self,
        t: f64,
        target: Option<[f64; 2]>,
        air_velocity: [f64; 2],
        positions: &[Option<[f64; 2]>],
        airspeed: f64,
        u_max: f64,
    ) -> &[f64] {
        let dt = self.t.map_or(0.0, |t0| (t - t0).max(0.0));
        self.t = Some(t);
        let wanted = self.wanted(target, air_velocity, positions, airspeed, u_max);
        let step = self.params.slew_mps * dt;
        for (r, w) in self.radii.iter_mut().zip(wanted) {
            *r += (w - *r).clamp(-step, step);
        }
        &self.radii
    }

    /// The unslewed radii `R_d,i*` of the module docs.
    fn wanted(
        &self,
        target: Option<[f64; 2]>,
        air_velocity: [f64; 2],
        positions: &[Option<[f64; 2]>],
        airspeed: f64,
        u_max: f64,
    ) -> Vec<f64> {
        let mut out = vec![self.desired_m; self.radii.len()];
        let band = self
            .params
            .band(air_velocity[0].hypot(air_velocity[1]), airspeed, u_max);
        let (Some(target), Some((lo, hi))) = (target, band) else {
            return out;
        };
        let ids: Vec<usize> = (0..positions.len()).filter(|&i| positions[i].is_some()).collect();
        let phases: Option<Vec<f64>> = ids
            .iter()
            .filter_map(|&i| positions[i].map(|p| time_phase(phase(target, p), air_velocity, airspeed)))
            .collect();
        let Some(phases) = phases else {
            return out;
        };
        // A band that does not hold R_d (a fast target through the air, in
        // wind) would push every member out towards R_M: no spacing then.
        if !(lo < self.desired_m && self.desired_m < hi) {
            return out;
        }
        for (&i, e) in ids.iter().zip(phase_errors(&phases)) {
            if i < out.len() {
                out[i] = (self.desired_m - self.params.gain_m_per_rad * e).clamp(lo, hi);
            }
        }
        out
    }
}

#[cfg(test)]
mod tests;
