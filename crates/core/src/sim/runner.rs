//! The closed loop: a [`World`] delivers frames, the station's own
//! per-vehicle loop ([`crate::control::VehicleLoop`], with the scenario's method
//! and parameters) turns each into a command, and the command applies from
//! its arrival (the frame's delivery time; the gimbal's own delay is the
//! world's business). One control step per delivered frame: the frame's
//! `state` and `pixels` messages go in encoded, as the wire carries them
//! (`on_state_bytes`, `on_pixels_bytes`), and the loop's `tick` runs at
//! every [`VehicleLoop::next_deadline`] as the station's vehicle task runs
//! it, so every simulation runs the station's decoding, ordering, history,
//! clamps and its stale, uncommanded and forget rules, not a copy of them.
//! A vehicle the loop forgets is discovered again, with a fresh loop, by
//! its next message, as on the station. The scenario's link outages
//! (`[link] outages_s`) lose what the vehicle sends in them.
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

use crate::control::event::Event;
use crate::control::{Effect, LoopConfig, Membership, VehicleLoop};
use crate::controller::estimator::TargetEstimate;
use crate::controller::wind::WindEstimate;
use crate::controller::{Command, Method, Step};
use crate::geometry::{self, Attitude, Pixel};
use crate::sim::scenario::Scenario;
use crate::sim::world::{Frame, Truth, World};
use crate::wire::{self, ownership::Roster};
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
    /// One record per delivered frame, in time order (with no step when
    /// the link lost it).
    pub records: Vec<Record>,
    /// What the loop recorded besides the states, frames, commands and
    /// samples (which `records` holds): the vehicle's discovery, link
    /// changes, the uncommanded rule, ownership, rejection tallies; each at
    /// its simulated time, seconds.
    pub events: Vec<(f64, Event)>,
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
        closed.tick_until(due);
        world.advance((due - world.time()).max(0.0));
        for frame in world.take_frames() {
            // A frame the link loses never reaches the station: no step.
            let step = if spec.link.up_at(world.time()) {
                closed.step(&mut world, &frame)
            } else {
                None
            };
            let controller = closed.lp.as_ref().map(VehicleLoop::controller);
            records.push(Record {
                t: frame.capture_t,
                truth: frame.truth,
                pixel: frame.pixel,
                in_image: frame.in_image,
                truth_ideal_pixel: truth_ideal_pixel(&frame.truth, focal, alpha),
                step,
                estimate: controller.and_then(|c| c.target_estimate()),
                wind_estimate: controller.and_then(|c| c.wind_estimate()),
            });
        }
        if world.time() - last_progress >= 1.0 {
            last_progress = world.time();
            progress(world.time());
        }
    }
    closed.tick_until(end);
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
        events: closed.events,
    }
}

/// The most ticks between two deliveries (each deadline is later than the
/// last tick, so this bounds a runaway, never a correct loop: a gap has a
/// handful of deadlines).
const MAX_TICKS_PER_GAP: usize = 10_000;

/// The station's loop around one simulated vehicle: its frames go in as
/// the vehicle's encoded `state` and `pixels`, time goes in as ticks, and
/// the command it publishes applies to the world.
struct ClosedLoop {
    config: LoopConfig,
    params: crate::config::Params,
    /// The loop, while the station knows the vehicle (`None` once it
    /// forgot it, until its next message).
    lp: Option<VehicleLoop>,
    stations: Roster,
    seq: u64,
    effects: Vec<Effect>,
    events: Vec<(f64, Event)>,
}

impl ClosedLoop {
    fn new(method: Method, params: &crate::config::Params) -> Self {
        let config = LoopConfig {
            method,
            // The runner keeps no recording of states and frames.
            record: false,
            ..LoopConfig::default()
        };
        let stations = Roster::of([config.station.as_str()]);
        let mut closed = Self {
            config,
            params: params.clone(),
            lp: None,
            stations,
            seq: 0,
            effects: Vec::new(),
            events: Vec::new(),
        };
        closed.discover(0.0);
        closed
    }

    /// The vehicle is discovered at `now` (as the station's router starts
    /// a vehicle task): a fresh loop.
    fn discover(&mut self, now: f64) {
        let lp = VehicleLoop::new("sim", self.config.clone(), self.params.clone(), now, &mut self.effects);
        self.carry_out(None, now);
        self.lp = Some(lp);
    }

    /// Tick the loop at each of its deadlines before `t`, as the station's
    /// vehicle task wakes at them (a message due at the same instant goes
    /// first, as the task takes its queue before its timer).
    fn tick_until(&mut self, t: f64) {
        for _ in 0..MAX_TICKS_PER_GAP {
            let Some(lp) = self.lp.as_mut() else { return };
            let at = lp.next_deadline();
            if at >= t {
                return;
            }
            lp.tick(at, &mut self.effects);
            self.carry_out(None, at);
        }
    }

    /// One frame through the loop; its command, if one went out, applies.
    fn step(&mut self, world: &mut World, frame: &Frame) -> Option<Step> {
        self.seq += 1;
        let now = world.time();
        let state = wire::encode(&frame.wire_state());
        let pixels = wire::encode(&frame.wire_pixels(self.seq));
        if self.lp.is_none() {
            self.discover(now);
        }
        let members = Membership::new(&self.stations, 0);
        let lp = self.lp.as_mut()?;
        lp.on_state_bytes(now, &state, &mut self.effects);
        let step = lp.on_pixels_bytes(now, &pixels, members, &mut self.effects);
        self.carry_out(Some(world), now);
        step
    }

    /// Carry out the loop's effects at `now`: a command applies to the
    /// world (when there is one: ticks make none), the events are kept, a
    /// forgotten vehicle's loop goes.
    fn carry_out(&mut self, mut world: Option<&mut World>, now: f64) {
        for fx in self.effects.drain(..) {
            match fx {
                Effect::Command(c) => {
                    if let Some(w) = world.as_deref_mut() {
                        w.apply(&Command {
                            yaw_rate: c.yaw_rate,
                            pan_rate: c.pan_rate,
                            tilt_rate: c.tilt_rate,
                        });
                    }
                    if let Some(lp) = self.lp.as_mut() {
                        lp.command_sent(now);
                    }
                }
                Effect::Record(e) => self.events.push((now, e)),
                Effect::Forget => self.lp = None,
                Effect::Status(_) | Effect::Sample { .. } | Effect::Fleet(_) | Effect::Claim(_) => {}
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::control::event::{LinkChange, LinkEvent};

    /// When the run's loop recorded `link`.
    fn link_times(run: &Run, link: LinkChange) -> Vec<f64> {
        run.events
            .iter()
            .filter(|(_, e)| *e == Event::Link(LinkEvent { link }))
            .map(|(t, _)| *t)
            .collect()
    }

    /// The link drops for 65 s: the loop's rules run as on the station.
    /// Nothing arrives, so `data_timeout_ms` after the last frame the
    /// vehicle is stale (no command goes out), `forget_stale_s` later it is
    /// forgotten, and its first frame after the outage makes a new vehicle
    /// that is commanded again. Without ticks (the runner before) none of
    /// this happened: the loop never learnt that time passed.
    #[test]
    fn a_vehicle_whose_link_drops_goes_stale_is_forgotten_and_comes_back() {
        let text = "duration_s = 90.0\n[link]\noutages_s = [[10.0, 75.0]]\n[target]\n";
        let s = Scenario::from_toml(text, "input", "t").unwrap();
        let run = run(&s, Method::Lsm, 5);
        let config = LoopConfig::default();
        let period = 1.0 / s.spec().camera.rate_hz;
        let latency = s.spec().camera.latency_s;
        // The last frame delivered before the outage, and the first after.
        let delivered = |r: &Record| r.t + latency;
        let last = run
            .records
            .iter()
            .map(delivered)
            .filter(|t| *t < 10.0)
            .fold(0.0, f64::max);
        let back = run.records.iter().map(delivered).find(|t| *t >= 75.0).unwrap();
        let stale = link_times(&run, LinkChange::Stale);
        let forgotten = link_times(&run, LinkChange::Forgotten);
        assert_eq!(stale.len(), 1, "{:?}", run.events);
        assert_eq!(forgotten.len(), 1, "{:?}", run.events);
        assert!(
            (stale[0] - (last + config.data_timeout_s())).abs() < 1e-9,
            "stale at {}",
            stale[0]
        );
        assert!((forgotten[0] - (stale[0] + config.forget_stale_s)).abs() < 1e-9);
        let found: Vec<f64> = run
            .events
            .iter()
            .filter(|(_, e)| matches!(e, Event::Vehicle(_)))
            .map(|(t, _)| *t)
            .collect();
        assert_eq!(found, [0.0, back], "discovered at the start and after the outage");
        // No step in the outage; steps again right after it.
        let stepped = |a: f64, b: f64| {
            run.records
                .iter()
                .filter(|r| (a..b).contains(&delivered(r)) && r.step.is_some())
                .count()
        };
        assert_eq!(stepped(10.0, 75.0), 0);
        let after = stepped(75.0, 80.0);
        assert!(
            after as f64 >= 0.9 * 5.0 / period,
            "{after} steps in the 5 s after the outage"
        );
    }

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
