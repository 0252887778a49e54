//! The station's picture of the air mass: where the wind comes from, in the
//! three cases a vehicle may offer.
//!
//! The UAV flies at `V_t` through the air along its heading `psi`; its
//! ground velocity is `v_g = V_t (cos psi, sin psi) + w`. The relative
//! geometry of the image depends only on the target's velocity RELATIVE TO
//! THE AIR MASS, `v_T - w` (`docs/MODEL.md`, "Wind"). What the station can
//! know of `w`:
//!
//! - (a) the autopilot sends its own wind estimate in `state`
//!   ([`WindSource::Autopilot`]): taken as it comes, with the configured
//!   1-sigma `wind.autopilot_std_mps`;
//! - (b) only the ground velocity is known (GNSS/INS in `state`,
//!   [`WindSource::GroundVelocity`]): each sample gives `v_g - V_t e_psi`,
//!   averaged by a first-order filter of time constant `wind.time_s` (3 s:
//!   it follows the gusts the UAV flies in, which the prediction needs, and
//!   smooths the airspeed and ground-velocity noise); the heading's bias `b`
//!   biases it by `V_t b` (0.28 m/s for 1 deg at 16 m/s);
//! - (c) neither: `w` is not observable from the image, the airspeed and the
//!   attitude; only `v_T - w` is, and that is what the prediction needs.
//!   [`WindEstimator::observe`] returns `None`.
//!
//! PBVS has GPS and may also difference GPS positions
//! ([`WindEstimator::observe_gps`], [`WindSource::Gps`]): over each span of
//! at least `wind.gps_span_s` the GPS displacement minus the air
//! displacement `sum V_t e_psi dt` is `w` times the span, exactly in a
//! steady wind, even while turning.
//!
//! Pure arithmetic: no I/O, no clock.

use crate::config::WindParams;
use crate::controller::Observation;

/// Where a wind estimate comes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum WindSource {
    /// The autopilot's own estimate, from `state`.
    Autopilot,
    /// The station's, from the ground velocity in `state`.
    GroundVelocity,
    /// The station's, from differenced GPS positions (PBVS only).
    Gps,
}

impl WindSource {
    /// The name used on the wire and the dashboard.
    pub fn as_str(self) -> &'static str {
        match self {
            WindSource::Autopilot => "autopilot",
            WindSource::GroundVelocity => "ground_velocity",
            WindSource::Gps => "gps",
        }
    }
}

/// The station's wind estimate at one instant.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WindEstimate {
    /// Time of the estimate, seconds on the vehicle's clock.
    pub t: f64,
    /// The air mass's velocity `[east, north]`, ENU m/s (blowing towards).
    pub wind: [f64; 2],
    /// Its 1-sigma per axis, m/s.
    pub std_mps: f64,
    /// Where it comes from.
    pub source: WindSource,
}

/// The air-mass velocity of an observation's UAV: `V_t (cos psi, sin psi)`, ENU m/s.
pub fn air_velocity(obs: &Observation) -> [f64; 2] {
    let (s, c) = obs.attitude.yaw.sin_cos();
    [obs.airspeed * c, obs.airspeed * s]
}

/// Heading minus course (the crab angle, radians in `[-pi, pi)`) of a UAV
/// heading `yaw` at `airspeed`: the course from the measured ground
/// velocity, else from `V_t e + wind`; `None` with neither, or near zero
/// ground speed.
pub fn crab_angle(yaw: f64, airspeed: f64, ground_velocity: Option<[f64; 2]>, wind: Option<[f64; 2]>) -> Option<f64> {
    let (s, c) = yaw.sin_cos();
    let v = ground_velocity.or_else(|| wind.map(|w| [airspeed * c + w[0], airspeed * s + w[1]]))?;
    let speed = v[0].hypot(v[1]);
    if speed.is_nan() || speed <= 0.1 {
        return None;
    }
    let crab = crate::geometry::wrap_pi(yaw - v[1].atan2(v[0]));
    crab.is_finite().then_some(crab)
}

/// The wind estimator of one vehicle.
#[derive(Debug, Clone)]
pub struct WindEstimator {
    params: WindParams,
    last: Option<WindEstimate>,
    /// The last observation's time and air velocity (for the GPS spans).
    prev: Option<(f64, [f64; 2])>,
    /// The GPS anchor of the current span: time, position, and the air
    /// displacement since then.
    anchor: Option<(f64, [f64; 2], [f64; 2])>,
}

impl WindEstimator {
    /// A new estimator with the `[wind]` parameters.
    pub fn new(params: &WindParams) -> Self {
        Self {
            params: params.clone(),
            last: None,
            prev: None,
            anchor: None,
        }
    }

    /// Replace the parameters, keeping the estimate.
    pub fn set_params(&mut self, params: &WindParams) {
        self.params = params.clone();
    }

    /// Forget everything.
    pub fn reset(&mut self) {
        self.last = None;
        self.prev = None;
        self.anchor = None;
    }

    /// The last estimate, without new data.
    pub fn estimate(&self) -> Option<WindEstimate> {
        self.last
    }

    /// Fold one sample `w` of the wind (ENU m/s) at time `t` into the
    /// first-order filter, with 1-sigma `sample_std` (m/s).
    fn fold(&mut self, t: f64, w: [f64; 2], sample_std: f64, source: WindSource) -> WindEstimate {
        let tau = match source {
            WindSource::Gps => self.params.gps_time_s,
            _ => self.params.time_s,
        };
        let est = match self
            .last
            .filter(|e| e.source == source && t >= e.t && t - e.t <= self.params.max_gap_s)
        {
            Some(e) => {
                let k = if tau <= 0.0 {
                    1.0
                } else {
                    1.0 - (-(t - e.t) / tau).exp()
                };
                let wind = [e.wind[0] + k * (w[0] - e.wind[0]), e.wind[1] + k * (w[1] - e.wind[1])];
                // The filter's steady-state 1-sigma for white samples at
                // this rate, never below what it was told.
                let var = (1.0 - k) * (1.0 - k) * e.std_mps * e.std_mps + k * k * sample_std * sample_std;
                WindEstimate {
                    t,
                    wind,
                    std_mps: var.sqrt(),
                    source,
                }
            }
            None => WindEstimate {
                t,
                wind: w,
                std_mps: sample_std,
                source,
            },
        };
        if est.wind.iter().all(|x| x.is_finite()) {
            self.last = Some(est);
        }
        est
    }

    /// Cases (a) and (b) for one validated observation: the autopilot's wind
    /// when `state` carries it, else the ground velocity minus the air
    /// velocity through the filter; `None` in case (c).
    pub fn observe(&mut self, obs: &Observation) -> Option<WindEstimate> {
        let p = &self.params;
        if let Some(w) = obs.wind {
            let std = p.autopilot_std_mps;
            self.last = Some(WindEstimate {
                t: obs.t,
                wind: w,
                std_mps: std,
                source: WindSource::Autopilot,
            });
            return self.last;
        }
        let vg = obs.ground_velocity?;
        let va = air_velocity(obs);
        let std = p.ground_sample_std_mps;
        Some(self.fold(obs.t, [vg[0] - va[0], vg[1] - va[1]], std, WindSource::GroundVelocity))
    }

    /// The wind from differenced GPS positions (`obs.gps_position`), for
    /// PBVS: `None` until the first span of `wind.gps_span_s` has passed,
    /// or without GPS.
    pub fn observe_gps(&mut self, obs: &Observation) -> Option<WindEstimate> {
        let gps = obs.gps_position?;
        let va = air_velocity(obs);
        let p = self.params.clone();
        // The air displacement since the last observation (trapezoid).
        let step = match self.prev {
            Some((t0, v0)) if obs.t > t0 && obs.t - t0 <= p.max_gap_s => {
                let dt = obs.t - t0;
                Some([0.5 * dt * (v0[0] + va[0]), 0.5 * dt * (v0[1] + va[1])])
            }
            _ => None,
        };
        self.prev = Some((obs.t, va));
        let Some(step) = step else {
            self.anchor = Some((obs.t, gps, [0.0, 0.0]));
            return self.last.filter(|e| e.source == WindSource::Gps);
        };
        let Some((t0, g0, mut air)) = self.anchor else {
            self.anchor = Some((obs.t, gps, [0.0, 0.0]));
            return None;
        };
        air[0] += step[0];
        air[1] += step[1];
        let span = obs.t - t0;
        if span < p.gps_span_s {
            self.anchor = Some((t0, g0, air));
            return self.last.filter(|e| e.source == WindSource::Gps);
        }
        let w = [(gps[0] - g0[0] - air[0]) / span, (gps[1] - g0[1] - air[1]) / span];
        self.anchor = Some((obs.t, gps, [0.0, 0.0]));
        // Two GPS fixes of white noise over the span.
        let std = p.gps_position_std_m * std::f64::consts::SQRT_2 / span;
        Some(self.fold(obs.t, w, std, WindSource::Gps))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::{Attitude, GimbalAngles};

    fn obs(t: f64, yaw: f64) -> Observation {
        Observation {
            t,
            pixel: None,
            attitude: Attitude {
                roll: 0.0,
                pitch: 0.0,
                yaw,
            },
            gimbal: GimbalAngles::default(),
            airspeed: 16.0,
            altitude: 50.0,
            gps_position: None,
            ground_velocity: None,
            wind: None,
        }
    }

    #[test]
    fn the_three_cases() {
        let p = WindParams::default();
        let mut e = WindEstimator::new(&p);
        // (c) nothing to go on.
        assert!(e.observe(&obs(0.0, 0.0)).is_none());
        // (b) ground velocity: east at 16 m/s through air moving north at 5.
        let mut o = obs(0.1, 0.0);
        o.ground_velocity = Some([16.0, 5.0]);
        let w = e.observe(&o).unwrap();
        assert_eq!(w.source, WindSource::GroundVelocity);
        assert!((w.wind[0]).abs() < 1e-12 && (w.wind[1] - 5.0).abs() < 1e-12);
        // (a) the autopilot's wins.
        o.wind = Some([1.0, 2.0]);
        let w = e.observe(&o).unwrap();
        assert_eq!((w.source, w.wind), (WindSource::Autopilot, [1.0, 2.0]));
    }

    #[test]
    fn the_crab_angle_is_heading_minus_course() {
        // East at 16 m/s through air moving north at 8: course atan(0.5) left of the heading.
        let c = crab_angle(0.0, 16.0, None, Some([0.0, 8.0])).unwrap();
        assert!((c + 0.5f64.atan()).abs() < 1e-12, "{c}");
        assert_eq!(crab_angle(0.0, 16.0, Some([16.0, 8.0]), None), Some(c));
        assert!(crab_angle(0.0, 16.0, None, None).is_none());
    }

    #[test]
    fn gps_spans_give_the_wind_while_turning() {
        let p = WindParams::default();
        let mut e = WindEstimator::new(&p);
        let wind = [3.0, -4.0];
        let (mut x, mut y, mut yaw) = (0.0, 0.0, 0.0);
        let dt = 0.0625;
        let mut last = None;
        for k in 0..400 {
            let t = f64::from(k) * dt;
            let mut o = obs(t, yaw);
            o.gps_position = Some([x, y]);
            last = e.observe_gps(&o);
            // Turn at 0.3 rad/s; midpoint heading over the step.
            let mid = yaw + 0.15 * dt;
            x += (16.0 * mid.cos() + wind[0]) * dt;
            y += (16.0 * mid.sin() + wind[1]) * dt;
            yaw += 0.3 * dt;
        }
        let w = last.unwrap();
        assert_eq!(w.source, WindSource::Gps);
        // Trapezoid against midpoint integration of the turn: centimetres.
        assert!((w.wind[0] - wind[0]).hypot(w.wind[1] - wind[1]) < 0.05, "{w:?}");
    }
}
