//! The closed loop: a [`World`] delivers frames, the station's own
//! per-vehicle loop ([`crate::control::VehicleLoop`], with the scenario's method
//! and parameters) turns each into a command, and the command applies from
//! its arrival (the frame's delivery time; the gimbal's own delay is the
//! world's business). One control step per delivered frame: the frame's
//! `state` and `pixels` messages go in exactly as a vehicle sends them, so
//! every simulation runs the station's ordering, history, clamps and
//! rules, not a copy of them.
//!
//! Deterministic for a seed: simulated time never waits for the solver, so
//! the runner lifts the solver's wall-clock deadline to its maximum
//! ([`SIM_DEADLINE_US`]) and the iteration limits alone bound each solve;
//! otherwise a loaded machine would change the commands. Solve times are
//! still measured and reported (and a real-time deadline is the vehicle's
//! and the station's business).
//!
//! The runner records one [`Record`] per frame; `metrics` and `plot` read
//! them. It owns no I/O: writing files is `cli`'s job.

use crate::control::{Effect, LoopConfig, Membership, VehicleLoop};
use crate::controller::estimator::TargetEstimate;
use crate::controller::wind::WindEstimate;
use crate::controller::{Command, Method, Step};
use crate::geometry::{self, Attitude, Pixel};
use crate::sim::scenario::Scenario;
use crate::sim::world::{Frame, Truth, World};
use crate::wire::ownership::Roster;
use nalgebra::Vector3;

/// The solver deadline used in simulation, microseconds (the largest
/// `solver.deadline_us` admits): see the module docs.
pub const SIM_DEADLINE_US: u64 = 1_000_000;

/// One control step: the frame, the truth at its capture time and what the
/// controller did with it.
#[derive(Debug, Clone, PartialEq)]
pub struct Record {
    /// Capture time of the frame, seconds.
    pub t: f64,
    /// Truth at capture time.
    pub truth: Truth,
    /// The detected pixel `(u1, v1)`, pixels from the image centre.
    pub pixel: Option<Pixel>,
    /// Whether the target truly projected inside the image.
    pub in_image: bool,
    /// The truth ideal-state pixel `s2` (Eq. 7): the true direction to the
    /// target seen from the ideal-state camera at the true heading, nominal
    /// focal length and nominal `alpha`. `None` at or above its horizon.
    pub truth_ideal_pixel: Option<Pixel>,
    /// The controller's step, or `None` if it refused the observation.
    pub step: Option<Step>,
    /// The controller's target estimate after the step (relative position,
    /// velocity and covariance; `proposed+est` only).
    pub estimate: Option<TargetEstimate>,
    /// The controller's wind estimate after the step, when it makes one.
    pub wind_estimate: Option<WindEstimate>,
}

/// A finished closed-loop run.
#[derive(Debug, Clone, PartialEq)]
pub struct Run {
    /// Scenario name.
    pub scenario: String,
    /// The method flown.
    pub method: Method,
    /// The seed.
    pub seed: u64,
    /// Simulated duration, seconds.
    pub duration_s: f64,
    /// `R_M`, metres (from the scenario's params).
    pub range_limit_m: f64,
    /// Camera frame period, seconds.
    pub frame_period_s: f64,
    /// The scenario's controller parameters.
    pub params: crate::config::Params,
    /// One record per delivered frame, in time order.
    pub records: Vec<Record>,
}

/// The truth ideal-state pixel of a frame (see [`Record::truth_ideal_pixel`]).
pub fn truth_ideal_pixel(truth: &Truth, focal_px: f64, alpha: f64) -> Option<Pixel> {
    let level = Attitude {
        roll: 0.0,
        pitch: 0.0,
        yaw: truth.yaw,
    };
    let r = geometry::world_from_camera(level, geometry::ideal_gimbal(alpha));
    let d = Vector3::new(
        truth.target_xy[0] - truth.uav_xy[0],
        truth.target_xy[1] - truth.uav_xy[1],
        -truth.altitude,
    );
    geometry::project(r.transpose() * d, focal_px)
}

/// Run `method` on `scenario` with `seed`, to the scenario's duration.
pub fn run(scenario: &Scenario, method: Method, seed: u64) -> Run {
    run_with_progress(scenario, method, seed, &mut |_| {})
}

/// As [`run`], calling `progress` with the simulated time (seconds) about
/// once per simulated second.
pub fn run_with_progress(scenario: &Scenario, method: Method, seed: u64, progress: &mut dyn FnMut(f64)) -> Run {
    let mut params = scenario.params().clone();
    params.solver.deadline_us = SIM_DEADLINE_US;
    let spec = scenario.spec();
    let mut world = World::new(scenario, seed);
    let mut closed = ClosedLoop::new(method, &params);
    let end = scenario.duration_s();
    let alpha = params.alpha();
    let focal = params.camera.focal_px;
    let expected = (end * spec.camera.rate_hz).ceil() as usize + 2;
    let mut records = Vec::with_capacity(expected);
    // Bounded: every pass delivers at least one frame or reaches the end.
    let max_passes = 4 * expected + 100;
    let mut last_progress = -1.0;
    for _ in 0..max_passes {
        if world.time() >= end - 1e-9 {
            break;
        }
        let due = world.next_delivery_t().min(end);
        world.advance((due - world.time()).max(0.0));
        for frame in world.take_frames() {
            let step = closed.step(&mut world, &frame);
            let lp = &closed.lp;
            records.push(Record {
                t: frame.capture_t,
                truth: frame.truth,
                pixel: frame.pixel,
                in_image: frame.in_image,
                truth_ideal_pixel: truth_ideal_pixel(&frame.truth, focal, alpha),
                step,
                estimate: lp.controller().target_estimate(),
                wind_estimate: lp.controller().wind_estimate(),
            });
        }
        if world.time() - last_progress >= 1.0 {
            last_progress = world.time();
            progress(world.time());
        }
    }
    progress(world.time());
    Run {
        scenario: scenario.name().to_owned(),
        method,
        seed,
        duration_s: end,
        range_limit_m: params.perception.range_limit_m,
        frame_period_s: 1.0 / spec.camera.rate_hz,
        params,
        records,
    }
}

/// The station's loop around one simulated vehicle: its frames go in as
/// the vehicle's `state` and `pixels`, and the command it publishes applies
/// to the world.
struct ClosedLoop {
    lp: VehicleLoop,
    stations: Roster,
    seq: u64,
    effects: Vec<Effect>,
}

impl ClosedLoop {
    fn new(method: Method, params: &crate::config::Params) -> Self {
        let config = LoopConfig {
            method,
            // The runner keeps no recording.
            record: false,
            ..LoopConfig::default()
        };
        let stations = Roster::of([config.station.as_str()]);
        let mut effects = Vec::new();
        let lp = VehicleLoop::new("sim", config, params.clone(), 0.0, &mut effects);
        Self {
            lp,
            stations,
            seq: 0,
            effects,
        }
    }

    /// One frame through the loop; its command, if one went out, applies.
    fn step(&mut self, world: &mut World, frame: &Frame) -> Option<Step> {
        self.seq += 1;
        let now = world.time();
        self.effects.clear();
        self.lp.on_state(now, frame.wire_state(), &mut self.effects);
        let members = Membership::new(&self.stations, 0);
        let step = self
            .lp
            .on_pixels(now, frame.wire_pixels(self.seq), members, &mut self.effects);
        for fx in &self.effects {
            if let Effect::Command(c) = fx {
                world.apply(&Command {
                    yaw_rate: c.yaw_rate,
                    pan_rate: c.pan_rate,
                    tilt_rate: c.tilt_rate,
                });
                self.lp.command_sent(now);
            }
        }
        step
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn static_target_run_is_deterministic_and_stays_close() {
        let s = Scenario::from_toml("duration_s = 20.0\n[target]\n", "input", "t").unwrap();
        let a = run(&s, Method::Lsm, 5);
        let b = run(&s, Method::Lsm, 5);
        assert_eq!(a.records.len(), b.records.len());
        assert!(a.records.len() >= 300, "{}", a.records.len());
        for (x, y) in a.records.iter().zip(&b.records) {
            assert_eq!(x.truth, y.truth);
            assert_eq!(x.pixel, y.pixel);
        }
        let max_r = a.records.iter().map(|r| r.truth.range_m).fold(0.0, f64::max);
        assert!(max_r < 100.0, "max range {max_r}");
    }
}
