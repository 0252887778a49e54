//! One control step of each method at the default parameters (`N_p` = 20),
//! on a smooth trajectory of the prediction model with a slow drift that
//! stands in for target motion. Before the criterion groups it prints the
//! median, 99th percentile and worst solve time of the MPC over 2000 steps,
//! and the outcomes met, with OpEn (the default) and with the structured
//! SQP (`solver.formulation = "sqp"`). It also times one smoothed
//! cost-and-gradient evaluation (the adjoint of `controller::costs`) and one
//! cost, gradient and exact Hessian (`costs::hessian`) per cost.
//!
//! `cargo bench --features nlopt --bench step` (release figures) or
//! `cargo bench --profile dev --features nlopt --bench step` (the test
//! profile, no dependency rebuild).

use std::hint::black_box;

use criterion::{Criterion, criterion_group};
use keepsight::config::{Formulation, Params};
use keepsight::controller::costs::hessian::{HessianScratch, smooth_cost_hessian};
use keepsight::controller::costs::{CostKind, CostParams, Problem, Workspace, smooth_cost_gradient};
use keepsight::controller::{self, Method, Observation};
use keepsight::geometry::{self, Attitude, Pixel};
use keepsight::model::ModelParams;

fn obs(p: &Params, s2: Pixel, t: f64) -> Observation {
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

/// A trajectory of `n` frames: the model under the method's own commands,
/// plus a drift of (20, -12) px/s.
fn trajectory(p: &Params, method: Method, n: usize) -> Vec<Observation> {
    let m = ModelParams {
        focal_px: p.camera.focal_px,
        alpha: p.alpha(),
        altitude: p.uav.altitude_m,
        airspeed: p.uav.airspeed_mps,
    };
    let mut c = controller::build(method, p);
    let mut s2 = Pixel::new(120.0, -60.0);
    let dt = p.mpc.dt_s;
    let mut out = Vec::with_capacity(n);
    for k in 0..n {
        let o = obs(p, s2, k as f64 * dt);
        let u = c.step(&o).map(|s| s.command.yaw_rate).unwrap_or(0.0);
        out.push(o);
        s2 = m.step(s2, u, dt);
        s2 = Pixel::new(
            (s2.u + 20.0 * dt).clamp(-600.0, 600.0),
            (s2.v - 12.0 * dt).clamp(-340.0, 340.0),
        );
    }
    out
}

/// The default parameters with the solver `formulation`.
fn with_solver(formulation: Formulation) -> Params {
    let mut p = Params::default();
    p.solver.formulation = formulation;
    p
}

fn report_percentiles() {
    for (method, formulation) in [
        (Method::Proposed, Formulation::Increments),
        (Method::Proposed, Formulation::Sqp),
        (Method::P1soft, Formulation::Increments),
        (Method::P1soft, Formulation::Sqp),
    ] {
        let p = with_solver(formulation);
        let frames = trajectory(&p, method, 2000);
        let mut c = controller::build(method, &p);
        let mut times = Vec::with_capacity(frames.len());
        let mut outcomes = std::collections::BTreeMap::new();
        let mut iterations = 0usize;
        for o in &frames {
            if let Ok(s) = c.step(o) {
                times.push(s.solve.time_us);
                iterations += s.solve.iterations;
                *outcomes.entry(s.solve.outcome.as_str()).or_insert(0usize) += 1;
            }
        }
        times.sort_by(f64::total_cmp);
        let q = |f: f64| times[((times.len() - 1) as f64 * f).round() as usize];
        println!(
            "{method} ({}): {} steps, solve time median {:.0} us, p99 {:.0} us, max {:.0} us, mean iterations {:.1}, outcomes {outcomes:?}",
            formulation.as_str(),
            times.len(),
            q(0.5),
            q(0.99),
            q(1.0),
            iterations as f64 / times.len() as f64,
        );
    }
}

fn bench_step(cr: &mut Criterion) {
    let runs = Method::ALL
        .into_iter()
        .map(|m| (m, Formulation::Increments))
        .chain([(Method::Proposed, Formulation::Sqp)]);
    for (method, formulation) in runs {
        let p = with_solver(formulation);
        let frames = trajectory(&p, method, 400);
        let mut c = controller::build(method, &p);
        let mut k = 0usize;
        let name = match formulation {
            Formulation::Increments => format!("step/{method}"),
            f => format!("step/{method}-{}", f.as_str()),
        };
        cr.bench_function(&name, |b| {
            b.iter(|| {
                let o = &frames[k % frames.len()];
                k += 1;
                if k % frames.len() == 0 {
                    c.reset();
                }
                black_box(c.step(black_box(o)).ok())
            })
        });
    }
}

fn bench_gradient(cr: &mut Criterion) {
    let p = Params::default();
    let model = ModelParams {
        focal_px: p.camera.focal_px,
        alpha: p.alpha(),
        altitude: p.uav.altitude_m,
        airspeed: p.uav.airspeed_mps,
    };
    let c = CostParams::from_params(&p);
    let mut ws = Workspace::new(p.mpc.horizon);
    let u: Vec<f64> = (0..p.mpc.horizon).map(|i| -0.2 - 0.01 * i as f64).collect();
    let mut g = vec![0.0; p.mpc.horizon];
    for kind in [CostKind::J1, CostKind::J2, CostKind::Jg] {
        let pb = Problem {
            model,
            start: Pixel::new(150.0, -90.0),
            previous: -0.2,
            kind,
            motion: Default::default(),
        };
        cr.bench_function(&format!("cost_gradient/{kind:?}"), |b| {
            b.iter(|| black_box(smooth_cost_gradient(&pb, &c, black_box(&u), &mut ws, &mut g)))
        });
        let mut scratch = HessianScratch::new(p.mpc.horizon);
        let mut h = vec![0.0; p.mpc.horizon * p.mpc.horizon];
        cr.bench_function(&format!("cost_hessian/{kind:?}"), |b| {
            b.iter(|| {
                black_box(smooth_cost_hessian(
                    &pb,
                    &c,
                    black_box(&u),
                    &mut ws,
                    &mut scratch,
                    &mut g,
                    &mut h,
                ))
            })
        });
    }
}

criterion_group!(benches, bench_gradient, bench_step);

fn main() {
    report_percentiles();
    benches();
    Criterion::default().configure_from_args().final_summary();
}
