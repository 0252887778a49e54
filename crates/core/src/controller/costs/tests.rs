//! Tests of the costs: the adjoint against central differences, the
//! smoothing gap, the extended prediction.

use super::*;
use rand::{Rng, SeedableRng};

fn problem(kind: CostKind, start: Pixel, previous: f64) -> (Problem, CostParams) {
    let p = Params::default();
    let model = ModelParams::nominal(&p);
    (
        Problem {
            model,
            start,
            previous,
            kind,
            motion: TargetMotion::default(),
        },
        CostParams::from_params(&p),
    )
}

#[test]
fn cached_trigonometry_matches_the_model() {
    let (pb, _) = problem(CostKind::J1, Pixel::default(), 0.0);
    let k = Kin::new(&pb.model);
    for &(s, w) in &[(Pixel::new(120.0, -80.0), -0.3), (Pixel::new(-400.0, 250.0), 0.45)] {
        let (a, b) = (k.rate(s, w), pb.model.rate(s, w));
        let (ja, jb) = (k.state_jacobian(s, w), pb.model.rate_jacobian(s, w));
        for i in 0..2 {
            assert!((a[i] - b[i]).abs() <= 1e-12 * b[i].abs().max(1.0));
            assert!((k.yaw_column(s)[i] - jb.du[i]).abs() <= 1e-12 * jb.du[i].abs().max(1.0));
            for (x, y) in ja[i].iter().zip(jb.ds[i]) {
                assert!((x - y).abs() <= 1e-12 * y.abs().max(1.0));
            }
        }
    }
}

#[test]
fn hinge_is_c1_and_close_to_max() {
    let mu = 0.3;
    for k in -100..100 {
        let x = f64::from(k) * 0.01;
        let (v, d) = hinge(x, mu);
        assert!(v <= x.max(0.0) + 1e-15 && v >= x.max(0.0) - mu / 2.0 - 1e-15);
        let h = 1e-7;
        let fd = (hinge(x + h, mu).0 - hinge(x - h, mu).0) / (2.0 * h);
        assert!((fd - d).abs() < 1e-5, "x {x}: {fd} vs {d}");
    }
}

#[test]
fn adjoint_gradient_matches_central_differences() {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
    let mut ws = Workspace::new(20);
    for kind in [CostKind::J1, CostKind::J2, CostKind::Jg] {
        for _ in 0..20 {
            let start = Pixel::new(rng.random_range(-600.0..600.0), rng.random_range(-340.0..340.0));
            let (pb, c) = problem(kind, start, rng.random_range(-0.5..0.5));
            let u: Vec<f64> = (0..20).map(|_| rng.random_range(-0.6..0.6)).collect();
            let mut g = vec![0.0; 20];
            let j = smooth_cost_gradient(&pb, &c, &u, &mut ws, &mut g);
            assert!((j - smooth_cost(&pb, &c, &u, &mut ws)).abs() <= 1e-9 * j.abs().max(1.0));
            let mut up = u.clone();
            let h = 1e-6;
            for i in 0..20 {
                up[i] = u[i] + h;
                let a = smooth_cost(&pb, &c, &up, &mut ws);
                up[i] = u[i] - h;
                let b = smooth_cost(&pb, &c, &up, &mut ws);
                up[i] = u[i];
                let fd = (a - b) / (2.0 * h);
                // Central differences of a C1 cost with kinks in its second
                // derivative: relative 1e-4 of the gradient's scale.
                let scale = g.iter().fold(1.0_f64, |m, x| m.max(x.abs()));
                assert!(
                    (fd - g[i]).abs() <= 1e-4 * scale,
                    "{kind:?} start {start:?} i {i}: adjoint {} vs fd {fd}",
                    g[i]
                );
            }
        }
    }
}

/// The adjoint of the extended model (target motion, heading state)
/// against central differences, and the still target reproducing the
/// paper's model exactly.
#[test]
fn adjoint_gradient_with_target_motion_matches_central_differences() {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(17);
    let mut ws = Workspace::new(20);
    for kind in [CostKind::J1, CostKind::J2, CostKind::Jg] {
        for _ in 0..20 {
            let start = Pixel::new(rng.random_range(-600.0..600.0), rng.random_range(-340.0..340.0));
            let (pb, c) = problem(kind, start, rng.random_range(-0.5..0.5));
            let pb = Problem {
                motion: TargetMotion {
                    forward: rng.random_range(-12.0..12.0),
                    left: rng.random_range(-12.0..12.0),
                },
                ..pb
            };
            let u: Vec<f64> = (0..20).map(|_| rng.random_range(-0.6..0.6)).collect();
            let mut g = vec![0.0; 20];
            let j = smooth_cost_gradient(&pb, &c, &u, &mut ws, &mut g);
            assert!((j - smooth_cost(&pb, &c, &u, &mut ws)).abs() <= 1e-9 * j.abs().max(1.0));
            let scale = g.iter().fold(1.0_f64, |m, x| m.max(x.abs()));
            let mut up = u.clone();
            let h = 1e-6;
            for i in 0..20 {
                up[i] = u[i] + h;
                let a = smooth_cost(&pb, &c, &up, &mut ws);
                up[i] = u[i] - h;
                let b = smooth_cost(&pb, &c, &up, &mut ws);
                up[i] = u[i];
                let fd = (a - b) / (2.0 * h);
                assert!(
                    (fd - g[i]).abs() <= 1e-4 * scale,
                    "{kind:?} {:?} i {i}: adjoint {} vs fd {fd}",
                    pb.motion,
                    g[i]
                );
            }
        }
    }
}

#[test]
fn extended_prediction_rotates_the_motion_with_the_heading() {
    let (pb, c) = problem(CostKind::J1, Pixel::new(40.0, -30.0), 0.0);
    let m = TargetMotion {
        forward: 5.0,
        left: 2.0,
    };
    let u = vec![-0.3; 20];
    let mut out = vec![Pixel::default(); 21];
    predict_moving(&pb.model, m, pb.start, &u, c.dt, &mut out);
    // The same recursion written with the model's public functions.
    let mut s = pb.start;
    for (i, x) in u.iter().enumerate() {
        let psi = c.dt * (i as f64) * -0.3;
        s = pb.model.step_moving(s, *x, m.rotated(psi), c.dt);
        assert!((out[i + 1].u - s.u).abs() < 1e-9 && (out[i + 1].v - s.v).abs() < 1e-9);
    }
    // A still target reproduces Eq. 10 bit for bit.
    let mut still = vec![Pixel::default(); 21];
    let mut paper = vec![Pixel::default(); 21];
    predict_moving(&pb.model, TargetMotion::default(), pb.start, &u, c.dt, &mut still);
    predict(&pb.model, pb.start, &u, c.dt, &mut paper);
    assert_eq!(still, paper);
}

#[test]
fn smoothing_gap_is_bounded() {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
    let mut ws = Workspace::new(20);
    for kind in [CostKind::J1, CostKind::J2, CostKind::Jg] {
        let (mut worst_rel, mut worst_abs) = (0.0_f64, 0.0_f64);
        for _ in 0..50 {
            let start = Pixel::new(rng.random_range(-600.0..600.0), rng.random_range(-300.0..340.0));
            let (pb, c) = problem(kind, start, 0.0);
            let u: Vec<f64> = (0..20).map(|_| rng.random_range(-0.5..0.5)).collect();
            let exact = exact_cost(&pb, &c, &u, &mut ws);
            let smooth = smooth_cost(&pb, &c, &u, &mut ws);
            let h2 = pb.model.altitude.powi(2);
            let mu_g = c.hinge_smoothing * c.range_limit_m.powi(2) / h2;
            let mu_cc = c.hinge_smoothing * pb.model.focal_px;
            let bound = match kind {
                CostKind::J1 => 20.0 * c.beta_1 * mu_g / 2.0 + c.beta_2 * (mu_cc / 2.0 + NORM_EPS_PX),
                CostKind::Jg => c.beta_g * (mu_cc / 2.0 + NORM_EPS_PX),
                CostKind::J2 => 2.0 * c.a_2 * (mu_cc / 2.0 + NORM_EPS_PX),
            };
            // Only where no predicted ray comes near the soft floor d0.
            let floor = 0.1 * pb.model.focal_px * pb.model.alpha.sin();
            let ca = pb.model.alpha.cos();
            let near = ws
                .states()
                .iter()
                .any(|s| s.v * ca + pb.model.focal_px * pb.model.alpha.sin() < floor);
            if near || !exact.is_finite() {
                continue;
            }
            assert!(
                (exact - smooth).abs() <= bound + 1e-9 * exact.abs(),
                "{kind:?}: exact {exact} smooth {smooth} bound {bound}"
            );
            worst_rel = worst_rel.max((exact - smooth).abs() / exact.abs().max(1.0));
            worst_abs = worst_abs.max((exact - smooth).abs());
        }
        println!("{kind:?}: largest gap |exact - smooth| {worst_abs:.3e}, relative {worst_rel:.3e}");
    }
}

#[test]
fn equilibrium_sequence_costs_nothing_and_is_stationary() {
    let (pb, c) = problem(CostKind::J1, Pixel::default(), 0.0);
    let ueq = pb.model.equilibrium_yaw_rate();
    let pb = Problem { previous: ueq, ..pb };
    let u = vec![ueq; 20];
    let mut g = vec![0.0; 20];
    let mut ws = Workspace::new(20);
    let j = smooth_cost_gradient(&pb, &c, &u, &mut ws, &mut g);
    // Only the smoothed CC_1 hinge remains: beta_2 h(eps (1 - delta)).
    assert!(j.abs() < c.beta_2 * NORM_EPS_PX * (1.0 - c.delta), "cost {j}");
    assert!(g.iter().all(|x| x.abs() < 1e-3), "{g:?}");
    assert!(exact_cost(&pb, &c, &u, &mut ws).abs() < 1e-9);
}
