//! The phase law on the kinematic orbit model of `docs/MODEL.md`, "Teams:
//! phase spacing": each member goes round a still target at `V / R_i`
//! rad/s, its radius following the law's through a first-order lag (the
//! MPC's response, 4 s), from a bunched start.

use super::*;
use crate::config::Params;

const V: f64 = 16.0;
const U_MAX: f64 = 0.5;
const DT: f64 = 0.0625;

/// Fly `n` members from `phases` for `secs` seconds; the spacing RMS
/// (radians) at each second, and whether `sum g_i^2` ever rose when `lag`
/// is zero (the Lyapunov function of the docs).
fn fly(phases: &[f64], secs: f64, lag: f64) -> (Vec<f64>, bool) {
    let n = phases.len();
    let mut phi = phases.to_vec();
    let mut spacer = Spacer::new(PhaseParams::default(), 70.0, n);
    let mut flown = vec![70.0; n];
    let mut rms = Vec::new();
    let mut rose = false;
    let lyapunov = |phi: &[f64]| gaps_ahead(phi).iter().map(|g| g * g).sum::<f64>();
    let mut last = lyapunov(&phi);
    for k in 0..(secs / DT) as usize {
        let t = k as f64 * DT;
        let positions: Vec<Option<[f64; 2]>> = phi.iter().map(|p| Some([70.0 * p.cos(), -70.0 * p.sin()])).collect();
        let radii = spacer
            .radii(t, Some([0.0, 0.0]), [0.0, 0.0], &positions, V, U_MAX)
            .to_vec();
        for i in 0..n {
            flown[i] = if lag > 0.0 {
                flown[i] + (radii[i] - flown[i]) * DT / lag
            } else {
                radii[i]
            };
            phi[i] += V / flown[i] * DT;
        }
        let now = lyapunov(&phi);
        rose |= now > last + 1e-9;
        last = now;
        if k % 16 == 0 {
            rms.push(spacing_rms(&phi));
        }
    }
    (rms, rose)
}

#[test]
fn gaps_and_errors_of_three_members() {
    let g = gaps_ahead(&[0.0, 1.0, 2.5]);
    assert!((g[0] - 1.0).abs() < 1e-12 && (g[1] - 1.5).abs() < 1e-12);
    assert!((g[2] - (TAU - 2.5)).abs() < 1e-12);
    let e = phase_errors(&[0.0, 1.0, 2.5]);
    assert!((e[1] - 0.5).abs() < 1e-12, "{e:?}");
    assert!((e[0] - (1.0 - (TAU - 2.5))).abs() < 1e-12, "{e:?}");
    assert!(spacing_rms(&[0.3, 0.3 + TAU / 3.0, 0.3 + 2.0 * TAU / 3.0]) < 1e-12);
    // Bunched at one phase: ties by index, the gaps still sum to 2 pi.
    let g = gaps_ahead(&[1.0, 1.0]);
    assert!((g[0] + g[1] - TAU).abs() < 1e-12 && g[0] == 0.0);
}

/// Two members 0.1 rad apart (7 m on the orbit) reach half a turn apart
/// within 5 degrees in 150 s (under six orbits) and stay there; three
/// bunched within 0.2 rad do the same in 150 s. Without the lag the
/// Lyapunov function `sum g_i^2` never rises.
#[test]
fn bunched_members_spread_to_even_phases() {
    let five_deg = 5.0_f64.to_radians();
    for start in [vec![0.0, 0.1], vec![0.0, 0.1, 0.2]] {
        let (rms, _) = fly(&start, 240.0, 4.0);
        let settled = &rms[150..];
        let worst = settled.iter().cloned().fold(0.0, f64::max);
        assert!(
            worst < five_deg,
            "n = {}: {:.1} deg after 150 s",
            start.len(),
            worst.to_degrees()
        );
        assert!(rms[0] > 1.0, "the start is bunched");
        let (_, rose) = fly(&start, 120.0, 0.0);
        assert!(!rose, "n = {}: sum g^2 rose", start.len());
    }
}

/// Whatever the members' positions, the law asks for radii inside the band
/// and moves each by at most `slew_mps` per second: so the turn rate of the
/// circles it asks for, `V / R_i`, is within `u_max`, and its change per
/// control period within `yaw_rate_step_max` (Eqs. 12-13), for the default
/// airframe; and a target too fast to orbit asks for `R_d` alone.
#[test]
fn the_law_never_asks_for_more_than_the_turn_limits() {
    let params = Params::default();
    let law = PhaseParams::default();
    law.check(&params).unwrap();
    let a_max = params.uav.yaw_rate_step_max;
    let mut spacer = Spacer::new(law.clone(), 70.0, 3);
    let mut seed = 1u64;
    let mut next = || {
        seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        (seed >> 11) as f64 / (1u64 << 53) as f64
    };
    let mut last = vec![70.0; 3];
    for k in 0..20_000 {
        let t = k as f64 * DT;
        let speed = 7.0 * next();
        let positions: Vec<Option<[f64; 2]>> = (0..3)
            .map(|_| (next() > 0.1).then(|| [200.0 * next() - 100.0, 200.0 * next() - 100.0]))
            .collect();
        let (lo, hi) = law.band(speed, V, U_MAX).unwrap();
        let radii = spacer
            .radii(t, Some([0.0, 0.0]), [speed, 0.0], &positions, V, U_MAX)
            .to_vec();
        for (r, l) in radii.iter().zip(&last) {
            assert!(*r >= lo.min(70.0) - 1e-9 && *r <= hi + 1e-9, "{r} outside [{lo}, {hi}]");
            assert!((r - l).abs() <= law.slew_mps * DT + 1e-9);
            assert!(V / r <= U_MAX);
            assert!(
                (V / r - V / l).abs() <= a_max,
                "turn-rate step {}",
                (V / r - V / l).abs()
            );
        }
        last = radii;
    }
    assert!(
        law.band(11.0, V, U_MAX).is_none(),
        "fast-11 is beyond every orbit of the band"
    );
    let mut fast = Spacer::new(law, 70.0, 2);
    let r = fast.radii(
        0.0,
        Some([0.0, 0.0]),
        [11.0, 0.0],
        &[Some([70.0, 0.0]), Some([69.0, 5.0])],
        V,
        U_MAX,
    );
    assert_eq!(r, [70.0, 70.0]);
}

#[test]
fn parameters_outside_the_airframe_are_refused() {
    let params = Params::default();
    let bad = PhaseParams {
        radius_min_m: 20.0,
        ..PhaseParams::default()
    };
    assert!(bad.check(&params).unwrap_err().to_string().contains("radius_min_m"));
    let bad = PhaseParams {
        radius_max_m: 95.0,
        ..PhaseParams::default()
    };
    assert!(bad.check(&params).unwrap_err().to_string().contains("radius_max_m"));
    let bad = PhaseParams {
        slew_mps: f64::NAN,
        ..PhaseParams::default()
    };
    assert!(bad.check(&params).is_err());
}

/// The orbit-time phase grows uniformly along a steady orbit round a moving
/// target: flying the circle step by step at the relative speed along it, equal
/// steps of time give equal steps of the phase to 0.5 degree, while the
/// angle's steps differ by a factor of more than two.
#[test]
fn orbit_time_phase_grows_uniformly_round_a_moving_target() {
    let va = [7.0, 0.0];
    let r = 70.0;
    let mut phi: f64 = 0.3;
    let dt = 0.001;
    let mut marks = vec![(phi, time_phase(phi, va, V).unwrap())];
    for k in 1..=40_000 {
        phi += orbit_speed(phi, va, V).unwrap() / r * dt;
        if k % 4000 == 0 {
            marks.push((phi, time_phase(phi, va, V).unwrap()));
        }
    }
    let steps: Vec<f64> = marks.windows(2).map(|w| (w[1].1 - w[0].1).rem_euclid(TAU)).collect();
    let angles: Vec<f64> = marks.windows(2).map(|w| w[1].0 - w[0].0).collect();
    let mean = steps.iter().sum::<f64>() / steps.len() as f64;
    for s in &steps {
        assert!((s - mean).abs() < 0.5_f64.to_radians(), "{steps:?}");
    }
    let (lo, hi) = angles
        .iter()
        .fold((f64::MAX, 0.0_f64), |(a, b), x| (a.min(*x), b.max(*x)));
    assert!(hi > 2.0 * lo, "angle steps {lo:.3} to {hi:.3}");
    assert!((time_phase(1.0, [0.0, 0.0], V).unwrap() - 1.0).abs() < 1e-12);
}
