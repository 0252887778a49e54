//! `proposed+est`: the paper's switching MPC (Algorithm 1, Eqs. 40-43
//! unchanged) predicting with the target's estimated motion.
//!
//! Per frame: the observation is validated, the [`VelocityEstimator`]
//! predicts and fuses it (relative flat-ground position, no GPS), and the
//! estimated ground velocity, turned into the UAV's heading frame at the
//! frame's capture time, becomes the motion term of the extended prediction
//! model (`docs/MODEL.md`, "Target motion"; `costs::Problem::motion`). The
//! velocity is used only while its 1-sigma is below
//! `estimator.trust_std_mps`; otherwise the solve predicts a still target,
//! exactly as the paper's method does. Everything else, the costs, the
//! switching counter, the warm start, the coasting through dropouts and the
//! pan-tilt law, is the proposed method's own code ([`Mpc`]).
//!
//! This module owns only the coupling of the estimator to the MPC; it never
//! changes the paper's costs.

use crate::config::Params;
use crate::controller::estimator::{TargetEstimate, VelocityEstimator};
use crate::controller::mpc::{Mpc, Variant};
use crate::controller::{Controller, Observation, ObservationError, Step};
use crate::model::TargetMotion;

/// The `proposed+est` controller of one vehicle.
#[derive(Debug)]
pub struct ProposedEst {
    params: Params,
    mpc: Mpc,
    estimator: VelocityEstimator,
    last: Option<TargetEstimate>,
}

impl ProposedEst {
    /// A new controller with validated parameters.
    pub fn new(params: &Params) -> Self {
        Self {
            params: params.clone(),
            mpc: Mpc::new(params, Variant::Switching),
            estimator: VelocityEstimator::new(&params.estimator, params.camera.focal_px),
            last: None,
        }
    }

    /// The inner MPC (the proposed method's state), e.g. for its last problem.
    pub fn mpc(&self) -> &Mpc {
        &self.mpc
    }

    /// The motion the prediction takes from `estimate` (heading frame, m/s):
    /// the estimate while its velocity's 1-sigma is below
    /// `trust_std_mps`, a still target otherwise.
    pub fn motion_for(params: &Params, estimate: Option<&TargetEstimate>) -> TargetMotion {
        match estimate {
            Some(e) if e.velocity_std().iter().all(|s| *s < params.estimator.trust_std_mps) => e.motion(),
            _ => TargetMotion::default(),
        }
    }
}

impl Controller for ProposedEst {
    fn name(&self) -> &'static str {
        "proposed+est"
    }

    fn step(&mut self, obs: &Observation) -> Result<Step, ObservationError> {
        // Refused observations change nothing, the estimator included.
        obs.validate(self.params.camera.width_px, self.params.camera.height_px)?;
        self.last = self.estimator.observe(obs);
        let motion = Self::motion_for(&self.params, self.last.as_ref());
        self.mpc.set_target_motion(motion);
        self.mpc.step(obs)
    }

    fn reset(&mut self) {
        self.mpc.reset();
        self.estimator.reset();
        self.last = None;
    }

    fn set_params(&mut self, params: &Params) {
        self.params = params.clone();
        self.mpc.set_params(params);
        self.estimator.set_params(&params.estimator, params.camera.focal_px);
    }

    fn prime(&mut self, previous_yaw_rate: f64) {
        self.mpc.prime(previous_yaw_rate);
    }

    fn target_estimate(&self) -> Option<TargetEstimate> {
        self.last
    }
}
