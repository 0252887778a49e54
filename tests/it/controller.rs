//! The controllers behind `controller::build`: equilibrium of every method,
//! Eq. 8 against the truth geometry, Eqs. 12-13 on random states, the
//! switching table, bad numbers, the solver's fallback and the warm start.

use crate::util::assert_close;
use keepsight::config::{Params, SwitchReading};
use keepsight::controller::costs::{CostKind, Problem};
use keepsight::controller::mpc::{Mpc, Variant};
use keepsight::controller::solver::{MpcSolver, clip_sequence};
use keepsight::controller::switching::Switch;
use keepsight::controller::{self, Controller, Method, Observation, SolveOutcome, lsm};
use keepsight::geometry::{self, Attitude, GimbalAngles, Pixel};
use keepsight::model::ModelParams;
use keepsight::wire::Mode;
use nalgebra::Vector3;
use proptest::prelude::*;

/// A frame taken in the ideal state (level, pan -pi/2, tilt -alpha), so
/// that the measured pixel is `s2` itself; heading east at `(0, R_d)`
/// north of a target at the origin.
fn ideal_obs(p: &Params, s2: Pixel, t: f64) -> Observation {
    Observation {
        t,
        pixel: Some(s2),
        attitude: Attitude::default(),
        gimbal: geometry::ideal_gimbal(p.alpha()),
        airspeed: p.uav.airspeed_mps,
        altitude: p.uav.altitude_m,
        gps_position: Some([0.0, p.perception.desired_radius_m]),
        ground_velocity: None,
        wind: None,
    }
}

/// The pixel of a ground target at `target` (ENU, z = 0) seen from a UAV at
/// `pos` (ENU, altitude `h`), heading `yaw`, level, with the gimbal in the
/// ideal state.
pub fn truth_pixel(pos: [f64; 2], yaw: f64, h: f64, target: [f64; 2], f: f64, alpha: f64) -> Option<Pixel> {
    let r = geometry::world_from_camera(
        Attitude {
            roll: 0.0,
            pitch: 0.0,
            yaw,
        },
        geometry::ideal_gimbal(alpha),
    );
    let d = Vector3::new(target[0] - pos[0], target[1] - pos[1], -h);
    geometry::project(r.transpose() * d, f)
}

/// Exact unicycle kinematics over `dt` at constant yaw rate `w` and speed `v`.
pub fn unicycle(pos: [f64; 2], yaw: f64, v: f64, w: f64, dt: f64) -> ([f64; 2], f64) {
    if w.abs() < 1e-12 {
        return ([pos[0] + v * dt * yaw.cos(), pos[1] + v * dt * yaw.sin()], yaw);
    }
    let y1 = yaw + w * dt;
    (
        [
            pos[0] + v / w * (y1.sin() - yaw.sin()),
            pos[1] - v / w * (y1.cos() - yaw.cos()),
        ],
        y1,
    )
}

#[test]
fn every_method_commands_the_equilibrium_at_the_ideal_state() {
    let p = Params::default();
    let m = ModelParams::nominal(&p);
    let ueq = -p.uav.airspeed_mps / p.perception.desired_radius_m;
    let dt = p.mpc.dt_s;
    for method in Method::ALL {
        let mut c = controller::build(method, &p);
        c.prime(ueq);
        let step = c.step(&ideal_obs(&p, Pixel::default(), 0.0)).unwrap();
        assert_close(step.command.yaw_rate, ueq, 0.01, 0.0, method.as_str());
        if matches!(method, Method::Pbvs | Method::PbvsWind) {
            // PBVS flies on positions: follow the truth geometry instead.
            let (mut pos, mut yaw) = ([0.0, p.perception.desired_radius_m], 0.0);
            let mut u = step.command.yaw_rate;
            for k in 1..=100 {
                (pos, yaw) = unicycle(pos, yaw, p.uav.airspeed_mps, u, dt);
                let px = truth_pixel(pos, yaw, p.uav.altitude_m, [0.0, 0.0], m.focal_px, m.alpha).unwrap();
                assert!(px.norm() < 1.0, "pbvs step {k}: pixel {px:?}");
                let obs = Observation {
                    pixel: Some(px),
                    attitude: Attitude {
                        yaw,
                        ..Attitude::default()
                    },
                    gps_position: Some(pos),
                    ..ideal_obs(&p, px, f64::from(k) * dt)
                };
                u = c.step(&obs).unwrap().command.yaw_rate;
                assert_close(u, ueq, 0.01, 0.0, "pbvs along the orbit");
            }
            continue;
        }
        let mut s2 = Pixel::default();
        let mut u = step.command.yaw_rate;
        let mut yaw = 0.0;
        for k in 1..=100 {
            s2 = m.step(s2, u, dt);
            // The heading turns with the commands (the estimator of
            // `proposed+est` reads it; the ideal-state pixel does not).
            yaw += u * dt;
            assert!(s2.norm() < 1.0, "{method} step {k}: s2 {s2:?}");
            let obs = Observation {
                attitude: Attitude {
                    yaw,
                    ..Attitude::default()
                },
                ..ideal_obs(&p, s2, f64::from(k) * dt)
            };
            let st = c.step(&obs).unwrap();
            u = st.command.yaw_rate;
            assert_close(u, ueq, 0.01, 0.0, method.as_str());
        }
    }
}

#[test]
fn a_target_drifting_outward_turns_the_uav_towards_it() {
    let p = Params::default();
    let ueq = -p.uav.airspeed_mps / p.perception.desired_radius_m;
    for method in [Method::Proposed, Method::P1soft] {
        // Farther than R_d: the target sits above the centre (v2 < 0); the UAV
        // must turn harder right (more negative yaw rate, target on the right).
        let mut c = controller::build(method, &p);
        c.prime(ueq);
        let far = c.step(&ideal_obs(&p, Pixel::new(0.0, -80.0), 0.0)).unwrap();
        assert!(far.command.yaw_rate < ueq - 1e-3, "{method}: {far:?}");
        // Nearer: ease the turn.
        let mut c = controller::build(method, &p);
        c.prime(ueq);
        let near = c.step(&ideal_obs(&p, Pixel::new(0.0, 80.0), 0.0)).unwrap();
        assert!(near.command.yaw_rate > ueq + 1e-3, "{method}: {near:?}");
    }
}

#[test]
fn eq8_matches_the_truth_geometry_near_the_ideal_state() {
    let p = Params::default();
    let (h, v) = (p.uav.altitude_m, p.uav.airspeed_mps);
    let m = ModelParams::nominal(&p);
    let ueq = m.equilibrium_yaw_rate();
    let dt = 1e-4;
    for &(pos, yaw) in &[
        ([0.0, 70.0], 0.0),
        ([4.0, 73.0], 0.06),
        ([-3.0, 66.0], -0.08),
        ([10.0, 80.0], 0.15),
    ] {
        for &w in &[ueq, ueq + 0.1, ueq - 0.15, 0.0] {
            let s = truth_pixel(pos, yaw, h, [0.0, 0.0], m.focal_px, m.alpha).unwrap();
            let (pa, ya) = unicycle(pos, yaw, v, w, dt);
            let (pb, yb) = unicycle(pos, yaw, v, w, -dt);
            let a = truth_pixel(pa, ya, h, [0.0, 0.0], m.focal_px, m.alpha).unwrap();
            let b = truth_pixel(pb, yb, h, [0.0, 0.0], m.focal_px, m.alpha).unwrap();
            let fd = [(a.u - b.u) / (2.0 * dt), (a.v - b.v) / (2.0 * dt)];
            let model = m.rate(s, w);
            // Central differences of a smooth map over 1e-4 s: 1e-5 relative
            // plus 1e-3 px/s.
            assert_close(model[0], fd[0], 1e-5, 1e-3, "u2_dot");
            assert_close(model[1], fd[1], 1e-5, 1e-3, "v2_dot");
        }
    }
}

fn obs_strategy() -> impl Strategy<Value = (Observation, f64)> {
    (
        (
            -640.0..640.0_f64,
            -360.0..360.0_f64,
            -0.7..0.7_f64,
            -0.4..0.4_f64,
            -3.2..3.2_f64,
        ),
        (-3.2..3.2_f64, -1.55..0.17_f64, 10.0..25.0_f64, 20.0..200.0_f64),
        (
            -0.5..0.5_f64,
            -300.0..300.0_f64,
            -300.0..300.0_f64,
            proptest::bool::weighted(0.9),
        ),
    )
        .prop_map(
            |((u, v, roll, pitch, yaw), (pan, tilt, airspeed, altitude), (prev, x, y, seen))| {
                (
                    Observation {
                        t: 0.0,
                        pixel: seen.then_some(Pixel::new(u, v)),
                        attitude: Attitude { roll, pitch, yaw },
                        gimbal: GimbalAngles { pan, tilt },
                        airspeed,
                        altitude,
                        gps_position: Some([x, y]),
                        ground_velocity: None,
                        wind: None,
                    },
                    prev,
                )
            },
        )
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 48, ..ProptestConfig::default() })]

    /// Eqs. 12 and 13 hold to 1e-12 for every command of every method, on
    /// random states inside and outside the perception range.
    #[test]
    fn every_command_satisfies_eqs_12_and_13((obs, prev) in obs_strategy()) {
        let p = Params::default();
        let (u_max, a_max) = (p.uav.yaw_rate_max, p.uav.yaw_rate_step_max);
        for method in Method::ALL {
            let mut c = controller::build(method, &p);
            c.prime(prev);
            let mut last = prev;
            for k in 0..3 {
                let o = Observation { t: f64::from(k) * p.mpc.dt_s, ..obs };
                let s = c.step(&o).unwrap();
                let u = s.command.yaw_rate;
                prop_assert!(u.abs() <= u_max + 1e-12, "{method}: |{u}| > u_max");
                prop_assert!((u - last).abs() <= a_max + 1e-12, "{method}: {last} -> {u}");
                prop_assert!(s.command.pan_rate.abs() <= p.gimbal.pan_rate_max);
                prop_assert!(s.command.tilt_rate.abs() <= p.gimbal.tilt_rate_max);
                last = u;
            }
        }
    }

    /// The switching counter follows an independent transcription of
    /// Eqs. 40-43 in both readings.
    #[test]
    fn switching_follows_eqs_40_to_43(
        g1 in proptest::collection::vec(prop_oneof![-1.0..1.0_f64, Just(0.0)], 1..60),
        n_max in 1u32..7,
        literal in proptest::bool::ANY,
    ) {
        let reading = if literal { SwitchReading::Literal } else { SwitchReading::Default };
        let mut s = Switch::new(n_max, reading);
        let mut n1 = 0u32;
        for (k, &g) in g1.iter().enumerate() {
            n1 = if k == 0 {
                if g < 0.0 { n_max } else { 0 } // Eq. 43
            } else if g <= 0.0 {
                (n1 + 1).min(n_max) // Eqs. 41-42
            } else {
                0
            };
            let expect = match (n1, literal) {
                (0, false) => Mode::Jg,
                (0, true) => Mode::J1,
                (n, false) if n == n_max => Mode::J1,
                (n, true) if n == n_max => Mode::Jg,
                _ => Mode::J2,
            };
            prop_assert_eq!(s.update(g), (n1, expect), "step {} g1 {}", k, g);
        }
    }

    /// Any finite observation gives a finite, bounded command or an `Err`.
    #[test]
    fn any_finite_observation_gives_a_bounded_command(
        vals in proptest::collection::vec(prop_oneof![
            -1e6..1e6_f64, -2.0..2.0_f64, Just(0.0), Just(f64::MAX), Just(f64::MIN_POSITIVE)
        ], 11),
        seen in proptest::bool::ANY,
    ) {
        let p = Params::default();
        let obs = Observation {
            t: vals[0],
            pixel: seen.then_some(Pixel::new(vals[1], vals[2])),
            attitude: Attitude { roll: vals[3], pitch: vals[4], yaw: vals[5] },
            gimbal: GimbalAngles { pan: vals[6], tilt: vals[7] },
            airspeed: vals[8].abs(),
            altitude: vals[9].abs(),
            gps_position: Some([vals[10], vals[1]]),
            ground_velocity: None,
            wind: None,
        };
        for method in Method::ALL {
            let mut c = controller::build(method, &p);
            if let Ok(s) = c.step(&obs) {
                let cmd = s.command;
                prop_assert!(cmd.yaw_rate.is_finite() && cmd.yaw_rate.abs() <= p.uav.yaw_rate_max);
                prop_assert!(cmd.pan_rate.is_finite() && cmd.pan_rate.abs() <= p.gimbal.pan_rate_max);
                prop_assert!(cmd.tilt_rate.is_finite() && cmd.tilt_rate.abs() <= p.gimbal.tilt_rate_max);
            }
        }
    }

    /// A non-finite or out-of-image observation is refused.
    #[test]
    fn non_finite_or_out_of_image_is_refused(
        (obs, _) in obs_strategy(),
        field in 0usize..9,
        bad in prop_oneof![Just(f64::NAN), Just(f64::INFINITY), Just(f64::NEG_INFINITY)],
    ) {
        let p = Params::default();
        let mut o = obs;
        let px = o.pixel.unwrap_or_default();
        match field {
            0 => o.pixel = Some(Pixel::new(bad, px.v)),
            1 => o.pixel = Some(Pixel::new(px.u, bad)),
            2 => o.attitude.roll = bad,
            3 => o.attitude.pitch = bad,
            4 => o.gimbal.tilt = bad,
            5 => o.airspeed = bad,
            6 => o.altitude = bad,
            7 => o.pixel = Some(Pixel::new(700.0, px.v)),
            _ => o.pixel = Some(Pixel::new(px.u, -400.0)),
        }
        for method in Method::ALL {
            let mut c = controller::build(method, &p);
            prop_assert!(c.step(&o).is_err(), "{} accepted field {}", method, field);
        }
    }
}

#[test]
fn out_of_time_returns_the_clipped_shifted_warm_start() {
    let mut p = Params::default();
    p.solver.deadline_us = 1;
    p.validate().unwrap();
    let m = ModelParams::nominal(&p);
    let (u_max, a_max) = (p.uav.yaw_rate_max, p.uav.yaw_rate_step_max);
    let s2 = Pixel::new(180.0, -90.0);
    let mut c = Mpc::new(&p, Variant::Switching);
    // First step: the LSM warm start (Eq. 31), clipped.
    let mut warm = vec![0.0; p.mpc.horizon];
    lsm::lsm_sequence(&m, s2, 0.0, &p, &mut warm);
    clip_sequence(&mut warm, 0.0, u_max, a_max);
    let first = c.step(&ideal_obs(&p, s2, 0.0)).unwrap();
    assert_eq!(first.solve.outcome, SolveOutcome::OutOfTime, "{first:?}");
    assert!(first.solve.fallback && first.mode == Mode::Fallback);
    assert_eq!(first.command.yaw_rate, warm[0]);
    assert!(first.command.yaw_rate.abs() <= u_max && first.command.yaw_rate.abs() <= a_max + 1e-12);
    // Second step: that sequence shifted by one (Eq. 32), clipped again.
    warm.copy_within(1.., 0);
    clip_sequence(&mut warm, first.command.yaw_rate, u_max, a_max);
    let second = c.step(&ideal_obs(&p, s2, p.mpc.dt_s)).unwrap();
    assert!(second.solve.fallback && second.mode == Mode::Fallback, "{second:?}");
    assert_eq!(second.command.yaw_rate, warm[0]);
    assert!((second.command.yaw_rate - first.command.yaw_rate).abs() <= a_max + 1e-12);
}

#[test]
fn a_lost_target_flies_the_safe_orbit_and_restarts_from_lsm() {
    let p = Params::default();
    let ueq = -p.uav.airspeed_mps / p.perception.desired_radius_m;
    let mut c = Mpc::new(&p, Variant::Switching);
    c.prime(ueq);
    let lost = Observation {
        pixel: None,
        ..ideal_obs(&p, Pixel::default(), 0.0)
    };
    let s = c.step(&lost).unwrap();
    assert_eq!(s.mode, Mode::Lost);
    assert_close(s.command.yaw_rate, ueq, 1e-12, 0.0, "safe orbit");
    assert_eq!((s.command.pan_rate, s.command.tilt_rate), (0.0, 0.0));
    assert!(!c.has_warm_start());
    let back = c.step(&ideal_obs(&p, Pixel::new(50.0, 20.0), 0.1)).unwrap();
    assert!(back.ideal_pixel.is_some() && back.n1.is_some());
}

#[test]
fn warm_starts_take_fewer_iterations_than_cold_starts() {
    let mut p = Params::default();
    // Generous deadline so that iteration counts, not the clock, decide.
    p.solver.deadline_us = 1_000_000;
    let m = ModelParams::nominal(&p);
    let dt = p.mpc.dt_s;
    let mut c = Mpc::new(&p, Variant::Switching);
    let mut cold = MpcSolver::new(&p);
    let mut s2 = Pixel::new(150.0, -70.0);
    let mut previous = m.equilibrium_yaw_rate();
    c.prime(previous);
    let (mut warm_iters, mut cold_iters) = (Vec::new(), Vec::new());
    for k in 0..40 {
        let st = c.step(&ideal_obs(&p, s2, f64::from(k) * dt)).unwrap();
        assert!(!st.solve.fallback, "step {k}: {st:?}");
        let kind = match st.mode {
            Mode::J2 => CostKind::J2,
            Mode::Jg => CostKind::Jg,
            _ => CostKind::J1,
        };
        let problem = Problem {
            model: m,
            start: s2,
            previous,
            kind,
            motion: Default::default(),
        };
        let mut u = vec![0.0; p.mpc.horizon];
        let cs = cold.solve(&problem, &mut u);
        if k >= 1 {
            warm_iters.push(st.solve.iterations as f64);
            cold_iters.push(cs.iterations as f64);
        }
        previous = st.command.yaw_rate;
        s2 = m.step(s2, previous, dt);
    }
    let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len() as f64;
    let (w, co) = (mean(&warm_iters), mean(&cold_iters));
    println!("mean inner iterations over steps 2..40: warm {w:.1}, cold {co:.1}");
    assert!(w < co, "warm {w} vs cold {co}");
}

#[test]
fn the_cost_follows_the_configured_reading_of_eq_40() {
    let mut p = Params::default();
    let ueq = -p.uav.airspeed_mps / p.perception.desired_radius_m;
    // Inside the range at the first frame: n1 starts at n_max (Eq. 43).
    let inside = ideal_obs(&p, Pixel::default(), 0.0);
    // Far above the centre: beyond R_M.
    let outside = ideal_obs(&p, Pixel::new(0.0, -200.0), 0.0);
    let g1 = controller::perceive(&outside, &p).unwrap().1.g1;
    assert!(g1 > 0.0, "the outside frame must be outside, g1 = {g1}");
    let mode_of = |p: &Params, obs: &Observation, method: Method| {
        let mut c = controller::build(method, p);
        c.prime(ueq);
        let s = c.step(obs).unwrap();
        (s.mode, s.n1)
    };
    assert_eq!(mode_of(&p, &inside, Method::Proposed), (Mode::J1, Some(p.mpc.n_max)));
    assert_eq!(mode_of(&p, &outside, Method::Proposed), (Mode::Jg, Some(0)));
    assert_eq!(mode_of(&p, &inside, Method::P1soft), (Mode::P1Soft, None));
    assert_eq!(mode_of(&p, &outside, Method::P1soft), (Mode::P1Soft, None));
    p.mpc.switching = SwitchReading::Literal;
    assert_eq!(mode_of(&p, &inside, Method::Proposed), (Mode::Jg, Some(p.mpc.n_max)));
    assert_eq!(mode_of(&p, &outside, Method::Proposed), (Mode::J1, Some(0)));
    // Back inside after one frame outside: J_2 in both readings.
    for reading in [SwitchReading::Default, SwitchReading::Literal] {
        p.mpc.switching = reading;
        let mut c = controller::build(Method::Proposed, &p);
        c.prime(ueq);
        c.step(&outside).unwrap();
        let back = c.step(&inside).unwrap();
        assert_eq!((back.mode, back.n1), (Mode::J2, Some(1)), "{reading:?}");
    }
}

/// A short detection dropout (within `perception.coast_s`) follows the last
/// plan and keeps the mode; a longer one is a lost target. With coasting
/// off (the default), a single missed frame is already a lost target.
#[test]
fn dropouts_coast_on_the_plan_then_count_as_lost() {
    for method in [Method::Proposed, Method::Lsm] {
        let mut p = Params::default();
        p.perception.coast_s = 0.5;
        let mut c = controller::build(method, &p);
        let dt = p.mpc.dt_s;
        let mut t = 0.0;
        let mut last = None;
        for _ in 0..10 {
            last = Some(c.step(&ideal_obs(&p, Pixel::new(40.0, -20.0), t)).unwrap());
            t += dt;
        }
        let seen_mode = last.unwrap().mode;
        let mut missing = ideal_obs(&p, Pixel::default(), t);
        missing.pixel = None;
        let coast = c.step(&missing).unwrap();
        assert_eq!(coast.mode, seen_mode, "{method}: a short dropout keeps the mode");
        assert!(coast.perception.is_none());
        missing.t = t + 0.6;
        let lost = c.step(&missing).unwrap();
        assert_eq!(lost.mode, Mode::Lost, "{method}: a long dropout is a lost target");

        let p0 = Params::default();
        assert_eq!(p0.perception.coast_s, 0.0);
        let mut c = controller::build(method, &p0);
        c.step(&ideal_obs(&p0, Pixel::new(40.0, -20.0), 0.0)).unwrap();
        let mut missing = ideal_obs(&p0, Pixel::default(), dt);
        missing.pixel = None;
        assert_eq!(
            c.step(&missing).unwrap().mode,
            Mode::Lost,
            "{method}: no coasting by default"
        );
    }
}

/// A `state` from before the air-data fields (the example of
/// `docs/PROTOCOL.md`) still decodes, with no ground velocity and no wind;
/// one with both pairs carries them; half a pair is refused by name. A
/// controller given the autopilot's wind reports it as its estimate, and
/// without it makes none (case (c)).
#[test]
fn an_old_state_without_air_data_is_accepted() {
    use keepsight::wire::decode_state;
    let old = br#"{"schema": 1, "t": 12.32, "roll": 0.42, "pitch": 0.0, "yaw": 1.93, "pan": -1.61,
 "tilt": -0.63, "airspeed": 16.0, "altitude": 50.0, "x": -31.0, "y": 62.5,
 "target_x": 0.0, "target_y": 0.0, "failsafe": false}"#;
    let s = decode_state(old).unwrap();
    assert!(s.ground_vx.is_none() && s.ground_vy.is_none() && s.wind_x.is_none() && s.wind_y.is_none());
    let new = br#"{"schema": 1, "t": 12.32, "roll": 0.0, "pitch": 0.0, "yaw": 0.0, "pan": 0.0,
 "tilt": -0.6, "airspeed": 16.0, "altitude": 50.0, "ground_vx": 16.0, "ground_vy": 6.0,
 "wind_x": 0.5, "wind_y": 5.5}"#;
    let s = decode_state(new).unwrap();
    assert_eq!(
        (s.ground_vx, s.ground_vy, s.wind_x, s.wind_y),
        (Some(16.0), Some(6.0), Some(0.5), Some(5.5))
    );
    let half = br#"{"schema": 1, "t": 1.0, "roll": 0.0, "pitch": 0.0, "yaw": 0.0, "pan": 0.0,
 "tilt": -0.6, "airspeed": 16.0, "altitude": 50.0, "wind_x": 3.0}"#;
    let e = decode_state(half).unwrap_err().to_string();
    assert!(e.contains("wind_y") || e.contains("wind_x"), "{e}");
    let p = Params::default();
    let mut c = controller::build(Method::ProposedEst, &p);
    let obs = ideal_obs(&p, Pixel::default(), 0.0);
    c.step(&obs).unwrap();
    assert!(c.wind_estimate().is_none());
    c.step(&Observation {
        t: 0.0625,
        wind: Some([0.5, 5.5]),
        ..obs
    })
    .unwrap();
    let w = c.wind_estimate().unwrap();
    assert_eq!(w.wind, [0.5, 5.5]);
    assert_eq!(w.source, controller::wind::WindSource::Autopilot);
}

/// Problems sampled as `bench solver` samples them (seeded): the closed
/// loops of two paper scenarios and the fleet bench's loiter track, each
/// with the initial guess it had in operation.
fn sampled_sets(solves: usize) -> Vec<keepsight::bench::solver::problems::ProblemSet> {
    use keepsight::bench::solver::{SolverArgs, problems};
    let args = SolverArgs {
        horizon: 20,
        solves,
        json: false,
        deadline_us: None,
        formulation: None,
        seed: 3,
        sim_seconds: Some(40.0),
        max_inner: None,
        max_outer: None,
        scenarios: vec!["paper-4.2".to_owned(), "paper-5.4-sharp-turn".to_owned()],
        fleet_solves: solves / 2,
    };
    vec![
        problems::closed_loops(&args, &args.scenarios).expect("closed loops"),
        problems::fleet_track(&args).expect("fleet track"),
    ]
}

/// Central differences of the smoothed cost: the test's own gradient, not
/// the adjoint or the Hessian code the SQP steps with. rad/s steps of 1e-6.
fn fd_gradient(pb: &Problem, p: &Params, u: &[f64]) -> Vec<f64> {
    use keepsight::controller::costs::{CostParams, Workspace, smooth_cost};
    let c = CostParams::from_params(p);
    let mut ws = Workspace::new(u.len());
    let mut x = u.to_vec();
    (0..u.len())
        .map(|i| {
            let h = 1e-6;
            x[i] = u[i] + h;
            let a = smooth_cost(pb, &c, &x, &mut ws);
            x[i] = u[i] - h;
            let b = smooth_cost(pb, &c, &x, &mut ws);
            x[i] = u[i];
            (a - b) / (2.0 * h)
        })
        .collect()
}

/// The structured SQP (`solver.formulation = "sqp"`) on a few hundred
/// sampled problems (`sampled_sets`), against two truths a double could
/// not fake:
///
/// - the first-order optimality (KKT) conditions of its answer in the rates
///   of Eqs. 12-13, with a central-difference gradient of the smoothed cost
///   and the SQP's multipliers mapped back from its increments: the rate
///   rows `nu_i` (Eq. 13) and the magnitudes `mu_i` (Eq. 12) satisfy
///   stationarity `|s dJ/du_i + nu_i - nu_(i+1) + mu_i| <= 3e-4` (`s` the
///   solver's cost scale; the solver stops at 1e-4 in the increments, at
///   most 2e-4 here, plus the differences' error), dual feasibility (a
///   multiplier's sign matches its side, to 1e-9), complementarity
///   (`|multiplier| x slack <= 1e-9`) and primal feasibility;
/// - OpEn's answer (PANOC + ALM on the increments, an independent
///   first-order method) from the same initial guess: the SQP's smoothed
///   cost is at most OpEn's plus 0.1 % on every problem, and at most OpEn's
///   plus 0.01 % at the median.
///
/// Every returned command satisfies Eqs. 12-13 (to 1e-12 rad/s of
/// rounding), and at least 99.8 % of the solves converge. The deadline is
/// lifted (1 s), so the clock never decides.
#[test]
fn the_sqp_meets_the_kkt_conditions_and_agrees_with_open_on_sampled_problems() {
    use keepsight::config::Formulation;
    use keepsight::controller::costs::{CostParams, Workspace, smooth_cost};
    use keepsight::controller::solver::{cost_scale, worst_violation};
    let sets = sampled_sets(300);
    let (mut solved, mut converged) = (0usize, 0usize);
    let mut ratios = Vec::new();
    let mut worst_stationarity = 0.0_f64;
    for set in &sets {
        let solvers = |f: Formulation| -> Vec<MpcSolver> {
            set.groups
                .iter()
                .map(|g| {
                    let mut s = MpcSolver::new(&g.params);
                    s.set_formulation(f);
                    s
                })
                .collect()
        };
        let (mut sqp, mut open) = (solvers(Formulation::Sqp), solvers(Formulation::Increments));
        for (k, s) in set.samples.iter().enumerate() {
            let p = &set.groups[s.group].params;
            let (u_max, a_max) = (p.uav.yaw_rate_max, p.uav.yaw_rate_step_max);
            let pb = &s.problem;
            let mut u = s.initial.clone();
            let st = sqp[s.group].solve(pb, &mut u);
            let mut uo = s.initial.clone();
            open[s.group].solve(pb, &mut uo);
            for (name, x) in [("sqp", &u), ("open", &uo)] {
                let v = worst_violation(x, pb.previous, u_max, a_max);
                assert!(v <= 1e-12, "{} #{k}: {name} violates Eqs. 12-13 by {v}", set.name);
            }
            solved += 1;
            let c = CostParams::from_params(p);
            let mut ws = Workspace::new(u.len());
            let (js, jo) = (smooth_cost(pb, &c, &u, &mut ws), smooth_cost(pb, &c, &uo, &mut ws));
            ratios.push(js / jo);
            if st.outcome != SolveOutcome::Converged || st.fallback {
                continue;
            }
            converged += 1;
            let scale = cost_scale(pb, &c);
            let g = fd_gradient(pb, p, &u);
            let (nu, mu) = sqp[s.group].sqp_multipliers();
            let n = u.len();
            for i in 0..n {
                let next = nu.get(i + 1).copied().unwrap_or(0.0);
                let r = scale * g[i] + nu[i] - next + mu[i];
                worst_stationarity = worst_stationarity.max(r.abs());
                assert!(r.abs() <= 3e-4, "{} #{k}: stationarity {r} at {i}", set.name);
                let prev = if i == 0 { pb.previous } else { u[i - 1] };
                let d = u[i] - prev;
                // Sign: positive multiplier at the upper limit, negative at
                // the lower; the slack of the side it belongs to.
                let rate_slack = if nu[i] > 0.0 { a_max - d } else { a_max + d };
                let box_slack = if mu[i] > 0.0 { u_max - u[i] } else { u_max + u[i] };
                assert!(
                    nu[i].abs() * rate_slack <= 1e-9,
                    "{} #{k}: rate complementarity at {i}: nu {} slack {rate_slack} ({:?})",
                    set.name,
                    nu[i],
                    sqp[s.group].last_sqp()
                );
                assert!(
                    mu[i].abs() * box_slack <= 1e-9,
                    "{} #{k}: box complementarity at {i}: mu {} slack {box_slack} ({:?})",
                    set.name,
                    mu[i],
                    sqp[s.group].last_sqp()
                );
                assert!(
                    rate_slack >= -1e-12 && box_slack >= -1e-12,
                    "{} #{k}: infeasible at {i}",
                    set.name
                );
            }
        }
    }
    ratios.sort_by(f64::total_cmp);
    let within = ratios.iter().filter(|r| **r <= 1.001).count() as f64 / ratios.len() as f64;
    let median = ratios[ratios.len() / 2];
    let share = converged as f64 / solved as f64;
    println!(
        "{solved} problems: converged {share:.4}, smoothed cost / OpEn's: median {median:.6}, \
         within 1.001 {within:.4}, worst {:.4}, best {:.4}; largest stationarity {worst_stationarity:.2e}",
        ratios[ratios.len() - 1],
        ratios[0]
    );
    assert!(solved >= 400, "{solved} problems");
    assert!(share >= 0.998, "converged share {share}");
    assert!(within == 1.0, "within 1.001 of OpEn on {within} of the problems");
    assert!(median <= 1.0 + 1e-4, "median ratio {median}");
}
