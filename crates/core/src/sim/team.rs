//! Teams in the simulator: `N` UAVs on one target, flown alone or as a
//! team, side by side.
//!
//! Every member is its own [`World`] of the same scenario: the same target
//! script and the same air mass (`World::member`: the wind's draws from
//! the seed), its own sensor and camera noise, its start bunched behind
//! the scenario's UAV (`spacing_m` apart along its heading: the hard case).
//! Each member flies `proposed+est` (`controller::build`, behind the
//! guard) on its own frames. As a team ([`TeamSpec::cooperate`]) every
//! member's detection also becomes a [`Ray`] for the one [`Fuser`]; before
//! each member's step the fused estimate at the frame's capture time, seen
//! from the member's GPS, goes to its controller (`share_estimate`) and
//! the phase law ([`Spacer`]) sets its desired radius. Alone, neither
//! happens: the same members, the same noise, today's controller.
//!
//! The members report the autopilot's wind and their ground velocity
//! (case (a) of `docs/MODEL.md`, "Wind"), in both arms: the fused velocity
//! is over the ground, and a member turns it into the air-relative motion
//! its prediction needs with its own wind. A member can be lost
//! ([`TeamSpec::lose`]): from then on its frames reach no one (no ray, no
//! step; it holds its last command) and the team closes ranks.
//!
//! Unlike [`crate::sim::runner`], the members' controllers are stepped
//! directly, not through the station's `control::VehicleLoop` (its wire
//! decoding, stale and forget rules): the team's station side is not built
//! yet. The alone arm runs the same direct loop, so the comparison isolates
//! the team. [`summary`] reduces a run to the figures of
//! `docs/REPRODUCTION.md`, "Teams". Pure core: no I/O, no clock.

pub mod summary;

use crate::config::Params;
use crate::controller::estimator::{TargetEstimate, VelocityEstimator};
use crate::controller::{self, Command, Controller, Method};
use crate::sim::runner::SIM_DEADLINE_US;
use crate::sim::scenario::{Scenario, ScenarioError};
use crate::sim::world::{Frame, Truth, World, observation};
use crate::team::{FuseParams, Fused, Fuser, PhaseParams, Ray, Spacer};

pub use summary::{TeamSummary, summarize};

/// How a team flies.
#[derive(Debug, Clone, PartialEq)]
pub struct TeamSpec {
    /// Members, at least 1.
    pub members: usize,
    /// Distance between bunched starts along the heading, metres.
    pub spacing_m: f64,
    /// Fly as a team (fused estimate, phase law) or each alone.
    pub cooperate: bool,
    /// Lose member `.0` at `.1` seconds: its frames stop reaching anyone.
    pub lose: Option<(usize, f64)>,
    /// The phase law.
    pub phase: PhaseParams,
}

impl TeamSpec {
    /// `members` bunched 15 m apart, as a team or alone.
    pub fn new(members: usize, cooperate: bool) -> Self {
        Self {
            members,
            spacing_m: 15.0,
            cooperate,
            lose: None,
            phase: PhaseParams::default(),
        }
    }
}

/// Why a team cannot fly.
#[derive(Debug, thiserror::Error)]
pub enum TeamError {
    /// The member count is out of range.
    #[error("a team has 1 to {max} members, not {got}")]
    Members {
        /// Asked for.
        got: usize,
        /// The most.
        max: usize,
    },
    /// A member's scenario does not validate (its start, its air data).
    #[error(transparent)]
    Scenario(#[from] ScenarioError),
    /// The phase law does not fit the airframe.
    #[error(transparent)]
    Phase(#[from] crate::team::phase::PhaseError),
}

/// The most members a team flies (as many as the fuser takes).
pub const MAX_MEMBERS: usize = crate::team::fuse::MAX_MEMBERS;

/// One member at one frame.
#[derive(Debug, Clone, PartialEq)]
pub struct MemberFrame {
    /// Truth at the capture time.
    pub truth: Truth,
    /// Whether the target truly projected inside its image.
    pub in_image: bool,
    /// Whether the member detected the target.
    pub detected: bool,
    /// Its GPS position at the capture time, ENU metres.
    pub gps_xy: [f64; 2],
    /// The command its controller sent, if it stepped.
    pub command: Option<Command>,
    /// The desired radius it flew, metres.
    pub radius_m: f64,
    /// Its own estimator's estimate from its own frames alone (the
    /// estimator `proposed+est` runs), for the comparison with the fused.
    pub own: Option<TargetEstimate>,
    /// Whether it was still in the team.
    pub active: bool,
}

/// All members at one frame time.
#[derive(Debug, Clone, PartialEq)]
pub struct TeamFrame {
    /// The capture time, seconds.
    pub t: f64,
    /// The members, by index.
    pub members: Vec<MemberFrame>,
    /// The fused estimate at `t` (a team with a fix only).
    pub fused: Option<Fused>,
}

/// A finished team run.
#[derive(Debug, Clone, PartialEq)]
pub struct TeamRun {
    /// Scenario name.
    pub scenario: String,
    /// The seed.
    pub seed: u64,
    /// How it flew.
    pub spec: TeamSpec,
    /// The members' parameters (the phase law changes only `R_d`).
    pub params: Params,
    /// Simulated duration, seconds.
    pub duration_s: f64,
    /// One entry per frame time, in order.
    pub frames: Vec<TeamFrame>,
}

/// The members' scenarios: the scenario's UAV moved back by `i * spacing`
/// along its heading, reporting ground velocity and the autopilot's wind.
fn member_scenarios(scenario: &Scenario, spec: &TeamSpec) -> Result<Vec<Scenario>, TeamError> {
    (0..spec.members)
        .map(|i| {
            let mut s = scenario.spec().clone();
            let back = spec.spacing_m * i as f64;
            let (sin, cos) = s.uav.yaw_rad.sin_cos();
            s.uav.position_m = [s.uav.position_m[0] - back * cos, s.uav.position_m[1] - back * sin];
            s.sensors.ground_velocity = true;
            s.sensors.wind_estimate = true;
            Ok(Scenario::from_spec(s)?)
        })
        .collect()
}

/// One member's loop state.
struct Member {
    world: World,
    controller: Box<dyn Controller>,
    own: VelocityEstimator,
    params: Params,
}

/// Fly `spec` on `scenario` with `seed`, to the scenario's duration.
///
/// # Errors
/// A member count out of `1..=MAX_MEMBERS`, a member start the scenario
/// refuses, or a phase law the airframe cannot fly.
pub fn run(scenario: &Scenario, spec: &TeamSpec, seed: u64) -> Result<TeamRun, TeamError> {
    if !(1..=MAX_MEMBERS).contains(&spec.members) {
        return Err(TeamError::Members {
            got: spec.members,
            max: MAX_MEMBERS,
        });
    }
    let mut params = scenario.params().clone();
    params.solver.deadline_us = SIM_DEADLINE_US;
    spec.phase.check(&params)?;
    let mut members: Vec<Member> = member_scenarios(scenario, spec)?
        .iter()
        .enumerate()
        .map(|(i, s)| Member {
            world: World::member(s, seed, i as u64),
            controller: controller::build(Method::ProposedEst, &params),
            own: VelocityEstimator::new(&params.estimator, params.camera.focal_px),
            params: params.clone(),
        })
        .collect();
    let sensors = &scenario.spec().sensors;
    // The GPS's drift is in each ray's origin 1-sigma, not estimated
    // (`docs/MODEL.md`, "Teams: the fused estimate").
    let gps_std = sensors.gps_noise_m.hypot(sensors.gps_drift_m);
    let frame_s = 1.0 / scenario.spec().camera.rate_hz;
    let fuse = FuseParams::from_estimator(&params.estimator, frame_s);
    let mut fuser = Fuser::new(fuse, spec.members);
    let r_d = params.perception.desired_radius_m;
    let mut spacer = Spacer::new(spec.phase.clone(), r_d, spec.members);
    let end = scenario.duration_s();
    let expected = (end / frame_s).ceil() as usize + 2;
    let mut frames = Vec::with_capacity(expected);
    // Bounded: every pass delivers at least one frame or reaches the end.
    for _ in 0..4 * expected + 100 {
        let now = members.iter().map(|m| m.world.time()).fold(f64::INFINITY, f64::min);
        if now >= end - 1e-9 {
            break;
        }
        let due = members.iter().map(|m| m.world.next_delivery_t()).fold(end, f64::min);
        let mut delivered: Vec<Vec<Frame>> = Vec::with_capacity(members.len());
        for m in &mut members {
            m.world.advance((due - m.world.time()).max(0.0));
            delivered.push(m.world.take_frames());
        }
        // The members share the frame clock: the k-th frame of each is of
        // the same capture time.
        let count = delivered.iter().map(Vec::len).min().unwrap_or(0);
        for k in 0..count {
            let row: Vec<&Frame> = delivered.iter().map(|f| &f[k]).collect();
            let active: Vec<bool> = (0..row.len())
                .map(|i| spec.lose.is_none_or(|(j, at)| i != j || row[i].capture_t < at))
                .collect();
            if spec.cooperate {
                for (i, f) in row.iter().enumerate() {
                    if let (true, Some(ray)) = (active[i], ray_of(i, f, gps_std, &params)) {
                        fuser.push(ray);
                    }
                }
            }
            frames.push(step_all(
                &mut members,
                &row,
                &active,
                spec,
                &mut fuser,
                &mut spacer,
                gps_std,
            ));
        }
    }
    Ok(TeamRun {
        scenario: scenario.name().to_owned(),
        seed,
        spec: spec.clone(),
        params,
        duration_s: end,
        frames,
    })
}

/// Member `i`'s detection in `frame` as a ray (its measured attitude,
/// gimbal, GPS and altitude), if it detected the target.
fn ray_of(i: usize, frame: &Frame, gps_std: f64, params: &Params) -> Option<Ray> {
    let s = &frame.sensors;
    Ray::of_detection(
        i,
        frame.capture_t,
        frame.pixel?,
        params.camera.focal_px,
        s.attitude,
        s.gimbal,
        s.gps_xy,
        s.altitude,
        gps_std,
        &params.estimator,
    )
}

/// One frame time: each active member takes the fused estimate and its
/// radius (as a team), steps, and its command applies to its world.
fn step_all(
    members: &mut [Member],
    row: &[&Frame],
    active: &[bool],
    spec: &TeamSpec,
    fuser: &mut Fuser,
    spacer: &mut Spacer,
    gps_std: f64,
) -> TeamFrame {
    let t = row[0].capture_t;
    let fused = if spec.cooperate { fuser.estimate(t) } else { None };
    let positions: Vec<Option<[f64; 2]>> = row
        .iter()
        .zip(active)
        .map(|(f, a)| a.then_some(f.sensors.gps_xy))
        .collect();
    let wind = members
        .iter()
        .find_map(|m| m.controller.wind_estimate())
        .map_or([0.0, 0.0], |w| w.wind);
    let air_velocity = fused.map_or([0.0, 0.0], |f| [f.velocity[0] - wind[0], f.velocity[1] - wind[1]]);
    let p0 = &members[0].params;
    let (v, u_max) = (p0.uav.airspeed_mps, p0.uav.yaw_rate_max);
    let radii: Vec<f64> = if spec.cooperate {
        let target = fused.map(|f| [f.position[0], f.position[1]]);
        spacer.radii(t, target, air_velocity, &positions, v, u_max).to_vec()
    } else {
        vec![p0.perception.desired_radius_m; members.len()]
    };
    let mut out = Vec::with_capacity(members.len());
    for (i, m) in members.iter_mut().enumerate() {
        let f = row[i];
        let obs = observation(f);
        let mut command = None;
        if active[i] {
            if (m.params.perception.desired_radius_m - radii[i]).abs() > 1e-9 {
                m.params.perception.desired_radius_m = radii[i];
                m.controller.set_params(&m.params);
            }
            let shared = fused.map(|e| e.for_member(i, f.sensors.gps_xy, gps_std, None, obs.attitude.yaw));
            m.controller.share_estimate(shared);
            if let Ok(step) = m.controller.step(&obs) {
                m.world.apply(&step.command);
                command = Some(step.command);
            }
        }
        // The member's own estimator on its own frames, in the wind its
        // controller estimated from this frame.
        let own_wind = m.controller.wind_estimate().map(|w| w.wind);
        let own = m.own.observe_in_wind(&obs, own_wind);
        out.push(MemberFrame {
            truth: f.truth,
            in_image: f.in_image,
            detected: f.pixel.is_some(),
            gps_xy: f.sensors.gps_xy,
            command,
            radius_m: m.params.perception.desired_radius_m,
            own,
            active: active[i],
        });
    }
    TeamFrame { t, members: out, fused }
}

#[cfg(test)]
mod tests;
