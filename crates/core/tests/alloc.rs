//! Heap allocations on the station's hot path, counted by the process's
//! global allocator (`stats_alloc`'s `StatsAlloc` over
//! `std::alloc::System`; the workspace forbids `unsafe`, so the counting
//! allocator is a maintained crate's, not this file's). A test binary of
//! its own, because a global allocator is one per process; the tests take
//! one lock so that no two count at once (the counts are process-wide).
//!
//! What it checks that a double could not: the real solver, controller and
//! per-vehicle loop on problems and frames of the real simulator, every
//! allocation of the process between two points, including those of the
//! dependencies (serde_json, OpEn).

use std::alloc::System;
use std::sync::Mutex;

use keepsight_core::config::{Formulation, Params};
use keepsight_core::control::{Effect, LoopConfig, Membership, VehicleLoop};
use keepsight_core::controller::costs::Problem;
use keepsight_core::controller::mpc::{Mpc, Variant};
use keepsight_core::controller::solver::MpcSolver;
use keepsight_core::controller::{Controller, SolveOutcome};
use keepsight_core::sim::runner::SIM_DEADLINE_US;
use keepsight_core::sim::scenario::Scenario;
use keepsight_core::sim::world::{World, observation};
use keepsight_core::wire::ownership::Roster;
use keepsight_core::wire::{self, Pixels, State};
use stats_alloc::{INSTRUMENTED_SYSTEM, Region, StatsAlloc};

#[global_allocator]
static GLOBAL: &StatsAlloc<System> = &INSTRUMENTED_SYSTEM;

/// One counting test at a time.
static COUNTING: Mutex<()> = Mutex::new(());

/// Allocations (fresh and grown) made while `f` runs.
fn allocations<R>(f: impl FnOnce() -> R) -> (R, usize) {
    let region = Region::new(GLOBAL);
    let r = f();
    let s = region.change();
    (r, s.allocations + s.reallocations)
}

/// The problems (and initial guesses) of the proposed method's closed loop
/// on `scenario` for `seconds`, at the scenario's parameters with the
/// deadline lifted.
fn closed_loop_problems(scenario: &str, seconds: f64) -> (Params, Vec<(Problem, Vec<f64>)>) {
    let sc = Scenario::load(scenario).expect("shipped scenario");
    let mut params = sc.params().clone();
    params.solver.deadline_us = SIM_DEADLINE_US;
    let mut world = World::new(&sc, 1);
    let mut ctl = Mpc::new(&params, Variant::Switching);
    let mut out = Vec::new();
    for _ in 0..10_000 {
        if world.time() >= seconds {
            break;
        }
        let due = world.next_delivery_t().min(seconds);
        world.advance((due - world.time()).max(0.0));
        for frame in world.take_frames() {
            let Ok(step) = ctl.step(&observation(&frame)) else {
                continue;
            };
            world.apply(&step.command);
            if let Some((pb, init)) = ctl.last_problem() {
                if step.solve.outcome != SolveOutcome::NotApplicable {
                    out.push((*pb, init.to_vec()));
                }
            }
        }
    }
    (params, out)
}

/// The allocations of every solve of `problems` by `formulation` after one
/// warm-up solve: (per-solve counts, solves that converged).
fn solve_counts(params: &Params, problems: &[(Problem, Vec<f64>)], formulation: Formulation) -> (Vec<usize>, usize) {
    let mut solver = MpcSolver::new(params);
    solver.set_formulation(formulation);
    let mut u = Vec::with_capacity(params.mpc.horizon);
    let mut counts = Vec::with_capacity(problems.len());
    let mut converged = 0;
    for (k, (pb, init)) in problems.iter().enumerate() {
        u.clear();
        u.extend_from_slice(init);
        let (status, n) = allocations(|| solver.solve(pb, &mut u));
        converged += usize::from(status.outcome == SolveOutcome::Converged);
        if k > 0 {
            counts.push(n);
        }
    }
    (counts, converged)
}

/// The structured SQP allocates nothing in a solve: every buffer is sized
/// by `Sqp::new`, once per vehicle. Several hundred problems of two closed
/// loops (a moving target and a sharp turn), each solve counted alone.
///
/// OpEn (`increments`, `rates`) cannot: `optimization_engine`'s
/// `AlmFactory` builds its `psi`/`d_psi` closures' vectors on every cost
/// evaluation (measured here and printed, bounded only by its iterations).
#[test]
fn a_solve_of_the_sqp_allocates_nothing_after_warm_up() {
    let _one = COUNTING.lock().unwrap_or_else(|e| e.into_inner());
    let mut solved = 0;
    for scenario in ["paper-4.2", "paper-5.4-sharp-turn"] {
        let (params, problems) = closed_loop_problems(scenario, 30.0);
        assert!(problems.len() >= 200, "{scenario}: {} problems", problems.len());
        let (sqp, converged) = solve_counts(&params, &problems, Formulation::Sqp);
        let worst = sqp.iter().copied().max().unwrap_or(0);
        assert_eq!(worst, 0, "{scenario}: an SQP solve allocated {worst} times");
        assert!(
            converged * 10 >= problems.len() * 9,
            "{scenario}: {converged} converged"
        );
        let (open, _) = solve_counts(&params, &problems, Formulation::Increments);
        let mean = open.iter().sum::<usize>() as f64 / open.len() as f64;
        println!(
            "{scenario}: {} solves; allocations per solve: SQP 0, OpEn mean {mean:.0}, max {}",
            sqp.len(),
            open.iter().max().unwrap_or(&0)
        );
        solved += sqp.len();
    }
    assert!(solved >= 400);
}

fn state_bytes(t: f64) -> Vec<u8> {
    wire::encode(&State {
        t,
        tilt: -0.6,
        x: Some(0.0),
        y: Some(0.0),
        ..State::default()
    })
}

fn pixels_bytes(t: f64, seq: u64) -> Vec<u8> {
    let p = Params::default();
    wire::encode(&Pixels {
        schema: wire::SCHEMA,
        t,
        seq,
        detected: true,
        u: Some(200.0 * (0.3 * t).cos()),
        v: Some(-120.0 * (0.3 * t).sin()),
        f: p.camera.focal_px,
        width: p.camera.width_px,
        height: p.camera.height_px,
    })
}

/// The allocations of each of `frames` frames of one vehicle after `warm`
/// frames, for the solver `formulation`, with the station's default loop
/// settings: per frame, those of decoding the state, taking it, decoding
/// the camera frame and stepping on it (what `on_state_bytes` and
/// `on_pixels_bytes` do, counted part by part), and of the proposed
/// controller's step alone on the same observations (a second controller
/// beside the loop's); and the frames commanded.
fn loop_counts(formulation: Formulation, warm: usize, frames: usize) -> (Vec<[usize; 5]>, usize) {
    let mut params = Params::default();
    params.solver.formulation = formulation;
    params.solver.deadline_us = SIM_DEADLINE_US;
    let mut out = Vec::with_capacity(64);
    let mut ctl = Mpc::new(&params, Variant::Switching);
    let mut lp = VehicleLoop::new("uav1", LoopConfig::default(), params, 0.0, &mut out);
    let roster = Roster::of(["ground"]);
    let dt = 1.0 / 16.0;
    let mut counts = Vec::with_capacity(frames);
    let mut commanded = 0;
    for k in 0..warm + frames {
        let t = 0.1 + k as f64 * dt;
        let (sb, pb) = (state_bytes(t), pixels_bytes(t, k as u64 + 1));
        out.clear();
        let (state, a) = allocations(|| wire::decode_state(&sb));
        let (frame, c) = allocations(|| wire::decode_pixels(&pb));
        let (Ok(state), Ok(frame)) = (state, frame) else {
            panic!("frame {k} does not decode");
        };
        let obs = keepsight_core::controller::Observation::from_wire(&state, &frame);
        let (_, e) = allocations(|| ctl.step(&obs));
        let ((), b) = allocations(|| lp.on_state(t, state, &mut out));
        let (sent, d) = allocations(|| {
            let step = lp.on_pixels(t, frame, Membership::new(&roster, 5), &mut out);
            step.is_some() && out.iter().any(|e| matches!(e, Effect::Command(_)))
        });
        if sent {
            lp.command_sent(t);
        }
        if k >= warm {
            counts.push([a, b, c, d, e]);
            commanded += usize::from(sent);
        }
    }
    (counts, commanded)
}

/// One control step of the station's per-vehicle loop with the SQP, a
/// frame's bytes in and its effects out (the station's default loop
/// settings, recording on), counted frame by frame after a warm-up; every
/// frame is answered with a command. The bound is today's count, each
/// allocation an effect's own data (see [`LOOP_BOUND`]); decoding, the
/// state and the solve contribute none, so a new allocation anywhere on
/// the path fails here.
#[test]
fn a_control_step_of_the_vehicle_loop_allocates_a_bounded_number_of_times() {
    let _one = COUNTING.lock().unwrap_or_else(|e| e.into_inner());
    let (counts, commanded) = loop_counts(Formulation::Sqp, 50, 200);
    let worst = counts.iter().map(|c| c[..4].iter().sum::<usize>()).max().unwrap_or(0);
    let part = |k: usize| counts.iter().map(|c| c[k]).max().unwrap_or(0);
    println!(
        "allocations per frame, at most: {worst} in all; decode_state {}, on_state {}, decode_pixels {}, \
         on_pixels {} (of which the controller's step {})",
        part(0),
        part(1),
        part(2),
        part(3),
        part(4)
    );
    assert_eq!(commanded, counts.len(), "every frame commanded");
    assert!(
        worst <= LOOP_BOUND,
        "a frame allocated {worst} times (bound {LOOP_BOUND})"
    );
    assert_eq!(part(0) + part(2), 0, "decoding allocated");
    assert!(part(1) <= 1, "taking a state allocated {} times", part(1));
}

/// The allocations of one frame, at most: the effects of `on_pixels` own
/// their data (see `docs/PERFORMANCE.md`, "Allocations").
const LOOP_BOUND: usize = 8;
