//! `proposed+est`: the extended prediction model (Eq. 8 plus the target's
//! motion) against the truth geometry, the velocity estimator on synthetic
//! and simulated flights (no GPS), and the closed-loop goals of `proposed+est` on
//! `paper-4.2` and `paper-4.3` at the default seed.

use crate::controller::{truth_pixel, unicycle};
use crate::util::assert_close;
use keepsight::config::Params;
use keepsight::controller::costs::predict_moving;
use keepsight::controller::estimator::{VelocityEstimator, relative_fix};
use keepsight::controller::{self, Command, Method, Observation, enforce_yaw_limits};
use keepsight::geometry::{self, Attitude, Pixel};
use keepsight::model::{ModelParams, TargetMotion};
use keepsight::sim::{Scenario, World, metrics::summarize, run};

/// The extended rate equals the central difference of the truth pixel
/// while the UAV flies and turns and the target drives, at several points
/// of the image and several target velocities.
#[test]
fn extended_model_matches_the_truth_geometry() {
    let p = Params::default();
    let m = ModelParams::nominal(&p);
    let (v, h) = (m.airspeed, m.altitude);
    let dt = 1e-4;
    let mut checked = 0;
    for &(target, yaw, w) in &[
        ([10.0, -60.0], 0.0, -0.2),
        ([-25.0, -85.0], 0.7, 0.3),
        ([30.0, -50.0], -1.2, -0.45),
    ] {
        for &vt in &[[9.0, 0.0], [-4.0, 7.0], [11.0, -3.0]] {
            let at = |t: f64| {
                let (pos, psi) = unicycle([0.0, 0.0], yaw, v, w, t);
                let tg = [target[0] + vt[0] * t, target[1] + vt[1] * t];
                truth_pixel(pos, psi, h, tg, m.focal_px, m.alpha)
            };
            let (Some(s), Some(a), Some(b)) = (at(0.0), at(dt), at(-dt)) else {
                continue;
            };
            let fd = [(a.u - b.u) / (2.0 * dt), (a.v - b.v) / (2.0 * dt)];
            let got = m.rate_moving(s, w, TargetMotion::from_world(vt, yaw));
            for i in 0..2 {
                // Central differences of a smooth function: 1e-5 relative
                // plus 1e-3 px/s.
                assert_close(got[i], fd[i], 1e-5, 1e-3, &format!("axis {i}, s2 {s:?}, v_t {vt:?}"));
            }
            // The paper's still-target model misses the motion term.
            let still = m.rate(s, w);
            let miss = (still[0] - fd[0]).hypot(still[1] - fd[1]);
            assert!(miss > 1.0, "the motion term is not negligible here: {miss}");
            checked += 1;
        }
    }
    assert!(checked >= 8, "only {checked} configurations checked");
}

/// Over the horizon the extended prediction (heading state included)
/// follows the truth geometry of a turning UAV and a driving target to the
/// Euler error; holding the motion in the initial heading frame (no
/// rotation) does measurably worse, which is why the heading is carried.
#[test]
fn horizon_prediction_with_the_heading_state_follows_the_truth() {
    let p = Params::default();
    let m = ModelParams::nominal(&p);
    let dt = p.mpc.dt_s;
    let n = p.mpc.horizon;
    let vt = [9.0, 0.0];
    let (pos0, yaw0) = ([-10.0, 65.0], 0.1);
    let target0 = [0.0, 0.0];
    let u: Vec<f64> = (0..n).map(|i| -0.45 + 0.01 * i as f64).collect();
    let s0 = truth_pixel(pos0, yaw0, m.altitude, target0, m.focal_px, m.alpha).unwrap();
    let mut pred = vec![Pixel::default(); n + 1];
    predict_moving(&m, TargetMotion::from_world(vt, yaw0), s0, &u, dt, &mut pred);
    // No rotation: the motion term held at the initial heading frame.
    let mut fixed = vec![s0; n + 1];
    for i in 0..n {
        fixed[i + 1] = m.step_moving(fixed[i], u[i], TargetMotion::from_world(vt, yaw0), dt);
    }
    let (mut pos, mut yaw) = (pos0, yaw0);
    let (mut worst, mut worst_fixed) = (0.0_f64, 0.0_f64);
    for i in 0..n {
        (pos, yaw) = unicycle(pos, yaw, m.airspeed, u[i], dt);
        let t = dt * (i + 1) as f64;
        let tg = [target0[0] + vt[0] * t, target0[1] + vt[1] * t];
        let truth = truth_pixel(pos, yaw, m.altitude, tg, m.focal_px, m.alpha).unwrap();
        let e = |s: Pixel| (s.u - truth.u).hypot(s.v - truth.v);
        worst = worst.max(e(pred[i + 1]));
        worst_fixed = worst_fixed.max(e(fixed[i + 1]));
    }
    println!("horizon prediction error: {worst:.2} px with the heading state, {worst_fixed:.2} px without");
    // Forward Euler at 16 Hz over 1.25 s: within 10 px of the truth (the
    // paper's Eq. 10 has the same discretisation error for a still
    // target); measured 2.2 px, against 17 px without the rotation.
    assert!(worst < 10.0, "extended prediction off the truth by {worst} px");
    assert!(
        worst_fixed > 3.0 * worst,
        "rotation matters: {worst_fixed} (fixed) vs {worst} px"
    );
}

/// A frame of a wings-level UAV at `pos` with heading `yaw` and the
/// nominal airspeed and altitude, without GPS: the exact ideal-state pixel
/// of `target` when `seen` (the gimbal reported as `gimbal`).
fn level_obs(
    p: &Params,
    t: f64,
    pos: [f64; 2],
    yaw: f64,
    target: [f64; 2],
    seen: bool,
    gimbal: geometry::GimbalAngles,
) -> Observation {
    let (f, alpha) = (p.camera.focal_px, p.alpha());
    Observation {
        t,
        pixel: if seen {
            truth_pixel(pos, yaw, p.uav.altitude_m, target, f, alpha)
        } else {
            None
        },
        attitude: Attitude {
            yaw,
            ..Attitude::default()
        },
        gimbal,
        airspeed: p.uav.airspeed_mps,
        altitude: p.uav.altitude_m,
        gps_position: None,
        ground_velocity: None,
        wind: None,
    }
}

/// A synthetic flight: the UAV circles, the target drives at constant
/// velocity, exact pixels; the estimator recovers the velocity without
/// GPS, its covariance grows through a dropout, and a long gap restarts it.
#[test]
fn estimator_recovers_a_constant_velocity_and_degrades_through_dropouts() {
    let p = Params::default();
    let f = p.camera.focal_px;
    let alpha = p.alpha();
    let dt = 1.0 / 16.0;
    let vt = [6.0, -3.0];
    let mut est = VelocityEstimator::new(&p.estimator, f);
    let (mut pos, mut yaw) = ([0.0, 70.0], 0.0);
    let mut target = [0.0, 0.0];
    let obs_at = |t: f64, pos: [f64; 2], yaw: f64, target: [f64; 2], seen: bool| {
        level_obs(&p, t, pos, yaw, target, seen, geometry::ideal_gimbal(alpha))
    };
    let mut last = None;
    for k in 0..320 {
        let t = f64::from(k) * dt;
        let o = obs_at(t, pos, yaw, target, true);
        assert!(o.pixel.is_some(), "target left the ideal-state image at {t}");
        last = est.observe(&o);
        (pos, yaw) = unicycle(pos, yaw, p.uav.airspeed_mps, -0.15, dt);
        target = [target[0] + vt[0] * dt, target[1] + vt[1] * dt];
    }
    let e = last.unwrap();
    assert_close(e.velocity[0], vt[0], 0.0, 0.2, "v_x");
    assert_close(e.velocity[1], vt[1], 0.0, 0.2, "v_y");
    let rel_truth = [target[0] - pos[0], target[1] - pos[1]];
    // The estimate is at the last frame, one step behind the loop's state.
    let rel_prev = [
        rel_truth[0] - (vt[0] - p.uav.airspeed_mps * (yaw + 0.15 * dt).cos()) * dt,
        rel_truth[1],
    ];
    assert_close(e.relative[0], rel_prev[0], 0.0, 1.0, "r_x");
    let sigma0 = e.velocity_std();
    assert!(sigma0.iter().all(|s| *s < 0.5), "settled 1-sigma {sigma0:?}");
    // Dropout: predict only; the covariance grows, the velocity holds.
    let mut t = 320.0 * dt;
    let mut grown = sigma0;
    for _ in 0..16 {
        t += dt;
        let d = est.observe(&obs_at(t, pos, yaw, target, false)).unwrap();
        assert!(d.velocity_std()[0] > grown[0] && d.velocity_std()[1] > grown[1]);
        grown = d.velocity_std();
        assert!(d.since_fix_s > 0.0);
        assert_close(
            d.velocity[0],
            e.velocity[0],
            0.0,
            1e-9,
            "velocity held through the dropout",
        );
    }
    // A gap longer than max_gap_s restarts at the next detection.
    t += p.estimator.max_gap_s + 1.0;
    let r = est.observe(&obs_at(t, pos, yaw, target, true)).unwrap();
    assert_close(
        r.velocity_std()[0],
        p.estimator.initial_speed_std_mps,
        1e-9,
        0.0,
        "restart",
    );
    assert!(r.velocity[0] == 0.0 && r.velocity[1] == 0.0);
}

/// The measurement covariance follows the geometry: a farther, more
/// grazing ray has a larger one, and zero noise leaves only the floor.
#[test]
fn fix_covariance_grows_with_range_and_follows_the_noise() {
    let p = Params::default();
    let f = p.camera.focal_px;
    let g = geometry::ideal_gimbal(p.alpha());
    let near = relative_fix(Pixel::new(0.0, 200.0), f, Attitude::default(), g, 50.0, &p.estimator).unwrap();
    let far = relative_fix(Pixel::new(0.0, -200.0), f, Attitude::default(), g, 50.0, &p.estimator).unwrap();
    let range = |z: [f64; 2]| z[0].hypot(z[1]);
    assert!(range(far.0) > range(near.0) + 20.0);
    assert!(
        far.1.trace() > 4.0 * near.1.trace(),
        "{} vs {}",
        far.1.trace(),
        near.1.trace()
    );
    let mut quiet = p.estimator.clone();
    quiet.pixel_std_px = 0.0;
    quiet.angle_std_rad = 0.0;
    quiet.yaw_std_rad = 0.0;
    quiet.altitude_std_m = 0.0;
    let q = relative_fix(Pixel::new(0.0, -200.0), f, Attitude::default(), g, 50.0, &quiet).unwrap();
    assert_close(q.1[(0, 0)], quiet.min_fix_std_m.powi(2), 1e-9, 0.0, "floor");
    // Geolocation is relative: the target 70 m to the right of a UAV heading east.
    let c = relative_fix(Pixel::default(), f, Attitude::default(), g, 50.0, &p.estimator).unwrap();
    assert_close(c.0[1], -p.perception.desired_radius_m, 1e-9, 1e-9, "ideal-state centre");
}

/// Through a dropout longer than a few frames `proposed+est` turns the
/// camera towards where the estimate puts the target, while the paper's
/// method holds the gimbal still: after 3 s of tracking a still target on
/// the right wing, the gimbal is swung to look ahead and the detections
/// stop.
#[test]
fn proposed_est_points_the_camera_at_the_estimate_through_a_dropout() {
    let p = Params::default();
    let alpha = p.alpha();
    let dt = 1.0 / 16.0;
    let target = [0.0, 0.0];
    let ahead = geometry::GimbalAngles { pan: 0.0, tilt: -alpha };
    for method in [Method::ProposedEst, Method::Proposed] {
        let mut c = controller::build(method, &p);
        let (mut pos, mut yaw) = ([0.0, p.perception.desired_radius_m], 0.0);
        let (mut pan_rates, mut towards) = (Vec::new(), Vec::new());
        for k in 0..64 {
            let t = f64::from(k) * dt;
            let seen = k < 48;
            let gimbal = if seen { geometry::ideal_gimbal(alpha) } else { ahead };
            let obs = level_obs(&p, t, pos, yaw, target, seen, gimbal);
            let step = c.step(&obs).unwrap();
            if !seen {
                pan_rates.push(step.command.pan_rate);
                // The pan that would look at the truth target.
                let want = controller::gimbal::angles_towards(
                    [target[0] - pos[0], target[1] - pos[1], -p.uav.altitude_m],
                    obs.attitude,
                );
                towards.push(want.pan - ahead.pan);
            }
            (pos, yaw) = unicycle(pos, yaw, p.uav.airspeed_mps, step.command.yaw_rate, dt);
        }
        // The first three frames of the dropout (up to 0.2 s) hold the pan as the
        // paper does; the yaw-rate feed-forward of the held gimbal is 0.
        let (early, late) = pan_rates.split_at(3);
        assert!(early.iter().all(|r| r.abs() < 1e-12), "{method}: {early:?}");
        match method {
            Method::ProposedEst => {
                for (r, want) in late.iter().zip(&towards[3..]) {
                    assert!(r.abs() > 0.1, "{method}: pan rate {r}");
                    assert!(r.signum() == want.signum(), "{method}: pan rate {r} against {want}");
                }
            }
            _ => assert!(late.iter().all(|r| r.abs() < 1e-12), "{method}: {late:?}"),
        }
    }
}

/// A refused observation leaves the estimator and the controller unchanged;
/// `proposed+est` is a method by that name.
#[test]
fn proposed_est_refuses_bad_input_and_parses_by_name() {
    let m: Method = "proposed+est".parse().unwrap();
    assert_eq!(m, Method::ProposedEst);
    assert_eq!(serde_json::to_string(&m).unwrap(), "\"proposed+est\"");
    assert_eq!(Method::ALL.last(), Some(&Method::ProposedEst));
    let p = Params::default();
    let mut c = controller::build(m, &p);
    assert_eq!(c.name(), "proposed+est");
    assert!(c.target_estimate().is_none());
    let good = Observation {
        t: 0.0,
        pixel: Some(Pixel::new(10.0, -5.0)),
        attitude: Attitude::default(),
        gimbal: geometry::ideal_gimbal(p.alpha()),
        airspeed: p.uav.airspeed_mps,
        altitude: p.uav.altitude_m,
        gps_position: None,
        ground_velocity: None,
        wind: None,
    };
    let step = c.step(&good).unwrap();
    assert!(step.command.yaw_rate.is_finite() && step.command.yaw_rate.abs() <= p.uav.yaw_rate_max);
    let before = c.target_estimate().unwrap();
    let bad = Observation {
        t: 0.1,
        pixel: Some(Pixel::new(f64::NAN, 0.0)),
        ..good
    };
    assert!(c.step(&bad).is_err());
    assert_eq!(c.target_estimate(), Some(before));
}

/// The hardest right turn Eqs. 12-13 allow, from scenario `name`'s initial
/// condition (the paper's: the UAV 85 m west of the target, heading north):
/// its peak range in the first seconds and how long its first excursion
/// beyond R_M lasts (0 if none), metres and seconds. No controller flying
/// these limits can peak lower.
fn hardest_turn(name: &str) -> (f64, f64) {
    let s = Scenario::load(name).unwrap();
    let p = s.params();
    let r_m = p.perception.range_limit_m;
    let mut w = World::new(&s, 1);
    let mut u = 0.0;
    let mut peak = 0.0_f64;
    let (mut out_since, mut outside) = (None, 0.0);
    for _ in 0..400 {
        if w.time() > 8.0 {
            break;
        }
        let due = w.next_delivery_t();
        w.advance((due - w.time()).max(0.0));
        for f in w.take_frames() {
            u = enforce_yaw_limits(-p.uav.yaw_rate_max, u, p.uav.yaw_rate_max, p.uav.yaw_rate_step_max);
            w.apply(&Command {
                yaw_rate: u,
                ..Command::default()
            });
            if f.truth.t <= 4.0 {
                peak = peak.max(f.truth.range_m);
            }
            match (out_since, f.truth.range_m > r_m) {
                (None, true) if outside == 0.0 => out_since = Some(f.truth.t),
                (Some(t0), false) => {
                    outside = f.truth.t - t0;
                    out_since = None;
                }
                _ => {}
            }
        }
    }
    (peak, outside)
}

/// The largest true range of a run after `t0` seconds, metres.
fn max_range_after(run: &keepsight::sim::Run, t0: f64) -> f64 {
    run.records
        .iter()
        .filter(|r| r.t > t0)
        .map(|r| r.truth.range_m)
        .fold(0.0, f64::max)
}

/// `paper-4.2` at the default seed. No controller can avoid the first
/// excursion: even the hardest right turn from the initial condition peaks
/// beyond R_M (about 100.8 m). `proposed+est` stays within 1.5 m of that
/// bound, is never beyond R_M after the turn-in (t > 6 s) and fewer
/// excursions than the paper's method; its velocity estimate settles
/// within 1 m/s RMS.
#[test]
fn paper_4_2_only_the_unavoidable_turn_in_excursion() {
    let (bound, _) = hardest_turn("paper-4.2");
    let s = Scenario::load("paper-4.2").unwrap();
    assert!(bound > s.params().perception.range_limit_m, "the bound {bound}");
    let est = run(&s, Method::ProposedEst, 1);
    let sum = summarize(&est);
    let r_m = s.params().perception.range_limit_m;
    let late = max_range_after(&est, 6.0);
    assert!(late <= r_m, "beyond R_M after the turn-in: {late} m");
    assert!(
        sum.max_range_m <= bound + 1.5,
        "peak {} vs bound {bound}",
        sum.max_range_m
    );
    assert!(sum.excursions <= 1, "{:?}", sum.excursion_list);
    let v = sum.velocity_rms_error_settled_mps.unwrap();
    assert!(v < 1.0, "velocity RMS error {v} m/s");
    let paper = summarize(&run(&s, Method::Proposed, 1));
    assert!(
        paper.excursions > sum.excursions,
        "{} vs {}",
        paper.excursions,
        sum.excursions
    );
}

/// `fast-11` (11 m/s, beyond anything the paper tried) at the default seed:
/// after the turn-in, which no controller avoids (the hardest right turn
/// peaks past R_M too), `proposed+est` escorts the target and never leaves
/// the range again; the turn-in excursion lasts at most 0.5 s longer than
/// the hardest turn's. The paper's method leaves the range on every lap.
#[test]
fn fast_11_only_the_unavoidable_turn_in_excursion() {
    let (bound, bound_s) = hardest_turn("fast-11");
    let s = Scenario::load("fast-11").unwrap();
    let r_m = s.params().perception.range_limit_m;
    assert!(bound > r_m, "the bound {bound}");
    let est = run(&s, Method::ProposedEst, 1);
    let sum = summarize(&est);
    assert_eq!(sum.excursions, 1, "{:?}", sum.excursion_list);
    let first = &sum.excursion_list[0];
    println!("fast-11 turn-in: {first:?}; the hardest turn: peak {bound:.2} m, {bound_s:.3} s outside");
    assert!(first.start_s < 3.0, "{first:?}");
    assert!(
        first.duration_s <= bound_s + 0.5,
        "{first:?} vs the hardest turn's {bound_s} s"
    );
    assert!(
        sum.max_range_m <= bound + 1.5,
        "peak {} vs bound {bound}",
        sum.max_range_m
    );
    let escort = sum.mode_fractions.get("escort").copied().unwrap_or(0.0);
    assert!(escort > 0.9, "escort share {escort}: {:?}", sum.mode_fractions);
    let paper = summarize(&run(&s, Method::Proposed, 1));
    assert!(paper.excursions >= 5, "{:?}", paper.excursion_list);
    assert!(paper.longest_excursion_s > 2.0 * first.duration_s);
}

/// `fast-mixed` at the default seed: a target at 11-12 m/s that curves,
/// slows to 5 m/s and speeds up again. `proposed+est` escorts it while it is
/// fast, hands over to the paper's orbit while it is slow and takes it back:
/// after the turn-in it never leaves the range, and it keeps the target in
/// the image through the hand-overs (the gimbal points at the estimate
/// through dropouts).
#[test]
fn fast_mixed_hands_over_between_the_escort_and_the_orbit() {
    let s = Scenario::load("fast-mixed").unwrap();
    let r_m = s.params().perception.range_limit_m;
    let est = run(&s, Method::ProposedEst, 1);
    let sum = summarize(&est);
    let late = max_range_after(&est, 6.0);
    assert!(
        late <= r_m,
        "beyond R_M after the turn-in: {late} m, {:?}",
        sum.excursion_list
    );
    let share = |m: &str| sum.mode_fractions.get(m).copied().unwrap_or(0.0);
    assert!(share("escort") > 0.4, "{:?}", sum.mode_fractions);
    assert!(share("J1") > 0.2, "{:?}", sum.mode_fractions);
    assert!(share("lost") < 0.05, "{:?}", sum.mode_fractions);
    // Escort, orbit, escort: at least two hand-overs each way.
    let modes: Vec<_> = est.records.iter().filter_map(|r| r.step.map(|s| s.mode)).collect();
    let into_escort = modes
        .windows(2)
        .filter(|w| w[0] != keepsight::wire::Mode::Escort && w[1] == keepsight::wire::Mode::Escort)
        .count();
    assert!(into_escort >= 2, "{into_escort} starts of the escort");
    assert!(sum.frac_target_in_image > 0.95, "{}", sum.frac_target_in_image);
}

/// `paper-4.3` at the default seed: never beyond R_M (the paper reports
/// 109 m for its method).
#[test]
fn paper_4_3_never_beyond_the_range_limit() {
    let s = Scenario::load("paper-4.3").unwrap();
    let sum = summarize(&run(&s, Method::ProposedEst, 1));
    assert!(
        sum.max_range_m <= s.params().perception.range_limit_m,
        "max R {} m, excursions {:?}",
        sum.max_range_m,
        sum.excursion_list
    );
    assert_eq!(sum.excursions, 0);
    let v = sum.velocity_rms_error_settled_mps.unwrap();
    assert!(v < 1.5, "velocity RMS error {v} m/s");
}

/// The one wind-sweep cell of `proposed+est` on `scenario` with `speed`
/// m/s blowing from the north and `turbulence`, seed 1, case (c).
fn one_cell(scenario: &str, speed: f64, turbulence: keepsight::sim::wind::Turbulence) -> keepsight::sim::sweep::Cell {
    let s = Scenario::load(scenario).unwrap();
    let mut cells =
        keepsight::sim::sweep::cells(&[s], &[speed], 1, &[turbulence], &[1], &[Method::ProposedEst], None).unwrap();
    assert_eq!(cells.len(), 1);
    assert_eq!(cells[0].wind.from_deg, 0.0);
    cells.pop().unwrap()
}

/// Gusts alone (paper-4.3, no mean wind, moderate Dryden turbulence, case
/// (c), seed 1) keep `proposed+est` near the range: case (c)'s estimate reads
/// the gusts as target motion, so the escort starts and stops around the 9 m/s
/// phase; it must hand back to the orbit only when the orbit sees the target
/// (on the UAV's right), and fly a detection on the left round with the
/// escort law. Before that, the hand-back left the target on the left, the
/// paper's MPC flew its lost-target circle with the target in the image for
/// a minute, and the guard had to fetch it three times: max R 1.89 R_M, 11 %
/// of the time outside after 10 s, 10 % of the frames in `lost`, 5 % in
/// `return`. A stub detector could not show this: the loss comes from the
/// true camera geometry and the filter's reading of real gusts.
#[test]
fn gusts_alone_do_not_lose_the_target_at_the_escort_hand_back() {
    use keepsight::sim::sweep;
    use keepsight::sim::wind::Turbulence;
    let cells = vec![one_cell("paper-4.3", 0.0, Turbulence::Moderate)];
    let r_m = cells[0].scenario.params().perception.range_limit_m;
    let rows = sweep::run_cells(&cells, 1, &|_, _| {});
    let row = &rows[0];
    let sum = &row.summary;
    let share = |m: &str| sum.mode_fractions.get(m).copied().unwrap_or(0.0);
    // The escort does run (the gusts push the estimate past the threshold).
    assert!(share("escort") > 0.02, "{:?}", sum.mode_fractions);
    assert!(
        sum.max_range_m <= 1.3 * r_m,
        "max R {:.1} m beyond 1.3 R_M, {:?}",
        sum.max_range_m,
        sum.mode_fractions
    );
    // 1.3 % with Eq. 9's pan throughout, 2.1 % with the look-ahead pan on
    // steep detections: the orbit's own gusty excursions at 420-435 s
    // (mode J1, the target in the image) last 10 s instead of 6; the
    // trajectories part there, not at a hand-back. 11 % before the fix.
    assert!(
        row.frac_outside_settled <= 0.03,
        "{:.3} outside after 10 s",
        row.frac_outside_settled
    );
    assert_eq!(share("return"), 0.0, "the guard had to act: {:?}", sum.mode_fractions);
    // Still air's single-frame dropouts alone are 3.6 % `lost` here.
    assert!(share("lost") < 0.05, "{:?}", sum.mode_fractions);
}

/// Case (b) in gusts: the prediction needs the wind the UAV flies in now,
/// and the station's 3 s filter on ground velocity minus air velocity
/// follows moderate Dryden gusts (about 2.5 m/s per axis, a 12.6 s
/// correlation time at 50 m and 16 m/s) where the 10 s filter it had
/// before smoothed them away. On paper-4.1 with 4 m/s from the north and
/// moderate gusts (seed 1, the default sensor errors) the RMS error of the
/// wind estimate after 10 s is 1.41 m/s against 1.96 m/s with 10 s; over
/// the goal sweep's moderate cells, 1.55 against 2.16 m/s, and 41 cells
/// above 2 % outside R_M instead of 73 (`docs/REPRODUCTION.md`).
#[test]
fn the_ground_velocity_wind_follows_the_gusts() {
    use keepsight::sim::sweep::{self, AirData};
    use keepsight::sim::wind::Turbulence;
    let cells = sweep::with_air_data(vec![one_cell("paper-4.1", 4.0, Turbulence::Moderate)], AirData::Ground).unwrap();
    let error = |time_s: f64| {
        let mut cell = cells[0].clone();
        let mut spec = cell.scenario.spec().clone();
        spec.params.wind.time_s = time_s;
        cell.scenario = Scenario::from_spec(spec).unwrap();
        let rows = sweep::run_cells(&[cell], 1, &|_, _| {});
        rows[0].wind_rms_error_mps.expect("a wind estimate in case (b)")
    };
    let default = keepsight::config::Params::default().wind.time_s;
    let (ours, slow) = (error(default), error(10.0));
    eprintln!("wind RMS error: {ours:.2} m/s at {default} s, {slow:.2} m/s at 10 s");
    assert!(ours < 1.6, "{ours:.2} m/s");
    assert!(ours < 0.85 * slow, "{ours:.2} m/s against {slow:.2} m/s with 10 s");
}

/// The escort's weave in a stiff wind passes the target under the banked
/// wing. On paper-4.1 with 8 m/s from the north (the target at 10.6 m/s
/// through the air, so the escort flies 99 % of the run), Eq. 9's pan read
/// the small pixel offset of a steep target, started its half turn only
/// after the target had crossed the body's nadir, and lost the target for
/// about a second every weave: 92.7 % of the frames in the image.
/// keepsight's look-ahead pan (`gimbal::follow`) keeps 99.2 %. The loss
/// comes from the true camera geometry, the tilt stop and the pan's rate
/// limit in the simulator, which no stub of the camera would reproduce.
#[test]
fn the_camera_keeps_the_target_under_the_escorts_banked_wing() {
    use keepsight::sim::sweep;
    use keepsight::sim::wind::Turbulence;
    let cells = vec![one_cell("paper-4.1", 8.0, Turbulence::None)];
    assert_eq!(cells[0].wind.from_deg, 0.0);
    let rows = sweep::run_cells(&cells, 1, &|_, _| {});
    let sum = &rows[0].summary;
    let escort = sum.mode_fractions.get("escort").copied().unwrap_or(0.0);
    assert!(escort > 0.9, "{:?}", sum.mode_fractions);
    assert!(
        sum.frac_target_in_image >= 0.985,
        "target in the image in {:.1} % of the frames",
        100.0 * sum.frac_target_in_image
    );
    assert!(sum.max_range_m <= sum.range_limit_m, "max R {:.1} m", sum.max_range_m);
}

/// The station fills the samples' estimated target velocity, its 1-sigma and
/// the estimated target position from `proposed+est`: a real `keepsight
/// demo` process (station and one simulated vehicle over Zenoh on
/// loopback) records a short session, and the estimate in the recording
/// follows the simulator's truth target.
#[test]
fn the_station_reports_the_estimate_of_proposed_est() {
    let dir = tempfile::tempdir().unwrap();
    let port = std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port();
    let listen = format!("tcp/127.0.0.1:{port}");
    let prefix = format!("est{}", std::process::id());
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_keepsight"))
        .args([
            "demo",
            "--headless",
            "--vehicles",
            "1",
            "--duration",
            "12",
            "--speed",
            "4",
        ])
        .args([
            "--method",
            "proposed+est",
            "--listen",
            &listen,
            "--prefix",
            &prefix,
            "--record",
        ])
        .arg(dir.path())
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "demo failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let samples: Vec<keepsight::telemetry::Sample> = keepsight::record::read_all(dir.path())
        .unwrap()
        .into_iter()
        .filter_map(|e| match e.event {
            keepsight::record::Event::Sample(s) => Some(*s),
            _ => None,
        })
        .collect();
    assert!(samples.len() >= 100, "{} samples", samples.len());
    // After the filter settles (t > 6 s): every sample with a detection
    // carries a finite estimate, near the truth.
    let late: Vec<_> = samples.iter().filter(|s| s.t > 6.0 && s.pixel.is_some()).collect();
    assert!(late.len() >= 40, "{} late samples", late.len());
    for s in &late {
        let v = s.target_velocity.expect("target_velocity");
        let sd = s.target_velocity_std.expect("target_velocity_std");
        assert!(
            v.iter().all(|x| x.is_finite()) && sd.is_finite() && sd > 0.0 && sd < 3.0,
            "{v:?} {sd}"
        );
        let (est, truth) = (s.target_xy_estimate.expect("estimate"), s.target_xy.expect("truth"));
        let miss = (est[0] - truth[0]).hypot(est[1] - truth[1]);
        assert!(miss < 10.0, "estimated target {miss} m from the truth at t = {}", s.t);
    }
    // The truth velocity from the truth track, against the estimate.
    let (a, b) = (late[0], late[late.len() - 1]);
    let (ta, tb) = (a.target_xy.unwrap(), b.target_xy.unwrap());
    let truth_v = [(tb[0] - ta[0]) / (b.t - a.t), (tb[1] - ta[1]) / (b.t - a.t)];
    let est_v = b.target_velocity.unwrap();
    let err = (est_v[0] - truth_v[0]).hypot(est_v[1] - truth_v[1]);
    assert!(err < 1.5, "estimate {est_v:?} vs truth {truth_v:?}");
}

/// In a steady wind the UAV moves at `V_t e_psi + w` over the ground: the
/// extended rate with the target's velocity RELATIVE TO THE AIR MASS
/// (`TargetMotion::air_relative`) equals the central difference of the
/// truth pixel, as Eq. 8 does in still air; the ground velocity alone
/// (the wind ignored) misses it.
#[test]
fn wind_aware_model_matches_the_truth_geometry_in_steady_wind() {
    let p = Params::default();
    let m = ModelParams::nominal(&p);
    let (v, h) = (m.airspeed, m.altitude);
    let dt = 1e-4;
    let mut checked = 0;
    for &wind in &[[0.0, 8.0], [-5.0, -3.0], [6.0, -6.0]] {
        for &(target, yaw, w) in &[
            ([10.0, -60.0], 0.0, -0.2),
            ([-25.0, -85.0], 0.7, 0.3),
            ([30.0, -50.0], -1.2, -0.45),
        ] {
            for &vt in &[[9.0, 0.0], [-4.0, 7.0], [0.0, 0.0]] {
                let at = |t: f64| {
                    let (pos, psi) = unicycle([0.0, 0.0], yaw, v, w, t);
                    let pos = [pos[0] + wind[0] * t, pos[1] + wind[1] * t];
                    let tg = [target[0] + vt[0] * t, target[1] + vt[1] * t];
                    truth_pixel(pos, psi, h, tg, m.focal_px, m.alpha)
                };
                let (Some(s), Some(a), Some(b)) = (at(0.0), at(dt), at(-dt)) else {
                    continue;
                };
                let fd = [(a.u - b.u) / (2.0 * dt), (a.v - b.v) / (2.0 * dt)];
                let got = m.rate_moving(s, w, TargetMotion::air_relative(vt, wind, yaw));
                for i in 0..2 {
                    assert_close(
                        got[i],
                        fd[i],
                        1e-5,
                        1e-3,
                        &format!("axis {i}, s2 {s:?}, v_t {vt:?}, w {wind:?}"),
                    );
                }
                let ground = m.rate_moving(s, w, TargetMotion::from_world(vt, yaw));
                let miss = (ground[0] - fd[0]).hypot(ground[1] - fd[1]);
                assert!(miss > 1.0, "the wind is not negligible here: {miss}");
                checked += 1;
            }
        }
    }
    assert!(checked >= 20, "only {checked} configurations checked");
}

/// A 60 s closed loop of `proposed+est` in a steady 6 m/s wind from the
/// south-west, with the default sensor errors, in the three cases of
/// `controller::wind`. After 30 s the station's wind estimate is within
/// these bounds of the true air-mass velocity: (a) with the autopilot's
/// wind in the observation (0.3 m/s white noise per axis, 5 s lag) the
/// mean error below 0.2 m/s and the RMS below 0.6 m/s; (b) with the ground
/// velocity only, the mean below 0.45 m/s (the heading's 1 deg bias alone
/// makes 0.28 m/s at 16 m/s) and the RMS below 0.5 m/s. (c) With neither
/// there is no wind estimate, and the target estimate is of the velocity
/// relative to the air mass, within 1 m/s RMS of `v_T - w` after 10 s.
#[test]
fn the_wind_estimate_converges_with_the_autopilot_wind_and_with_ground_velocity_only() {
    let scenario = |sensors: &str| {
        let text = format!(
            "duration_s = 60.0\n[wind]\nspeed_mps = 6.0\nfrom_deg = 225.0\n[sensors]\n{sensors}\n[target]\n[[target.segments]]\nduration_s = 60.0\nspeed_mps = 5.0\nturn_rate_radps = 0.02\n"
        );
        Scenario::from_toml(&text, "input", "wind-cases").unwrap()
    };
    let errors = |sensors: &str| {
        let r = run(&scenario(sensors), Method::ProposedEst, 4);
        let late: Vec<_> = r.records.iter().filter(|x| x.t >= 30.0).collect();
        assert!(late.len() > 400);
        let errs: Vec<[f64; 2]> = late
            .iter()
            .map(|x| {
                let w = x.wind_estimate.expect("a wind estimate").wind;
                [w[0] - x.truth.wind[0], w[1] - x.truth.wind[1]]
            })
            .collect();
        let n = errs.len() as f64;
        let mean = [
            errs.iter().map(|e| e[0]).sum::<f64>() / n,
            errs.iter().map(|e| e[1]).sum::<f64>() / n,
        ];
        let rms = (errs.iter().map(|e| e[0] * e[0] + e[1] * e[1]).sum::<f64>() / n).sqrt();
        (mean[0].hypot(mean[1]), rms, r)
    };
    let (mean, rms, _) = errors("wind_estimate = true");
    eprintln!("(a) autopilot wind: mean error {mean:.3} m/s, RMS {rms:.3} m/s");
    assert!(mean < 0.2 && rms < 0.6, "autopilot wind: mean {mean} rms {rms}");
    let (mean, rms, run_b) = errors("ground_velocity = true");
    eprintln!("(b) ground velocity: mean error {mean:.3} m/s, RMS {rms:.3} m/s");
    assert!(mean < 0.45 && rms < 0.5, "ground velocity: mean {mean} rms {rms}");
    // (b) tracks the target over the ground.
    let sum_b = summarize(&run_b);
    let vel_b = sum_b.velocity_rms_error_settled_mps.unwrap();
    assert!(vel_b < 1.0, "ground velocity of the target: {vel_b}");
    let plain = run(&scenario(""), Method::ProposedEst, 4);
    assert!(plain.records.iter().all(|x| x.wind_estimate.is_none()));
    assert!(
        plain
            .records
            .iter()
            .filter_map(|x| x.estimate)
            .all(|e| e.wind.is_none())
    );
    let vel_c = summarize(&plain).velocity_rms_error_settled_mps.unwrap();
    eprintln!("target velocity RMS error: (b) {vel_b:.3} m/s over the ground, (c) {vel_c:.3} m/s through the air");
    assert!(vel_c < 1.0, "air-relative velocity of the target: {vel_c}");
}
