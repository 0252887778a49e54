//! A team run's figures (`docs/REPRODUCTION.md`, "Teams"): after the
//! turn-in ([`SETTLE_S`]), the share of frames with the target in at least
//! one member's image and of time with at least one member within `R_M`;
//! after the first two orbits (`2 * 2 pi R_d / V_t`), the RMS of the
//! spacing error from the truth; the fused estimate's and the best single
//! member's own RMS errors of the target's position and velocity; each
//! member's range figures; the largest command and command step. It reads
//! only a [`TeamRun`]; it writes nothing.

use super::TeamRun;
use crate::sim::sweep::SETTLE_S;
use crate::team::phase::{phase, spacing_rms, time_spacing_rms};
use serde::Serialize;
use std::f64::consts::TAU;

/// The figures of one team run.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TeamSummary {
    /// Scenario name.
    pub scenario: String,
    /// The seed.
    pub seed: u64,
    /// Members.
    pub members: usize,
    /// As a team (`true`) or alone.
    pub team: bool,
    /// Share of frames after the turn-in with the target in at least one
    /// member's image.
    pub in_image_any: f64,
    /// Share of frames after the turn-in with at least one member within
    /// `R_M`.
    pub within_rm_any: f64,
    /// RMS of the spacing error `g_i - 2 pi / N` in orbit time
    /// (`team::phase::time_phase`, the law's own phase) after two orbits,
    /// degrees, from the truth (positions, the target's motion through the
    /// air).
    pub phase_rms_deg: f64,
    /// The same for the plain angle round the target, degrees: round a
    /// moving target it swings even on steady, evenly timed orbits.
    pub angle_rms_deg: f64,
    /// The spacing error by the clock after two orbits ([`lap_spacing_rms`]),
    /// degrees: what evenly spaced means on an orbit that is not a circle.
    pub lap_rms_deg: Option<f64>,
    /// Share of frames after the turn-in with a fused estimate.
    pub fused_share: f64,
    /// RMS error of the fused horizontal position after the turn-in, metres.
    pub fused_position_rms_m: Option<f64>,
    /// RMS error of the fused position as the members see it (relative to
    /// each one's GPS less its estimated bias), over the active members,
    /// metres: what a member's
    /// prediction takes, against its own estimator's
    /// [`TeamSummary::single_position_rms_m`].
    pub fused_relative_rms_m: Option<f64>,
    /// RMS error of the fused ground velocity, m/s.
    pub fused_velocity_rms_mps: Option<f64>,
    /// The best member's own estimator's RMS error of the target's position
    /// relative to it, metres, on the same frames.
    pub single_position_rms_m: Option<f64>,
    /// The best member's own RMS velocity error, m/s.
    pub single_velocity_rms_mps: Option<f64>,
    /// Each member's largest range over `R_M` after the turn-in.
    pub max_range_share: Vec<f64>,
    /// Each member's share of frames outside `R_M` after the turn-in.
    pub outside_share: Vec<f64>,
    /// The largest `|u_psi|` any member was sent, rad/s.
    pub max_yaw_rate: f64,
    /// The largest change of `u_psi` between two commands of a member,
    /// rad/s.
    pub max_yaw_step: f64,
}

/// Root of the mean of `squares` (`None` when empty).
fn rms(squares: &[f64]) -> Option<f64> {
    (!squares.is_empty()).then(|| (squares.iter().sum::<f64>() / squares.len() as f64).sqrt())
}

/// Squared errors of one member's own estimate against the truth:
/// position relative to the UAV, and velocity over the ground when the
/// estimate knew the wind, through the air otherwise.
fn own_errors(m: &super::MemberFrame) -> Option<(f64, f64)> {
    let e = m.own?;
    let tr = &m.truth;
    let rel = [tr.target_xy[0] - tr.uav_xy[0], tr.target_xy[1] - tr.uav_xy[1]];
    let (s, c) = tr.target_heading.sin_cos();
    let w = if e.wind.is_some() { [0.0, 0.0] } else { tr.wind };
    let v = [tr.target_speed * c - w[0], tr.target_speed * s - w[1]];
    let dp = (e.relative[0] - rel[0]).powi(2) + (e.relative[1] - rel[1]).powi(2);
    let dv = (e.velocity[0] - v[0]).powi(2) + (e.velocity[1] - v[1]).powi(2);
    Some((dp, dv))
}

/// The spacing errors of the active members in frame `f` (radians): in
/// orbit time, from the truth's target motion through the air and the
/// UAVs' `airspeed` (the angle's where that has no solution), and in angle.
pub fn spacing(f: &super::TeamFrame, airspeed: f64) -> (f64, f64) {
    let mine: Vec<_> = f.members.iter().filter(|m| m.active).collect();
    let Some(first) = mine.first() else {
        return (0.0, 0.0);
    };
    let tr = &first.truth;
    let (s, c) = tr.target_heading.sin_cos();
    let va = [tr.target_speed * c - tr.wind[0], tr.target_speed * s - tr.wind[1]];
    let positions: Vec<[f64; 2]> = mine.iter().map(|m| m.truth.uav_xy).collect();
    let angle = spacing_rms(&positions.iter().map(|p| phase(tr.target_xy, *p)).collect::<Vec<_>>());
    let time = time_spacing_rms(tr.target_xy, &positions, va, airspeed).unwrap_or(angle);
    (time, angle)
}

/// Reference bearings of [`lap_spacing_rms`].
const BEARINGS: usize = 8;

/// The spacing error measured by the clock (radians): at each of
/// eight bearings round the target, the times the active members'
/// truth phases cross it, from `from` seconds; each interval between two
/// successive crossings by different members should be `T / N`, with `T`
/// the mean interval between one member's own successive crossings (its
/// lap). The RMS over the intervals of `2 pi (interval / T - 1 / N)`.
/// Holds on any periodic orbit, circle or not. `None` with fewer than two
/// members or no full lap.
pub fn lap_spacing_rms(run: &TeamRun, from: f64) -> Option<f64> {
    let n = run.spec.members;
    let mut crossings: Vec<Vec<(f64, usize)>> = vec![Vec::new(); BEARINGS];
    let mut last: Vec<Option<f64>> = vec![None; n];
    for f in &run.frames {
        for (i, m) in f.members.iter().enumerate().filter(|(_, m)| m.active) {
            let ph = phase(m.truth.target_xy, m.truth.uav_xy).rem_euclid(TAU);
            let sector = |p: f64| (p / (TAU / BEARINGS as f64)).floor() as usize % BEARINGS;
            if let Some(prev) = last[i]
                && sector(prev) != sector(ph)
                && (ph - prev).rem_euclid(TAU) < std::f64::consts::PI
                && f.t >= from
            {
                crossings[sector(ph)].push((f.t, i));
            }
            last[i] = Some(ph);
        }
    }
    let active = run.frames.last()?.members.iter().filter(|m| m.active).count();
    if active < 2 {
        return None;
    }
    let (mut laps, mut gaps) = (Vec::new(), Vec::new());
    for c in &crossings {
        for (k, &(t, i)) in c.iter().enumerate() {
            if let Some(&(t0, _)) = c[..k].iter().rev().find(|(_, j)| *j == i) {
                laps.push(t - t0);
            }
            if let Some(&(t0, j)) = k.checked_sub(1).map(|p| &c[p])
                && j != i
            {
                gaps.push(t - t0);
            }
        }
    }
    let lap = laps.iter().sum::<f64>() / laps.len().max(1) as f64;
    if laps.is_empty() || gaps.is_empty() || n == 0 {
        return None;
    }
    let sq: Vec<f64> = gaps
        .iter()
        .map(|g| (TAU * (g / lap - 1.0 / active as f64)).powi(2))
        .collect();
    rms(&sq)
}

/// The figures of `run`.
pub fn summarize(run: &TeamRun) -> TeamSummary {
    let n = run.spec.members;
    let r_m = run.params.perception.range_limit_m;
    let p = &run.params;
    let two_orbits = 2.0 * TAU * p.perception.desired_radius_m / p.uav.airspeed_mps;
    let after: Vec<_> = run.frames.iter().filter(|f| f.t >= SETTLE_S).collect();
    let share = |hit: &dyn Fn(&super::TeamFrame) -> bool| {
        let k = after.iter().filter(|f| hit(f)).count();
        k as f64 / after.len().max(1) as f64
    };
    let in_image_any = share(&|f| f.members.iter().any(|m| m.in_image));
    let within_rm_any = share(&|f| f.members.iter().any(|m| m.truth.range_m <= r_m));
    let fused_share = share(&|f| f.fused.is_some());
    let (phases, angles): (Vec<f64>, Vec<f64>) = run
        .frames
        .iter()
        .filter(|f| f.t >= two_orbits)
        .map(|f| spacing(f, p.uav.airspeed_mps))
        .map(|(a, b)| (a * a, b * b))
        .unzip();
    let (mut fp, mut fv, mut fr) = (Vec::new(), Vec::new(), Vec::new());
    let mut own: Vec<(Vec<f64>, Vec<f64>)> = vec![(Vec::new(), Vec::new()); n];
    for f in &after {
        if let (Some(e), Some(m)) = (f.fused, f.members.first()) {
            let tr = &m.truth;
            let (s, c) = tr.target_heading.sin_cos();
            fp.push((e.position[0] - tr.target_xy[0]).powi(2) + (e.position[1] - tr.target_xy[1]).powi(2));
            fv.push((e.velocity[0] - tr.target_speed * c).powi(2) + (e.velocity[1] - tr.target_speed * s).powi(2));
        }
        for (i, m) in f.members.iter().enumerate().filter(|(_, m)| m.active) {
            if let Some(e) = f.fused {
                let tr = &m.truth;
                let seen = e.for_member(i, m.gps_xy, 0.0, None, 0.0).relative;
                let rel = [tr.target_xy[0] - tr.uav_xy[0], tr.target_xy[1] - tr.uav_xy[1]];
                fr.push((seen[0] - rel[0]).powi(2) + (seen[1] - rel[1]).powi(2));
            }
            if let (Some((dp, dv)), Some(o)) = (own_errors(m), own.get_mut(i)) {
                o.0.push(dp);
                o.1.push(dv);
            }
        }
    }
    let best_position = own.iter().filter_map(|o| rms(&o.0)).reduce(f64::min);
    let best_velocity = own.iter().filter_map(|o| rms(&o.1)).reduce(f64::min);
    let (mut max_yaw_rate, mut max_yaw_step) = (0.0_f64, 0.0_f64);
    for i in 0..n {
        let mut last: Option<f64> = None;
        for c in run.frames.iter().filter_map(|f| f.members.get(i)?.command) {
            max_yaw_rate = max_yaw_rate.max(c.yaw_rate.abs());
            if let Some(l) = last {
                max_yaw_step = max_yaw_step.max((c.yaw_rate - l).abs());
            }
            last = Some(c.yaw_rate);
        }
    }
    let per_member = |f: &dyn Fn(&[f64]) -> f64| -> Vec<f64> {
        (0..n)
            .map(|i| {
                let r: Vec<f64> = after
                    .iter()
                    .filter_map(|fr| fr.members.get(i))
                    .filter(|m| m.active)
                    .map(|m| m.truth.range_m / r_m)
                    .collect();
                f(&r)
            })
            .collect()
    };
    TeamSummary {
        scenario: run.scenario.clone(),
        seed: run.seed,
        members: n,
        team: run.spec.cooperate,
        in_image_any,
        within_rm_any,
        phase_rms_deg: rms(&phases).unwrap_or(0.0).to_degrees(),
        angle_rms_deg: rms(&angles).unwrap_or(0.0).to_degrees(),
        lap_rms_deg: lap_spacing_rms(run, two_orbits).map(f64::to_degrees),
        fused_share,
        fused_position_rms_m: rms(&fp),
        fused_relative_rms_m: rms(&fr),
        fused_velocity_rms_mps: rms(&fv),
        single_position_rms_m: best_position,
        single_velocity_rms_mps: best_velocity,
        max_range_share: per_member(&|r| r.iter().cloned().fold(0.0, f64::max)),
        outside_share: per_member(&|r| r.iter().filter(|x| **x > 1.0).count() as f64 / r.len().max(1) as f64),
        max_yaw_rate,
        max_yaw_step,
    }
}
