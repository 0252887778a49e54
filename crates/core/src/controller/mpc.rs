//! The switching soft-constrained MPC of Algorithm 1, and its unswitched
//! variant `P_1,soft` (Eq. 30).
//!
//! Per frame: `(u1, v1)` to `(u2, v2)` ([`perceive`], Eq. 7), the switching
//! counter `n1` ([`Switch`], Eqs. 40-43) selects the cost, the warm start
//! (the LSM law propagated over the horizon on the first step, Eq. 31; the
//! previous optimum shifted by one with its last element repeated after,
//! Eq. 32), one solve ([`MpcSolver`]), the first element as the yaw-rate
//! command (through [`enforce_yaw_limits`], so Eqs. 12-13 hold exactly) and
//! the pan-tilt law (Eq. 9).
//!
//! A detection dropout no longer than `perception.coast_s` follows the last
//! solve's plan: each missed frame applies the next element of the shifted
//! optimum (Eq. 32) with the pan counter-rotating against the turn, and keeps
//! the mode and the switching counter. A longer gap is a lost target (no
//! detection, or a ray that misses the ground), which flies the
//! safe clockwise orbit ([`lost_yaw_rate`]) with the gimbal held; the warm
//! start and the switching counter then restart from Eq. 31 and Eq. 43 when
//! the target comes back. This module owns the per-vehicle controller state
//! only; the costs live in `costs`, the numerics in `solver`.

use crate::config::Params;
use crate::controller::costs::{CostKind, Problem};
use crate::controller::solver::MpcSolver;
use crate::controller::switching::Switch;
use crate::controller::{
    Command, Controller, Observation, ObservationError, SolveStatus, Step, enforce_yaw_limits, gimbal, lost_yaw_rate,
    lsm, model_for, perceive,
};
use crate::model::TargetMotion;
use crate::wire::Mode;

/// Which MPC variant runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Variant {
    /// Algorithm 1: the cost follows the switching counter (Eq. 40).
    Switching,
    /// `P_1,soft` (Eq. 30): `J_1,soft` always.
    P1Soft,
}

/// The MPC controller of one vehicle.
#[derive(Debug)]
pub struct Mpc {
    params: Params,
    variant: Variant,
    solver: MpcSolver,
    switch: Switch,
    /// The warm start for the next solve, rad/s (already shifted, Eq. 32).
    warm: Vec<f64>,
    /// Whether `warm` holds a shifted optimum; if not, Eq. 31 runs first.
    warm_valid: bool,
    /// `u_psi(k-1)`, the last command returned, rad/s.
    previous: f64,
    /// Capture time of the last frame with the target seen, seconds, and
    /// the mode it ran.
    last_seen: Option<(f64, Mode)>,
    /// The last solve's problem and the initial guess it started from
    /// (rad/s), kept so benchmarks can replay the operational solves.
    last: Option<Problem>,
    last_initial: Vec<f64>,
    /// The target motion the next solve predicts with (heading frame, m/s);
    /// zero, the paper's still target, unless [`Mpc::set_target_motion`]
    /// sets it.
    motion: TargetMotion,
}

impl Mpc {
    /// A new controller with validated parameters.
    pub fn new(params: &Params, variant: Variant) -> Self {
        Self {
            params: params.clone(),
            variant,
            solver: MpcSolver::new(params),
            switch: Switch::new(params.mpc.n_max, params.mpc.switching),
            warm: vec![0.0; params.mpc.horizon],
            warm_valid: false,
            previous: 0.0,
            last_seen: None,
            last: None,
            last_initial: vec![0.0; params.mpc.horizon],
            motion: TargetMotion::default(),
        }
    }

    /// Fly the orbit of radius `radius_m` (metres) from now on: the ideal
    /// state's `alpha = atan(H / R_d)` (Eqs. 17-18) and the lost-target
    /// circle take it in place of `perception.desired_radius_m`.
    pub fn set_desired_radius(&mut self, radius_m: f64) {
        if radius_m.is_finite() && radius_m > 0.0 {
            self.params.perception.desired_radius_m = radius_m;
        }
    }

    /// The orbit radius the MPC flies, metres.
    pub fn desired_radius(&self) -> f64 {
        self.params.perception.desired_radius_m
    }

    /// Predict the next solves with the target moving at `motion` (m/s, in
    /// the UAV's heading frame at the frame's capture time; see
    /// `costs::Problem::motion`). A non-finite value reverts to the still
    /// target of Eq. 8.
    pub fn set_target_motion(&mut self, motion: TargetMotion) {
        self.motion = if motion.forward.is_finite() && motion.left.is_finite() {
            motion
        } else {
            TargetMotion::default()
        };
    }

    /// The problem of the last solve and the initial guess it started from
    /// (rad/s, `N_p` elements: the warm start of Eq. 31 or Eq. 32), or
    /// `None` when the last step needed no solve (lost target).
    pub fn last_problem(&self) -> Option<(&Problem, &[f64])> {
        self.last.as_ref().map(|p| (p, self.last_initial.as_slice()))
    }

    /// The warm start the next solve will start from, rad/s (`N_p`
    /// elements; meaningful only when [`Mpc::has_warm_start`] holds).
    pub fn warm_start(&self) -> &[f64] {
        &self.warm
    }

    /// Whether the next solve starts from a shifted optimum (Eq. 32) rather
    /// than the LSM sequence (Eq. 31).
    pub fn has_warm_start(&self) -> bool {
        self.warm_valid
    }

    /// The solver, e.g. to solve a problem cold for comparison.
    pub fn solver_mut(&mut self) -> &mut MpcSolver {
        &mut self.solver
    }

    /// `u_psi(k-1)`: the last command returned (or primed), rad/s.
    pub fn previous(&self) -> f64 {
        self.previous
    }

    /// The variant.
    pub fn variant(&self) -> Variant {
        self.variant
    }

    /// A frame without the target: coast on the plan if the last sighting
    /// is recent enough, else the lost-target orbit.
    fn unseen(&mut self, obs: &Observation, started: std::time::Instant) -> Step {
        let p = &self.params;
        let recent = self
            .last_seen
            .filter(|(t, _)| self.warm_valid && obs.t >= *t && obs.t - *t <= p.perception.coast_s);
        let Some((_, mode)) = recent else {
            return self.lost(obs, started);
        };
        let (u_max, a_max) = (p.uav.yaw_rate_max, p.uav.yaw_rate_step_max);
        let planned = self.warm.first().copied().unwrap_or(self.previous);
        let yaw_rate = enforce_yaw_limits(planned, self.previous, u_max, a_max);
        let (pan_rate, tilt_rate) = gimbal::coast(obs.gimbal, yaw_rate, p.mpc.dt_s, &p.gimbal);
        shift(&mut self.warm);
        self.previous = yaw_rate;
        Step {
            command: Command {
                yaw_rate,
                pan_rate,
                tilt_rate,
            },
            mode,
            ideal_pixel: None,
            perception: None,
            n1: self.switch.count(),
            solve: SolveStatus::closed_form(started.elapsed().as_secs_f64() * 1e6),
        }
    }

    fn lost(&mut self, obs: &Observation, started: std::time::Instant) -> Step {
        let p = &self.params;
        let yaw_rate = lost_yaw_rate(obs, p, self.previous);
        let (pan_rate, tilt_rate) = gimbal::hold(obs.gimbal, p.mpc.dt_s, &p.gimbal);
        self.previous = yaw_rate;
        self.warm_valid = false;
        self.last_seen = None;
        self.switch.reset();
        self.last = None;
        Step {
            command: Command {
                yaw_rate,
                pan_rate,
                tilt_rate,
            },
            mode: Mode::Lost,
            ideal_pixel: None,
            perception: None,
            n1: None,
            solve: SolveStatus::closed_form(started.elapsed().as_secs_f64() * 1e6),
        }
    }
}

fn shift(u: &mut [f64]) {
    if u.len() > 1 {
        u.copy_within(1.., 0);
    }
}

impl Controller for Mpc {
    fn name(&self) -> &'static str {
        match self.variant {
            Variant::Switching => "proposed",
            Variant::P1Soft => "p1soft",
        }
    }

    fn step(&mut self, obs: &Observation) -> Result<Step, ObservationError> {
        obs.validate(self.params.camera.width_px, self.params.camera.height_px)?;
        let started = std::time::Instant::now();
        let (Some(pixel), Some((s2, perception))) = (obs.pixel, perceive(obs, &self.params)) else {
            return Ok(self.unseen(obs, started));
        };
        let p = &self.params;
        let model = model_for(obs, p);
        let (n1, cost_mode) = match self.variant {
            Variant::Switching => {
                let (n1, mode) = self.switch.update(perception.g1);
                (Some(n1), mode)
            }
            Variant::P1Soft => (None, Mode::P1Soft),
        };
        let kind = match cost_mode {
            Mode::J2 => CostKind::J2,
            Mode::Jg => CostKind::Jg,
            _ => CostKind::J1,
        };
        if !self.warm_valid {
            lsm::lsm_sequence(&model, s2, self.previous, p, &mut self.warm);
        }
        let problem = Problem {
            model,
            start: s2,
            previous: self.previous,
            kind,
            motion: self.motion,
        };
        self.last = Some(problem);
        self.last_initial.clear();
        self.last_initial.extend_from_slice(&self.warm);
        let solve = self.solver.solve(&problem, &mut self.warm);
        let (u_max, a_max) = (p.uav.yaw_rate_max, p.uav.yaw_rate_step_max);
        let first = self.warm.first().copied().unwrap_or(self.previous);
        let yaw_rate = enforce_yaw_limits(first, self.previous, u_max, a_max);
        let (pan_rate, tilt_rate) =
            gimbal::pan_tilt_rates(pixel, p.camera.focal_px, obs.gimbal, yaw_rate, p.mpc.dt_s, &p.gimbal);
        // Eq. 32: the next warm start is this optimum shifted by one, its
        // last element repeated.
        shift(&mut self.warm);
        self.warm_valid = true;
        self.previous = yaw_rate;
        self.last_seen = Some((obs.t, cost_mode));
        let mode = if solve.fallback { Mode::Fallback } else { cost_mode };
        Ok(Step {
            command: Command {
                yaw_rate,
                pan_rate,
                tilt_rate,
            },
            mode,
            ideal_pixel: Some(s2),
            perception: Some(perception),
            n1,
            solve,
        })
    }

    fn reset(&mut self) {
        self.switch.reset();
        self.warm_valid = false;
        self.previous = 0.0;
        self.last_seen = None;
    }

    fn set_params(&mut self, params: &Params) {
        self.params = params.clone();
        self.solver.set_params(params);
        self.switch.reconfigure(params.mpc.n_max, params.mpc.switching);
        if self.warm.len() != params.mpc.horizon {
            self.warm = vec![0.0; params.mpc.horizon];
            self.warm_valid = false;
            self.last = None;
        }
        self.previous = self.previous.clamp(-params.uav.yaw_rate_max, params.uav.yaw_rate_max);
    }

    fn prime(&mut self, previous_yaw_rate: f64) {
        let u_max = self.params.uav.yaw_rate_max;
        let u = if previous_yaw_rate.is_finite() {
            previous_yaw_rate.clamp(-u_max, u_max)
        } else {
            0.0
        };
        self.previous = u;
        self.warm.iter_mut().for_each(|x| *x = u);
        self.warm_valid = true;
    }
}
