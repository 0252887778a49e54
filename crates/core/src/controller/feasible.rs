//! What an airframe can orbit: the kinematic bound between the aircraft's
//! airspeed and turn-rate limit, the orbit's radius, the target's speed
//! through the air mass and the wind, and the check of a parameter file
//! against it (`keepsight params --check FILE`).
//!
//! A circle of radius `r` about a point moving at `v` through the air
//! (`v = |v_T - w|`) flown at airspeed `V` needs a turn rate of up to
//! `(V + v)^2 / (V r)`, reached where the aircraft flies against the
//! target's motion (`docs/MODEL.md`, "Feasibility through the air", derives
//! it). With the limit `u_max` (Eq. 12) that gives, in both directions,
//!
//! ```text
//! r_min(v) = (V + v)^2 / (V u_max)          the tightest orbit that keeps up
//! v_max(r) = sqrt(V r u_max) - V            the fastest target an orbit of r holds
//! ```
//!
//! and a wind `w` of unknown direction takes up to `|w|` of `v_max` (the
//! target's speed through the air is at most `|v_T| + |w|`). This module
//! owns the bound and the findings drawn from it; it does not fly anything
//! and knows nothing of the solver. `controller::escort` starts on the same
//! bound.

use crate::config::Params;
use serde::Serialize;

/// The radius of the tightest orbit (metres) that keeps up with a target
/// moving at `air_speed` (m/s) relative to the air mass, for a UAV at
/// `airspeed` (m/s) turning at most `u_max` (rad/s):
/// `(V_t + |v|)^2 / (V_t u_max)`.
pub fn tightest_orbit_m(air_speed: f64, airspeed: f64, u_max: f64) -> f64 {
    let v = airspeed.max(1e-6);
    (v + air_speed.max(0.0)).powi(2) / (v * u_max.max(1e-6))
}

/// The fastest target (m/s through the air mass) an orbit of `radius_m`
/// keeps up with, for a UAV at `airspeed` (m/s) turning at most `u_max`
/// (rad/s): `sqrt(V r u_max) - V`, and `0` when even a still target's
/// circle is tighter than the turn radius `V / u_max`. The inverse of
/// [`tightest_orbit_m`].
pub fn fastest_target_mps(radius_m: f64, airspeed: f64, u_max: f64) -> f64 {
    let v = airspeed.max(0.0);
    ((v * radius_m.max(0.0) * u_max.max(0.0)).sqrt() - v).max(0.0)
}

/// One orbit radius of the check and what it holds.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct OrbitRow {
    /// Which radius: `R_d`, `R_M - dR` or `R_M`.
    pub name: &'static str,
    /// The radius, metres.
    pub radius_m: f64,
    /// The fastest target over the ground it holds in still air, m/s.
    pub still_air_mps: f64,
    /// The fastest target over the ground it holds in the check's wind
    /// (any direction), m/s.
    pub windy_mps: f64,
}

/// How bad a finding is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Severity {
    /// The setting cannot work for any target.
    Error,
    /// The setting works for some targets and fails for others it need not.
    Warning,
}

/// One thing the check found, naming the parameter to change.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Finding {
    /// Error or warning.
    pub severity: Severity,
    /// The parameter (`section.name`) the finding is about.
    pub parameter: &'static str,
    /// What is wrong, with the figures that show it.
    pub message: String,
}

/// The check of one parameter set against the bound.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Feasibility {
    /// Airspeed `V_t`, m/s.
    pub airspeed_mps: f64,
    /// The yaw-rate limit `u_max`, rad/s.
    pub yaw_rate_max: f64,
    /// The wind the `windy_mps` figures assume, m/s.
    pub wind_mps: f64,
    /// The turn radius `V_t / u_max`, metres: the tightest circle at all.
    pub turn_radius_m: f64,
    /// The orbits at `R_d`, `R_M - dR` and `R_M`.
    pub orbits: Vec<OrbitRow>,
    /// The target speed through the air at which `proposed+est` hands over
    /// to the escort (`R_min = escort.enter_orbit_share R_M`), m/s, when the
    /// escort is on.
    pub escort_start_mps: Option<f64>,
    /// What does not work, worst first.
    pub findings: Vec<Finding>,
}

impl Feasibility {
    /// Whether any finding is an [`Severity::Error`].
    pub fn has_errors(&self) -> bool {
        self.findings.iter().any(|f| f.severity == Severity::Error)
    }
}

/// Refuse parameters with which no orbit can be flown at all (an
/// [`Severity::Error`] of [`check`] in still air): the operator's change
/// that would leave the aircraft nothing to fly is refused, naming the
/// parameter and the figures, as a file is by `keepsight params --check`.
///
/// # Errors
/// The first error finding, as `parameter: message`.
pub fn flyable(params: &Params) -> Result<(), String> {
    match check(params, 0.0)
        .findings
        .into_iter()
        .find(|f| f.severity == Severity::Error)
    {
        Some(f) => Err(format!("{}: {}", f.parameter, f.message)),
        None => Ok(()),
    }
}

/// Check `params` against the bound, the `windy` figures for a wind of
/// `wind_mps` (m/s, any direction).
pub fn check(params: &Params, wind_mps: f64) -> Feasibility {
    let v = params.uav.airspeed_mps;
    let u = params.uav.yaw_rate_max;
    let wind = wind_mps.max(0.0);
    let p = &params.perception;
    let usable = p.range_limit_m - p.range_margin_m;
    let row = |name, radius_m: f64| {
        let still = fastest_target_mps(radius_m, v, u);
        OrbitRow {
            name,
            radius_m,
            still_air_mps: still,
            windy_mps: (still - wind).max(0.0),
        }
    };
    let orbits = vec![
        row("R_d", p.desired_radius_m),
        row("R_M - dR", usable),
        row("R_M", p.range_limit_m),
    ];
    let e = &params.escort;
    let escort_start_mps = e
        .enabled
        .then(|| fastest_target_mps(e.enter_orbit_share * p.range_limit_m, v, u));
    let turn_radius_m = v / u;
    let mut out = Feasibility {
        airspeed_mps: v,
        yaw_rate_max: u,
        wind_mps: wind,
        turn_radius_m,
        orbits,
        escort_start_mps,
        findings: Vec::new(),
    };
    out.findings = findings(params, &out);
    out
}

/// Two speeds closer than this (m/s) are the same for the findings: the
/// estimator's 1-sigma on a settled target's speed is of this order.
const SPEED_TOLERANCE_MPS: f64 = 0.5;

/// The findings of [`check`], errors first.
fn findings(params: &Params, f: &Feasibility) -> Vec<Finding> {
    let p = &params.perception;
    let usable = p.range_limit_m - p.range_margin_m;
    let mut out = Vec::new();
    if f.wind_mps >= f.airspeed_mps {
        out.push(Finding {
            severity: Severity::Error,
            parameter: "uav.airspeed_mps",
            message: format!(
                "a {:.1} m/s wind is not slower than the airspeed {:.1} m/s: nothing can be held downwind of it",
                f.wind_mps, f.airspeed_mps
            ),
        });
    }
    if usable < f.turn_radius_m {
        out.push(Finding {
            severity: Severity::Error,
            parameter: "perception.range_limit_m",
            message: format!(
                "R_M - dR = {usable:.1} m is inside the turn radius V_t / u_max = {:.1} m: no orbit fits inside the \
                 perception range, even about a still target",
                f.turn_radius_m
            ),
        });
    }
    let at_usable = f.orbits[1].still_air_mps;
    if let Some(start) = f.escort_start_mps {
        if start > at_usable + SPEED_TOLERANCE_MPS {
            // No orbit inside the margin keeps up from `at_usable` on, and
            // the escort starts only at `start`.
            out.push(Finding {
                severity: Severity::Warning,
                parameter: "escort.enter_orbit_share",
                message: format!(
                    "no orbit inside R_M - dR = {usable:.1} m keeps up with a target faster than {at_usable:.1} m/s, \
                     but the escort starts only at {start:.1} m/s: a target between the two falls behind every lap"
                ),
            });
        } else if start + SPEED_TOLERANCE_MPS < at_usable {
            out.push(Finding {
                severity: Severity::Warning,
                parameter: "escort.enter_orbit_share",
                message: format!(
                    "the escort takes over at {start:.1} m/s although an orbit at R_M - dR = {usable:.1} m keeps up \
                     with targets up to {at_usable:.1} m/s"
                ),
            });
        }
    }
    let e = &params.escort;
    let standoff = params.escort_geometry().standoff_m;
    if e.enabled && standoff < f.turn_radius_m {
        out.push(Finding {
            severity: Severity::Warning,
            parameter: if e.standoff_m.is_some() {
                "escort.standoff_m"
            } else {
                "escort.standoff_share"
            },
            message: format!(
                "the escort's station {standoff:.1} m behind the target is inside the turn radius {:.1} m: its weave \
                 cannot turn about it and overshoots it every reversal",
                f.turn_radius_m
            ),
        });
    }
    out
}

/// The check as text: the orbits table, the escort's start and the
/// findings, one per line.
pub fn render(f: &Feasibility) -> String {
    let mut s = format!(
        "airspeed {:.1} m/s, u_max {:.3} rad/s: turn radius {:.1} m\n\
         fastest target held (m/s over the ground; orbit r needs (V + v)^2 / (V r) <= u_max):\n\
         {:<10} {:>9} {:>10} {:>14}\n",
        f.airspeed_mps,
        f.yaw_rate_max,
        f.turn_radius_m,
        "orbit",
        "radius m",
        "still air",
        format!("wind {:.1} m/s", f.wind_mps),
    );
    for o in &f.orbits {
        s.push_str(&format!(
            "{:<10} {:>9.1} {:>10.1} {:>14.1}\n",
            o.name, o.radius_m, o.still_air_mps, o.windy_mps
        ));
    }
    match f.escort_start_mps {
        Some(v) => s.push_str(&format!("escort starts at {v:.1} m/s through the air\n")),
        None => s.push_str("escort off\n"),
    }
    for finding in &f.findings {
        let tag = match finding.severity {
            Severity::Error => "error",
            Severity::Warning => "warning",
        };
        s.push_str(&format!("{tag}: {}: {}\n", finding.parameter, finding.message));
    }
    if f.findings.is_empty() {
        s.push_str("ok: no finding\n");
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The bound against a numerical orbit: a circle of radius `r` about a
    /// point moving at `v` along x, flown at airspeed `V`, sampled at fine
    /// steps of its relative phase; the heading's rate, differenced, peaks
    /// at `(V + v)^2 / (V r)` (relative tolerance 1e-3, the differencing's).
    #[test]
    fn peak_turn_rate_of_a_moving_circle_matches_the_bound() {
        for &(airspeed, v, r) in &[
            (16.0, 0.0, 70.0),
            (16.0, 7.0, 70.0),
            (25.7, 7.0, 139.0),
            (16.0, 11.0, 100.0),
        ] {
            let n = 200_000;
            let mut peak: f64 = 0.0;
            let mut last: Option<(f64, f64)> = None; // (time, heading)
            let mut t = 0.0;
            for k in 0..=n {
                let theta = std::f64::consts::TAU * k as f64 / n as f64;
                // Relative speed along the circle that makes the ground speed V.
                let (sin, cos) = theta.sin_cos();
                let s: f64 = v * sin + (airspeed * airspeed - v * v * cos * cos).sqrt();
                let ground = [v - s * sin, s * cos];
                let heading = ground[1].atan2(ground[0]);
                if let Some((t0, h0)) = last {
                    let dt = (std::f64::consts::TAU / n as f64) * r / s;
                    t = t0 + dt;
                    let rate = crate::geometry::wrap_pi(heading - h0) / dt;
                    peak = peak.max(rate.abs());
                }
                last = Some((t, heading));
            }
            let bound = (airspeed + v).powi(2) / (airspeed * r);
            assert!(
                (peak - bound).abs() <= 1e-3 * bound,
                "V {airspeed} v {v} r {r}: peak {peak} vs bound {bound}"
            );
        }
    }

    #[test]
    fn fastest_target_inverts_the_tightest_orbit() {
        for &(v, airspeed, u) in &[(0.0, 16.0, 0.5), (7.0, 25.7, 0.3), (11.0, 16.0, 0.5)] {
            let r = tightest_orbit_m(v, airspeed, u);
            assert!((fastest_target_mps(r, airspeed, u) - v).abs() < 1e-9);
        }
        // Inside the turn radius nothing is held, not even a still target.
        assert_eq!(fastest_target_mps(20.0, 16.0, 0.5), 0.0);
    }

    /// A J3Cub with the settings a user would pick (25.7 m/s, 0.3 rad/s,
    /// R_M 160, R_d 115, escort on): the orbit at R_d holds 4.1 m/s, one at
    /// R_M - dR = 148 m holds 8.1 m/s, yet the escort starts at 7.1 m/s.
    /// Its station, 0.6 R_M = 96 m, clears the 85.7 m turn radius; the 60 m
    /// a fixed-metre setting gives every airframe would not.
    #[test]
    fn a_j3cub_with_its_users_settings_gets_its_two_warnings() {
        let mut p = Params::default();
        p.uav.airspeed_mps = 25.7;
        p.uav.altitude_m = 80.0;
        p.uav.yaw_rate_max = 0.3;
        p.perception.range_limit_m = 160.0;
        p.perception.desired_radius_m = 115.0;
        let f = check(&p, 5.0);
        assert!((f.turn_radius_m - 85.667).abs() < 0.01);
        assert!((f.orbits[0].still_air_mps - 4.077).abs() < 0.01, "{:?}", f.orbits);
        assert!((f.orbits[0].windy_mps - 0.0).abs() < 1e-12);
        let start = f.escort_start_mps.unwrap_or(f64::NAN);
        assert!((start - 7.06).abs() < 0.01, "{start}");
        let params: Vec<_> = f.findings.iter().map(|x| x.parameter).collect();
        assert!((f.orbits[1].still_air_mps - 8.08).abs() < 0.01, "{:?}", f.orbits);
        assert_eq!(params, ["escort.enter_orbit_share"]);
        assert!((p.escort_geometry().standoff_m - 96.0).abs() < 1e-9);
        p.escort.standoff_m = Some(60.0);
        let f = check(&p, 5.0);
        let params: Vec<_> = f.findings.iter().map(|x| x.parameter).collect();
        assert_eq!(params, ["escort.enter_orbit_share", "escort.standoff_m"]);
        assert!(!f.has_errors());
        assert!(render(&f).contains("warning: escort.standoff_m"));
    }

    #[test]
    fn parameters_no_orbit_can_fly_are_refused_by_name() {
        let mut p = Params::default();
        assert_eq!(flyable(&p), Ok(()));
        // R_M - dR = 100 - 70 = 30 m inside the 32 m turn radius.
        p.perception.range_margin_m = 70.0;
        p.validate().unwrap();
        let e = flyable(&p).unwrap_err();
        assert!(e.starts_with("perception.range_limit_m: R_M - dR = 30.0 m"), "{e}");
    }

    #[test]
    fn the_defaults_have_no_finding_and_an_impossible_range_is_an_error() {
        let f = check(&Params::default(), 5.0);
        assert!(f.findings.is_empty(), "{:?}", f.findings);
        let mut p = Params::default();
        p.perception.range_limit_m = 40.0;
        p.perception.desired_radius_m = 35.0;
        let f = check(&p, 0.0);
        assert!(f.has_errors());
        assert_eq!(f.findings[0].parameter, "perception.range_limit_m");
        assert!(check(&Params::default(), 16.0).has_errors());
        // An escort that starts late leaves a gap no orbit covers.
        let mut p = Params::default();
        p.escort.enter_orbit_share = 0.99;
        p.escort.exit_orbit_share = 0.95;
        let f = check(&p, 0.0);
        assert_eq!(f.findings.len(), 1, "{:?}", f.findings);
        assert!(
            f.findings[0].message.contains("falls behind every lap"),
            "{:?}",
            f.findings
        );
    }
}
