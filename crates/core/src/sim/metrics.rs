//! The summary of a run: range excursions beyond `R_M`, RMSE of `s2`, image
//! visibility and solve times. `docs/REPRODUCTION.md` defines each metric;
//! the doc comments on [`Summary`] say the same.
//!
//! Pure arithmetic over the runner's records: no I/O.

use crate::sim::runner::{Record, Run};
use crate::wire::Mode;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// One interval with the true range `R` beyond `R_M`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Excursion {
    /// Capture time of the first sample outside, seconds.
    pub start_s: f64,
    /// From the first sample outside to the first sample back inside (or the
    /// end of the run plus one frame period), seconds.
    pub duration_s: f64,
    /// Largest `R` during it, metres.
    pub peak_m: f64,
}

/// The summary of one run (`keepsight sim --json`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Summary {
    /// Scenario name.
    pub scenario: String,
    /// Method name.
    pub method: String,
    /// Seed of the run.
    pub seed: u64,
    /// Simulated duration, seconds.
    pub duration_s: f64,
    /// Control steps (delivered frames).
    pub frames: usize,
    /// RMSE of `s2 - s_d` with `s_d = 0`, pixels, over every frame, using
    /// the TRUTH ideal-state pixel (true direction, true heading, nominal f
    /// and alpha), which exists whether or not the detector saw the target.
    pub rmse_s2_px: f64,
    /// RMSE of the controller's own `s2` (from the measured pixel and the
    /// measured attitude), pixels, over the frames with a detection.
    pub rmse_s2_measured_px: f64,
    /// Largest true horizontal range `R`, metres.
    pub max_range_m: f64,
    /// `R_M`, metres.
    pub range_limit_m: f64,
    /// Fraction of frames with the true `R > R_M`.
    pub frac_outside: f64,
    /// Number of excursions (maximal runs of frames with `R > R_M`).
    pub excursions: usize,
    /// Longest excursion, seconds (0 without any).
    pub longest_excursion_s: f64,
    /// Mean excursion, seconds (0 without any).
    pub mean_excursion_s: f64,
    /// Fraction of frames in which the target truly projects inside the
    /// image (in front of the camera), dropouts aside.
    pub frac_target_in_image: f64,
    /// Fraction of frames with a detection.
    pub frac_detected: f64,
    /// RMS of the estimated minus the true target ground velocity (the
    /// vector's norm), m/s, over the frames with an estimate; `None` for a
    /// method without an image-based estimator.
    pub velocity_rms_error_mps: Option<f64>,
    /// The same over the frames after the first 10 s (the filter settled).
    pub velocity_rms_error_settled_mps: Option<f64>,
    /// Median solve time, microseconds.
    pub solve_us_p50: f64,
    /// 99th-percentile solve time, microseconds.
    pub solve_us_p99: f64,
    /// Longest solve time, microseconds.
    pub solve_us_max: f64,
    /// Fraction of steps per mode (`J1`, `J2`, `Jg`, `lsm`, `lost`, ...).
    pub mode_fractions: BTreeMap<String, f64>,
    /// Steps whose command was the solver's fallback.
    pub fallbacks: usize,
    /// Observations the controller refused.
    pub rejected: usize,
    /// Every excursion.
    pub excursion_list: Vec<Excursion>,
}

/// The excursions beyond `limit` (metres) in `records`, with a frame period
/// of `period` seconds.
pub fn excursions(records: &[Record], limit: f64, period: f64) -> Vec<Excursion> {
    let mut out = Vec::new();
    let mut open: Option<Excursion> = None;
    for r in records {
        let range = r.truth.range_m;
        match (&mut open, range > limit) {
            (None, true) => {
                open = Some(Excursion {
                    start_s: r.t,
                    duration_s: 0.0,
                    peak_m: range,
                })
            }
            (Some(e), true) => e.peak_m = e.peak_m.max(range),
            (Some(e), false) => {
                e.duration_s = r.t - e.start_s;
                out.push(*e);
                open = None;
            }
            (None, false) => {}
        }
    }
    if let (Some(mut e), Some(last)) = (open, records.last()) {
        e.duration_s = last.t - e.start_s + period;
        out.push(e);
    }
    out
}

/// The `q`-quantile (0..1) of `sorted` by the nearest-rank method (the
/// smallest value with at least `q` of the values at or below it); 0 when
/// empty. The crate's one percentile: [`quantile_of`] sorts first, and every
/// report (the simulated vehicles', the benches') calls that.
pub fn quantile(sorted: &[f64], q: f64) -> f64 {
    if sorted.is_empty() {
        return 0.0;
    }
    let rank = (q.clamp(0.0, 1.0) * sorted.len() as f64).ceil() as usize;
    sorted[rank.clamp(1, sorted.len()) - 1]
}

/// [`quantile`] of unsorted `values`, ignoring non-finite ones.
pub fn quantile_of(values: &[f64], q: f64) -> f64 {
    let mut v: Vec<f64> = values.iter().copied().filter(|x| x.is_finite()).collect();
    v.sort_by(f64::total_cmp);
    quantile(&v, q)
}

/// The per-frame truth figures of a run, accumulated one frame at a time:
/// the RMSE of the truth ideal-state pixel, the largest range and the share
/// of frames beyond `R_M`. [`summarize`] computes its fields with it, and
/// the simulated vehicles (which see their frames one by one, over Zenoh)
/// hand it theirs, so both define them once.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct FrameTally {
    frames: usize,
    sum_sq: f64,
    with_pixel: usize,
    max_range_m: f64,
    outside: usize,
}

impl FrameTally {
    /// One frame: its true range `range_m`, `R_M` = `limit_m`, and the truth
    /// ideal-state pixel if it exists.
    pub fn push(&mut self, range_m: f64, limit_m: f64, truth_ideal_pixel: Option<crate::geometry::Pixel>) {
        self.frames += 1;
        if let Some(p) = truth_ideal_pixel {
            self.sum_sq += p.u * p.u + p.v * p.v;
            self.with_pixel += 1;
        }
        self.max_range_m = self.max_range_m.max(range_m);
        self.outside += usize::from(range_m > limit_m);
    }

    /// RMSE of the truth ideal-state pixel over the frames that have one, px.
    pub fn rmse_s2_px(&self) -> f64 {
        rms(self.sum_sq, self.with_pixel)
    }

    /// Largest true range, m (0 without frames).
    pub fn max_range_m(&self) -> f64 {
        self.max_range_m
    }

    /// Share of frames beyond `R_M` (0 without frames).
    pub fn frac_outside(&self) -> f64 {
        if self.frames == 0 {
            0.0
        } else {
            self.outside as f64 / self.frames as f64
        }
    }
}

fn rms(sum_sq: f64, n: usize) -> f64 {
    if n == 0 { 0.0 } else { (sum_sq / n as f64).sqrt() }
}

/// Time after which the estimator's error counts as settled, seconds.
pub const SETTLE_S: f64 = 10.0;

/// The true ground velocity of the target at a record, ENU m/s.
pub fn true_target_velocity(r: &Record) -> [f64; 2] {
    let (s, c) = r.truth.target_heading.sin_cos();
    [r.truth.target_speed * c, r.truth.target_speed * s]
}

/// RMS norm of the velocity estimate's error (m/s) over the records from
/// `from_s` seconds on that carry an estimate. An estimate made without a
/// wind is of the velocity relative to the air mass, so it is compared with
/// `v_T - w` (the true wind at the record); one made in a known wind with
/// the ground velocity `v_T`.
fn velocity_error(recs: &[Record], from_s: f64) -> Option<f64> {
    let (mut sq, mut n) = (0.0, 0usize);
    for r in recs.iter().filter(|r| r.t >= from_s) {
        if let Some(e) = &r.estimate {
            let mut v = true_target_velocity(r);
            if e.wind.is_none() {
                v = [v[0] - r.truth.wind[0], v[1] - r.truth.wind[1]];
            }
            sq += (e.velocity[0] - v[0]).powi(2) + (e.velocity[1] - v[1]).powi(2);
            n += 1;
        }
    }
    (n > 0).then(|| (sq / n as f64).sqrt())
}

/// Summarise a run.
pub fn summarize(run: &Run) -> Summary {
    let recs = &run.records;
    let n = recs.len();
    let frac = |k: usize| if n == 0 { 0.0 } else { k as f64 / n as f64 };
    let (mut tally, mut sq_meas, mut n_meas) = (FrameTally::default(), 0.0, 0usize);
    let mut solve = Vec::with_capacity(n);
    let mut modes: BTreeMap<String, usize> = BTreeMap::new();
    let (mut fallbacks, mut rejected) = (0, 0);
    for r in recs {
        tally.push(r.truth.range_m, run.range_limit_m, r.truth_ideal_pixel);
        match &r.step {
            Some(s) => {
                if let Some(p) = s.ideal_pixel {
                    sq_meas += p.u * p.u + p.v * p.v;
                    n_meas += 1;
                }
                solve.push(s.solve.time_us);
                *modes.entry(s.mode.as_str().to_owned()).or_default() += 1;
                if s.solve.fallback || s.mode == Mode::Fallback {
                    fallbacks += 1;
                }
            }
            None => {
                rejected += 1;
                *modes.entry("rejected".to_owned()).or_default() += 1;
            }
        }
    }
    solve.sort_by(f64::total_cmp);
    let exc = excursions(recs, run.range_limit_m, run.frame_period_s);
    let longest = exc.iter().map(|e| e.duration_s).fold(0.0, f64::max);
    let mean = if exc.is_empty() {
        0.0
    } else {
        exc.iter().map(|e| e.duration_s).sum::<f64>() / exc.len() as f64
    };
    Summary {
        scenario: run.scenario.clone(),
        method: run.method.as_str().to_owned(),
        seed: run.seed,
        duration_s: run.duration_s,
        frames: n,
        rmse_s2_px: tally.rmse_s2_px(),
        rmse_s2_measured_px: rms(sq_meas, n_meas),
        max_range_m: tally.max_range_m(),
        range_limit_m: run.range_limit_m,
        frac_outside: tally.frac_outside(),
        excursions: exc.len(),
        longest_excursion_s: longest,
        mean_excursion_s: mean,
        frac_target_in_image: frac(recs.iter().filter(|r| r.in_image).count()),
        frac_detected: frac(recs.iter().filter(|r| r.pixel.is_some()).count()),
        velocity_rms_error_mps: velocity_error(recs, f64::NEG_INFINITY),
        velocity_rms_error_settled_mps: velocity_error(recs, SETTLE_S),
        solve_us_p50: quantile(&solve, 0.5),
        solve_us_p99: quantile(&solve, 0.99),
        solve_us_max: solve.last().copied().unwrap_or(0.0),
        mode_fractions: modes.into_iter().map(|(k, v)| (k, frac(v))).collect(),
        fallbacks,
        rejected,
        excursion_list: exc,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::GimbalAngles;
    use crate::sim::world::Truth;

    fn rec(t: f64, range: f64) -> Record {
        Record {
            t,
            truth: Truth {
                t,
                uav_xy: [0.0, 0.0],
                yaw: 0.0,
                roll: 0.0,
                yaw_rate: 0.0,
                gimbal: GimbalAngles::default(),
                target_xy: [range, 0.0],
                target_heading: 0.0,
                target_speed: 0.0,
                range_m: range,
                altitude: 50.0,
                wind: [0.0, 0.0],
                ground_velocity: [0.0, 0.0],
            },
            pixel: None,
            in_image: false,
            truth_ideal_pixel: None,
            step: None,
            wind_estimate: None,
            estimate: None,
        }
    }

    #[test]
    fn excursions_are_measured_between_crossings() {
        let ranges = [90.0, 101.0, 105.0, 99.0, 98.0, 102.0, 103.0];
        let recs: Vec<_> = ranges.iter().enumerate().map(|(i, r)| rec(i as f64, *r)).collect();
        let e = excursions(&recs, 100.0, 1.0);
        assert_eq!(e.len(), 2);
        assert_eq!((e[0].start_s, e[0].duration_s, e[0].peak_m), (1.0, 2.0, 105.0));
        // Still outside at the end: counted to the end plus one period.
        assert_eq!((e[1].start_s, e[1].duration_s, e[1].peak_m), (5.0, 2.0, 103.0));
    }

    #[test]
    fn nearest_rank_quantiles() {
        let v: Vec<f64> = (1..=100).map(f64::from).collect();
        assert_eq!(quantile(&v, 0.5), 50.0);
        assert_eq!(quantile(&v, 0.99), 99.0);
        assert_eq!(quantile(&v, 1.0), 100.0);
        assert_eq!(quantile(&[], 0.5), 0.0);
        // Unsorted, with a NaN: the same nearest rank over the finite values.
        let mut shuffled: Vec<f64> = v.iter().rev().copied().collect();
        shuffled.push(f64::NAN);
        assert_eq!(quantile_of(&shuffled, 0.99), 99.0);
        assert_eq!(quantile_of(&shuffled, 0.5), 50.0);
        assert_eq!(quantile_of(&[f64::NAN], 0.5), 0.0);
    }
}
