//! Wind in the truth simulator: a mean wind that may veer and strengthen
//! linearly over a run, plus Dryden turbulence (MIL-F-8785C, low-altitude
//! form), deterministic per seed.
//!
//! The air mass moves at `w(t)` (ENU m/s, the direction it blows TOWARDS);
//! the UAV's ground velocity is `V_t (cos psi, sin psi) + w(t)`.
//!
//! - Mean: `speed(t) = speed_mps + strengthen_mps t / T`, blowing from the
//!   compass bearing `from_deg + veer_deg t / T` (degrees clockwise from
//!   north, the meteorological convention), with `T` the scenario's duration.
//! - Gusts: the horizontal Dryden components, `u` along the mean wind and `v`
//!   across it, of the low-altitude model (h < 1000 ft, h in feet):
//!   `sigma_w = 0.1 W20`, `sigma_u = sigma_v = sigma_w / (0.177 + 0.000823 h)^0.4`,
//!   `L_u = L_v = h / (0.177 + 0.000823 h)^1.2`, with the wind at 20 ft
//!   `W20` 15 kt (light), 30 kt (moderate) or 45 kt (severe). The frozen
//!   field is flown through at the airspeed `V`, so the shaping filters are,
//!   with `T_u = L_u / V`,
//!   `H_u(s) = sigma_u sqrt(2 T_u / pi) / (1 + T_u s)` and
//!   `H_v(s) = sigma_v sqrt(T_v / pi) (1 + sqrt(3) T_v s) / (1 + T_v s)^2`,
//!   whose autocorrelations are `sigma_u^2 exp(-x / L_u)` and
//!   `sigma_v^2 (1 - x / (2 L_v)) exp(-x / L_v)` at separation `x`. The
//!   vertical gust does not enter the horizontal model.
//!
//! The gusts are drawn on a fixed grid of [`GUST_STEP_S`] seconds from their
//! own `ChaCha8Rng` stream and held between grid points, so they depend on
//! the seed and the time only, never on how a caller steps the world.

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use serde::{Deserialize, Serialize};

/// Metres per foot.
const FT: f64 = 0.3048;
/// Metres per second per knot.
const KT: f64 = 1852.0 / 3600.0;

/// The grid the gusts are drawn on, seconds (20 Hz, far above the Dryden
/// corner frequencies `V / L`, about 0.1 rad/s at 50 m).
pub const GUST_STEP_S: f64 = 0.05;

/// The turbulence severity of MIL-F-8785C's low-altitude model.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Turbulence {
    /// Calm: no gusts.
    #[default]
    None,
    /// `W20` = 15 kt.
    Light,
    /// `W20` = 30 kt.
    Moderate,
    /// `W20` = 45 kt.
    Severe,
}

impl Turbulence {
    /// The wind speed at 20 ft, m/s, that sets the gust intensity.
    pub fn w20_mps(self) -> f64 {
        KT * match self {
            Turbulence::None => 0.0,
            Turbulence::Light => 15.0,
            Turbulence::Moderate => 30.0,
            Turbulence::Severe => 45.0,
        }
    }

    /// The name used in scenario files and sweep rows.
    pub fn as_str(self) -> &'static str {
        match self {
            Turbulence::None => "none",
            Turbulence::Light => "light",
            Turbulence::Moderate => "moderate",
            Turbulence::Severe => "severe",
        }
    }
}

/// A scenario's `[wind]` table.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct WindSpec {
    /// Mean wind speed at the start, m/s.
    pub speed_mps: f64,
    /// Where the mean wind blows FROM at the start: compass degrees,
    /// clockwise from north (a wind from 180 blows north).
    pub from_deg: f64,
    /// How far the mean wind veers (clockwise, degrees) over the run,
    /// linearly in time; negative backs it.
    pub veer_deg: f64,
    /// How much the mean speed grows over the run, m/s, linearly in time;
    /// negative weakens it.
    pub strengthen_mps: f64,
    /// Dryden gust severity.
    pub turbulence: Turbulence,
}

impl Default for WindSpec {
    fn default() -> Self {
        Self {
            speed_mps: 0.0,
            from_deg: 0.0,
            veer_deg: 0.0,
            strengthen_mps: 0.0,
            turbulence: Turbulence::None,
        }
    }
}

/// The air-mass velocity (ENU m/s, blowing towards) of a wind of `speed`
/// m/s from compass bearing `from_deg`.
pub fn towards_enu(speed: f64, from_deg: f64) -> [f64; 2] {
    let (s, c) = from_deg.to_radians().sin_cos();
    [-speed * s, -speed * c]
}

impl WindSpec {
    /// Whether the table describes still air.
    pub fn is_calm(&self) -> bool {
        self.speed_mps == 0.0 && self.strengthen_mps == 0.0 && self.turbulence == Turbulence::None
    }

    /// The mean wind at time `t` of a run of `duration` seconds, ENU m/s.
    pub fn mean_at(&self, t: f64, duration: f64) -> [f64; 2] {
        let frac = if duration > 0.0 {
            (t / duration).clamp(0.0, 1.0)
        } else {
            0.0
        };
        towards_enu(
            self.speed_mps + self.strengthen_mps * frac,
            self.from_deg + self.veer_deg * frac,
        )
    }
}

/// The Dryden low-altitude intensities and scales at altitude `h_m` metres:
/// `(sigma_u = sigma_v` m/s, `L_u = L_v` m). The altitude is clamped to the
/// model's 10-1000 ft.
pub fn dryden_low_altitude(turbulence: Turbulence, h_m: f64) -> (f64, f64) {
    let h = (h_m / FT).clamp(10.0, 1000.0);
    let k = 0.177 + 0.000823 * h;
    let sigma_w = 0.1 * turbulence.w20_mps();
    (sigma_w / k.powf(0.4), h / k.powf(1.2) * FT)
}

/// The Dryden shaping filters of the horizontal gusts, discretised on a
/// fixed step.
#[derive(Debug, Clone)]
pub struct Dryden {
    sigma: f64,
    length: f64,
    /// `L / V`, seconds.
    tau: f64,
    step: f64,
    /// The longitudinal gust, a first-order Gauss-Markov process of unit
    /// variance (scaled by `sigma` on output).
    u: f64,
    /// The lateral filter's two first-order stages (unit-variance input).
    v1: f64,
    v2: f64,
    rng: ChaCha8Rng,
}

impl Dryden {
    /// Gusts of intensity `sigma` (m/s) and scale `length` (m) flown through
    /// at `airspeed` (m/s), drawn every `step` seconds from `rng`.
    pub fn new(sigma: f64, length: f64, airspeed: f64, step: f64, mut rng: ChaCha8Rng) -> Self {
        let tau = length / airspeed.max(1.0);
        // Start in the stationary distribution (u and v1 of unit variance,
        // v2 close to it) so a run has no spin-up.
        let mut draw = || -> f64 { StandardNormal.sample(&mut rng) };
        let (u, v1) = (draw(), draw());
        let v2 = v1;
        Self {
            sigma,
            length,
            tau,
            step,
            u,
            v1,
            v2,
            rng,
        }
    }

    /// The gust now, `[along, across]` the mean wind, m/s.
    pub fn gust(&self) -> [f64; 2] {
        // H_v = (1 + sqrt3 T s) / (1 + T s)^2 = [sqrt3 + (1 - sqrt3) / (1 + T s)] / (1 + T s):
        // v = sqrt3 v1 + (1 - sqrt3) v2 has variance 2 for unit-variance v1.
        let s3 = 3f64.sqrt();
        let v = (s3 * self.v1 + (1.0 - s3) * self.v2) / std::f64::consts::SQRT_2;
        [self.sigma * self.u, self.sigma * v]
    }

    /// Advance one step.
    pub fn advance(&mut self) {
        let phi = (-self.step / self.tau).exp();
        let q = (1.0 - phi * phi).max(0.0).sqrt();
        let a: f64 = StandardNormal.sample(&mut self.rng);
        let b: f64 = StandardNormal.sample(&mut self.rng);
        self.u = phi * self.u + q * a;
        // The second stage integrates the first exactly for a linear
        // input over the step (first-order hold).
        let v1_old = self.v1;
        self.v1 = phi * self.v1 + q * b;
        let hold = 1.0 - self.tau / self.step * (1.0 - phi);
        self.v2 = phi * self.v2 + (1.0 - phi - hold) * v1_old + hold * self.v1;
    }
}

/// The wind of one run: the mean profile plus gusts.
#[derive(Debug, Clone)]
pub struct Wind {
    spec: WindSpec,
    duration: f64,
    dryden: Option<Dryden>,
    /// Time of the current gust sample, seconds.
    grid_t: f64,
}

impl Wind {
    /// The wind of `spec` over a run of `duration` seconds, at altitude
    /// `altitude` m and airspeed `airspeed` m/s, with gusts drawn from `rng`.
    pub fn new(spec: &WindSpec, duration: f64, altitude: f64, airspeed: f64, rng: ChaCha8Rng) -> Self {
        let dryden = (spec.turbulence != Turbulence::None).then(|| {
            let (sigma, length) = dryden_low_altitude(spec.turbulence, altitude);
            Dryden::new(sigma, length, airspeed, GUST_STEP_S, rng)
        });
        Self {
            spec: spec.clone(),
            duration,
            dryden,
            grid_t: 0.0,
        }
    }

    /// A run's wind from a seed (for tests and tools).
    pub fn seeded(spec: &WindSpec, duration: f64, altitude: f64, airspeed: f64, seed: u64) -> Self {
        Self::new(spec, duration, altitude, airspeed, ChaCha8Rng::seed_from_u64(seed))
    }

    /// The air-mass velocity at time `t` (ENU m/s): the mean at `t` plus the
    /// gust of the grid point at or before `t`. Times must not go backwards
    /// by more than a grid step (the gusts are not stored).
    pub fn at(&mut self, t: f64) -> [f64; 2] {
        let mean = self.spec.mean_at(t, self.duration);
        let Some(d) = &mut self.dryden else {
            return mean;
        };
        let mut n = 0u64;
        while self.grid_t + GUST_STEP_S <= t + 1e-9 && n < 100_000_000 {
            d.advance();
            self.grid_t += GUST_STEP_S;
            n += 1;
        }
        let [g_along, g_across] = d.gust();
        let speed = mean[0].hypot(mean[1]);
        // Along the mean wind; with no mean wind, along the starting bearing.
        let dir = if speed > 1e-9 {
            [mean[0] / speed, mean[1] / speed]
        } else {
            towards_enu(1.0, self.spec.from_deg)
        };
        [
            mean[0] + g_along * dir[0] - g_across * dir[1],
            mean[1] + g_along * dir[1] + g_across * dir[0],
        ]
    }

    /// The gust intensity and scale in use, `(sigma` m/s, `L` m), or
    /// `None` in calm air.
    pub fn dryden_parameters(&self) -> Option<(f64, f64)> {
        self.dryden.as_ref().map(|d| (d.sigma, d.length))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Sample variance and normalised autocorrelation at `lag` samples.
    fn stats(x: &[f64], lags: &[usize]) -> (f64, Vec<f64>) {
        let n = x.len() as f64;
        let mean = x.iter().sum::<f64>() / n;
        let var = x.iter().map(|a| (a - mean) * (a - mean)).sum::<f64>() / n;
        let rho = lags
            .iter()
            .map(|&k| {
                let m = x.len() - k;
                let c: f64 = (0..m).map(|i| (x[i] - mean) * (x[i + k] - mean)).sum::<f64>() / m as f64;
                c / var
            })
            .collect();
        (var, rho)
    }

    /// Over 4000 correlation times (one seed), the gusts have the
    /// specified variance within 8 % and the Dryden autocorrelation at one
    /// and two scale lengths within 0.04: `exp(-1)` and `exp(-2)` along
    /// the wind, `(1 - 1/2) exp(-1)` and `0` (its zero crossing) across.
    #[test]
    fn dryden_gusts_have_the_specified_variance_and_correlation_length() {
        let (sigma, length) = dryden_low_altitude(Turbulence::Moderate, 50.0);
        // 50 m = 164 ft: sigma_w = 3 kt, k = 0.312.
        let k: f64 = 0.177 + 0.000823 * (50.0 / FT);
        assert!((sigma - 0.1 * 30.0 * KT / k.powf(0.4)).abs() < 1e-12);
        assert!((length - 50.0 / k.powf(1.2)).abs() < 1e-9, "{length}");
        let airspeed = 16.0;
        let spec = WindSpec {
            speed_mps: 6.0,
            from_deg: 90.0,
            turbulence: Turbulence::Moderate,
            ..WindSpec::default()
        };
        let tau = length / airspeed;
        let duration = 4000.0 * tau;
        let mut wind = Wind::seeded(&spec, duration, 50.0, airspeed, 11);
        assert_eq!(wind.dryden_parameters(), Some((sigma, length)));
        let n = (duration / GUST_STEP_S) as usize;
        let (mut along, mut across) = (Vec::with_capacity(n), Vec::with_capacity(n));
        for i in 0..n {
            let w = wind.at(i as f64 * GUST_STEP_S);
            // From the east: the mean blows west, -x; across it is -y.
            along.push(-w[0] - 6.0);
            across.push(-w[1]);
        }
        let lag = (tau / GUST_STEP_S).round() as usize;
        let (var_u, rho_u) = stats(&along, &[lag, 2 * lag]);
        let (var_v, rho_v) = stats(&across, &[lag, 2 * lag]);
        let want = sigma * sigma;
        assert!((var_u / want - 1.0).abs() < 0.08, "var u {var_u} want {want}");
        assert!((var_v / want - 1.0).abs() < 0.08, "var v {var_v} want {want}");
        let e1 = (-1.0f64).exp();
        assert!((rho_u[0] - e1).abs() < 0.04, "rho_u(L) {}", rho_u[0]);
        assert!((rho_u[1] - e1 * e1).abs() < 0.04, "rho_u(2L) {}", rho_u[1]);
        assert!((rho_v[0] - 0.5 * e1).abs() < 0.04, "rho_v(L) {}", rho_v[0]);
        assert!(rho_v[1].abs() < 0.04, "rho_v(2L) {}", rho_v[1]);
    }

    #[test]
    fn the_mean_veers_and_strengthens_linearly_and_calm_is_still() {
        let spec = WindSpec {
            speed_mps: 4.0,
            from_deg: 180.0,
            veer_deg: 90.0,
            strengthen_mps: 2.0,
            turbulence: Turbulence::None,
        };
        let mut w = Wind::seeded(&spec, 100.0, 50.0, 16.0, 1);
        // From the south: blows north.
        let a = w.at(0.0);
        assert!(a[0].abs() < 1e-12 && (a[1] - 4.0).abs() < 1e-12, "{a:?}");
        // Veered to from the west at 6 m/s: blows east.
        let b = w.at(100.0);
        assert!((b[0] - 6.0).abs() < 1e-12 && b[1].abs() < 1e-9, "{b:?}");
        let m = w.at(50.0);
        assert!((m[0].hypot(m[1]) - 5.0).abs() < 1e-12);
        let mut calm = Wind::seeded(&WindSpec::default(), 100.0, 50.0, 16.0, 1);
        assert_eq!(calm.at(37.0), [0.0, 0.0]);
        assert!(WindSpec::default().is_calm());
    }

    #[test]
    fn gusts_depend_on_the_seed_and_the_time_only() {
        let spec = WindSpec {
            turbulence: Turbulence::Severe,
            ..WindSpec::default()
        };
        let mut a = Wind::seeded(&spec, 100.0, 50.0, 16.0, 3);
        let mut b = Wind::seeded(&spec, 100.0, 50.0, 16.0, 3);
        for i in 0..200 {
            let _ = b.at(f64::from(i) * 0.013);
        }
        assert_eq!(a.at(2.6), b.at(2.6));
        let mut c = Wind::seeded(&spec, 100.0, 50.0, 16.0, 4);
        assert_ne!(a.at(5.0), c.at(5.0));
    }
}
