//! The problems `bench solver` solves, in two sets: **captured**, every
//! solve of the proposed method (Algorithm 1) flying the `paper-*`
//! scenarios in closed loop, and **fleet**, every solve of the same
//! controller on the track the fleet bench's vehicles replay (the truth
//! simulator on `static` flying the onboard failsafe loiter, yaw rate
//! `-V_t / R_d`, gimbal held, for three orbits; open loop, so the commands
//! do not move the vehicle and each warm start meets a state its plan did
//! not foresee, as at a station serving replayed vehicles). Each problem
//! keeps the initial guess it started from in operation (Eq. 31 or 32).
//! `--solves` (or `--fleet-solves`) of them are taken evenly spaced over
//! the pooled sequence. This module owns the sampling only.

use anyhow::{Context, Result, bail};

use super::SolverArgs;
use crate::config::Params;
use crate::controller::costs::Problem;
use crate::controller::mpc::{Mpc, Variant};
use crate::controller::{Command, Controller, SolveOutcome};
use crate::sim::runner::SIM_DEADLINE_US;
use crate::sim::scenario::{Scenario, shipped_names};
use crate::sim::world::{World, observation};

/// The parameters of one scenario's run.
#[derive(Debug, Clone)]
pub struct Group {
    /// The parameters it ran with (horizon set, deadline lifted).
    pub params: Params,
    /// The scenario's own `solver.deadline_us` (the capture lifts it).
    pub deadline_us: u64,
}

/// One captured solve: the problem and the initial guess, rad/s.
#[derive(Debug, Clone)]
pub struct Sample {
    /// Index of its [`Group`] in the set.
    pub group: usize,
    /// The problem.
    pub problem: Problem,
    /// The initial guess it started from in operation, rad/s.
    pub initial: Vec<f64>,
}

/// One set of sampled problems.
#[derive(Debug, Clone)]
pub struct ProblemSet {
    /// `captured` or `fleet`.
    pub name: &'static str,
    /// The scenarios flown.
    pub scenarios: Vec<String>,
    /// One group per scenario run.
    pub groups: Vec<Group>,
    /// The sampled problems.
    pub samples: Vec<Sample>,
    /// Problems captured before sampling.
    pub captured: usize,
}

/// The `paper-*` scenarios shipped in `config/scenarios/`.
pub fn paper_scenarios() -> Vec<String> {
    shipped_names()
        .into_iter()
        .filter(|n| n.starts_with("paper-"))
        .collect()
}

/// The scenario the fleet bench's vehicles replay (`bench::vehicles`).
pub const FLEET_SCENARIO: &str = "static";

/// Orbits of the fleet bench's loiter track.
const FLEET_ORBITS: f64 = 3.0;

/// How a run picks the command it applies.
#[derive(Debug, Clone, Copy)]
enum Flight {
    /// The controller's own command (closed loop).
    Closed,
    /// The failsafe loiter, whatever the controller says (open loop).
    Loiter(Command),
}

/// Fly `scenario` for `end` seconds with the proposed method at `horizon`
/// and capture every solve into `out`.
fn fly(
    scenario: &Scenario,
    horizon: usize,
    seed: u64,
    end: f64,
    flight: Flight,
    out: &mut Vec<(Problem, Vec<f64>)>,
) -> Params {
    let mut params = scenario.params().clone();
    params.mpc.horizon = horizon;
    params.solver.deadline_us = SIM_DEADLINE_US;
    let mut world = World::new(scenario, seed);
    let mut ctl = Mpc::new(&params, Variant::Switching);
    if let Flight::Loiter(cmd) = flight {
        world.apply(&cmd);
    }
    let rate = scenario.spec().camera.rate_hz;
    let expected = (end * rate).ceil() as usize + 2;
    for _ in 0..4 * expected + 100 {
        if world.time() >= end - 1e-9 {
            break;
        }
        let due = world.next_delivery_t().min(end);
        world.advance((due - world.time()).max(0.0));
        for frame in world.take_frames() {
            let obs = observation(&frame);
            let Ok(step) = ctl.step(&obs) else { continue };
            if let Flight::Closed = flight {
                world.apply(&step.command);
            }
            if let Some((pb, init)) = ctl.last_problem() {
                if step.solve.outcome != SolveOutcome::NotApplicable {
                    out.push((*pb, init.to_vec()));
                }
            }
        }
    }
    params
}

/// `k` problems evenly spaced over the pooled `all`.
fn pick(
    name: &'static str,
    scenarios: Vec<String>,
    groups: Vec<Group>,
    all: Vec<Sample>,
    k: usize,
) -> Result<ProblemSet> {
    let captured = all.len();
    if captured == 0 {
        bail!("the {name} runs produced no solve to sample");
    }
    let k = k.min(captured);
    let samples = (0..k).map(|i| all[i * captured / k].clone()).collect();
    Ok(ProblemSet {
        name,
        scenarios,
        groups,
        samples,
        captured,
    })
}

/// The captured set: the closed loops of `names` (`args.horizon`,
/// `args.seed`, `args.sim_seconds`), `args.solves` of their solves.
///
/// # Errors
/// A scenario that does not load, or loops without a solve.
pub fn closed_loops(args: &SolverArgs, names: &[String]) -> Result<ProblemSet> {
    let mut groups = Vec::new();
    let mut all = Vec::new();
    for name in names {
        let scenario = Scenario::load(name).with_context(|| format!("loading scenario `{name}`"))?;
        let end = args
            .sim_seconds
            .map_or(scenario.duration_s(), |s| s.min(scenario.duration_s()));
        let mut problems = Vec::new();
        let params = fly(&scenario, args.horizon, args.seed, end, Flight::Closed, &mut problems);
        let group = groups.len();
        groups.push(Group {
            params,
            deadline_us: scenario.params().solver.deadline_us,
        });
        all.extend(problems.into_iter().map(|(problem, initial)| Sample {
            group,
            problem,
            initial,
        }));
    }
    pick("captured", names.to_vec(), groups, all, args.solves)
}

/// The fleet set: the fleet bench's loiter track, open loop,
/// `args.fleet_solves` of its solves.
///
/// # Errors
/// The scenario does not load, or the track has no solve.
pub fn fleet_track(args: &SolverArgs) -> Result<ProblemSet> {
    let scenario = Scenario::load(FLEET_SCENARIO).with_context(|| format!("loading scenario `{FLEET_SCENARIO}`"))?;
    let v = scenario.airspeed_mps();
    let r = scenario.params().perception.desired_radius_m;
    let end = FLEET_ORBITS * std::f64::consts::TAU * r / v;
    let loiter = Command {
        yaw_rate: -v / r,
        pan_rate: 0.0,
        tilt_rate: 0.0,
    };
    let mut problems = Vec::new();
    let params = fly(
        &scenario,
        args.horizon,
        args.seed,
        end,
        Flight::Loiter(loiter),
        &mut problems,
    );
    let groups = vec![Group {
        params,
        deadline_us: scenario.params().solver.deadline_us,
    }];
    let all = problems
        .into_iter()
        .map(|(problem, initial)| Sample {
            group: 0,
            problem,
            initial,
        })
        .collect();
    pick("fleet", vec![FLEET_SCENARIO.to_owned()], groups, all, args.fleet_solves)
}
