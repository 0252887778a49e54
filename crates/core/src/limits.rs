//! The ranges a vehicle's numbers must lie in, declared once: the wire
//! decoders (`wire`) refuse a message outside them, and the
//! controller's own check of an observation (`controller::Observation::validate`)
//! holds every input to the same bounds, so a caller that skips the wire
//! (the simulator, a bench) meets the same rules. The physical bounds of
//! the controller parameters live here too ([`params`]): the one place the
//! file loader, the `config` queryable, the dashboard and the vehicle's
//! gate take them from. This module holds numbers only; it checks nothing
//! itself beyond [`Limit::admits`].

/// A closed range `[lo, hi]` for one named field, with its rule in words.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Limit {
    /// The field's name on the wire.
    pub field: &'static str,
    /// The smallest value admitted.
    pub lo: f64,
    /// The largest value admitted.
    pub hi: f64,
    /// The rule, as an error message says it.
    pub reason: &'static str,
}

impl Limit {
    /// Whether `x` is finite and inside the range.
    pub fn admits(&self, x: f64) -> bool {
        x.is_finite() && x >= self.lo && x <= self.hi
    }
}

/// Roll, positive right wing down, rad.
pub const ROLL: Limit = Limit {
    field: "roll",
    lo: -1.4,
    hi: 1.4,
    reason: "must be within +-1.4 rad",
};

/// Pitch, positive nose up, rad.
pub const PITCH: Limit = Limit {
    field: "pitch",
    lo: -1.4,
    hi: 1.4,
    reason: "must be within +-1.4 rad",
};

/// Gimbal tilt, positive up, rad.
pub const TILT: Limit = Limit {
    field: "tilt",
    lo: -1.6,
    hi: 1.6,
    reason: "must be within +-1.6 rad",
};

/// Airspeed `V_t`, m/s.
pub const AIRSPEED: Limit = Limit {
    field: "airspeed",
    lo: 1.0,
    hi: 100.0,
    reason: "must be in [1, 100] m/s",
};

/// Altitude above the target's ground `H`, m.
pub const ALTITUDE: Limit = Limit {
    field: "altitude",
    lo: 1.0,
    hi: 5000.0,
    reason: "must be in [1, 5000] m",
};

/// The norm of a ground velocity or a wind the controller takes, m/s.
pub const AIR_DATA_SPEED_MAX_MPS: f64 = 100.0;

/// A parameter's range `[lo, hi]` (`lo` = [`POS`] for `(0, hi]`).
const fn param(field: &'static str, lo: f64, hi: f64, reason: &'static str) -> Limit {
    Limit { field, lo, hi, reason }
}

/// The smallest positive value, for ranges that exclude 0.
const POS: f64 = f64::MIN_POSITIVE;

/// The physical bounds of every controller parameter (`config::Params`),
/// each one a real airframe, camera and computer can have. They are the
/// one source of truth: the parameter file loader, the `config` queryable
/// and the dashboard's operator changes all reach them through
/// `Params::validate`, and the vehicle's command gate refuses anything
/// beyond the rates it announces, which are drawn from the same bounds.
/// The relations between fields (R_d within Eqs. 17-18, `dR < R_M`,
/// escort and guard shares in order) are checked by `Params::validate`.
pub mod params {
    use super::{Limit, POS, param};

    /// Focal length, px: from a fish-eye to a long telephoto.
    pub const FOCAL_PX: Limit = param("camera.focal_px", 1.0, 1.0e5, "must be in [1, 100000] px");
    /// Image width and height, px.
    pub const IMAGE_PX: Limit = param("camera.width_px", 2.0, 16384.0, "must be in [2, 16384] px");
    /// Nominal airspeed, m/s (the wire's airspeed range).
    pub const AIRSPEED_MPS: Limit = param("uav.airspeed_mps", 1.0, 100.0, "must be in [1, 100] m/s");
    /// Nominal altitude above the target, m (the wire's altitude range).
    pub const ALTITUDE_M: Limit = param("uav.altitude_m", 1.0, 5000.0, "must be in [1, 5000] m");
    /// `u_max` (Eq. 12), rad/s: a coordinated turn at 60 deg of bank and
    /// 10 m/s is g tan(60 deg) / V = 1.7 rad/s, beyond any fixed wing's
    /// sustained turn; 2 rad/s bounds every airframe.
    pub const YAW_RATE_MAX: Limit = param(
        "uav.yaw_rate_max",
        0.01,
        2.0,
        "must be in [0.01, 2] rad/s (a fixed wing at 60 deg of bank and 10 m/s turns at 1.7 rad/s)",
    );
    /// `a_max` (Eq. 13), rad/s per control step: at most a whole `u_max`
    /// range per step.
    pub const YAW_RATE_STEP_MAX: Limit = param(
        "uav.yaw_rate_step_max",
        1.0e-4,
        2.0,
        "must be in [0.0001, 2] rad/s per step",
    );
    /// `R_M`, m: a camera that resolves a vehicle-sized target beyond
    /// 5 km is not a tracking camera.
    pub const RANGE_LIMIT_M: Limit = param("perception.range_limit_m", 1.0, 5000.0, "must be in [1, 5000] m");
    /// `dR` (Eq. 27), m: also below `R_M`.
    pub const RANGE_MARGIN_M: Limit = param("perception.range_margin_m", 0.0, 5000.0, "must be in [0, 5000] m");
    /// `R_d`, m: also within Eqs. 17-18 (`V_t / u_max` .. `R_M`).
    pub const DESIRED_RADIUS_M: Limit = param("perception.desired_radius_m", 1.0, 5000.0, "must be in [1, 5000] m");
    /// Detection dropouts coasted through, s.
    pub const COAST_S: Limit = param("perception.coast_s", 0.0, 10.0, "must be in [0, 10] s");
    /// `N_p`, steps.
    pub const HORIZON: Limit = param("mpc.horizon", 1.0, 400.0, "must be in [1, 400]");
    /// The prediction step, s.
    pub const DT_S: Limit = param("mpc.dt_s", 1.0e-3, 1.0, "must be in [0.001, 1] s");
    /// A cost weight that must be positive (`Q_s`, `Q_s,g`, `Q_u`):
    /// twelve orders of magnitude around the defaults' 1 to 3e5.
    pub const WEIGHT: Limit = param("mpc weight", POS, 1.0e12, "must be in (0, 1e12]");
    /// A cost weight that may be 0 (the betas, `a_2`).
    pub const PENALTY: Limit = param("mpc penalty", 0.0, 1.0e12, "must be in [0, 1e12]");
    /// The switching counter's threshold.
    pub const N_MAX: Limit = param("mpc.n_max", 1.0, 10_000.0, "must be in [1, 10000]");
    /// The hinges' smoothing width, relative.
    pub const HINGE_SMOOTHING: Limit = param("mpc.hinge_smoothing", POS, 10.0, "must be in (0, 10]");
    /// The solver's stopping tolerance.
    pub const TOLERANCE: Limit = param("solver.tolerance", POS, 1.0, "must be in (0, 1]");
    /// The solver's iterations per solve.
    pub const MAX_ITERATIONS: Limit = param("solver.max_iterations", 1.0, 100_000.0, "must be in [1, 100000]");
    /// The solver's deadline, us: one second at most.
    pub const DEADLINE_US: Limit = param("solver.deadline_us", 1.0, 1.0e6, "must be in [1, 1000000] us");
    /// PANOC's L-BFGS memory.
    pub const LBFGS_MEMORY: Limit = param("solver.lbfgs_memory", 1.0, 100.0, "must be in [1, 100]");
    /// A gimbal rate limit, rad/s: the wire's command range (`MAX_CMD_RATE`).
    pub const GIMBAL_RATE_MAX: Limit = param(
        "gimbal.pan_rate_max",
        0.01,
        10.0,
        "must be in [0.01, 10] rad/s (a pan-tilt head slews at most a few rad/s)",
    );
    /// A feedback gain, 1/s (the gimbal's, LSM's, the heading loops').
    pub const GAIN: Limit = param("gain", POS, 100.0, "must be in (0, 100] 1/s");
    /// A speed or its standard deviation, m/s.
    pub const SPEED_MPS: Limit = param("speed", POS, 100.0, "must be in (0, 100] m/s");
    /// An acceleration's standard deviation, m/s^2.
    pub const ACCEL_MPS2: Limit = param("acceleration", POS, 100.0, "must be in (0, 100] m/s^2");
    /// A distance or its standard deviation, m.
    pub const DISTANCE_M: Limit = param("distance", 0.0, 5000.0, "must be in [0, 5000] m");
    /// A positive distance or its standard deviation, m.
    pub const POSITIVE_DISTANCE_M: Limit = param("distance", POS, 5000.0, "must be in (0, 5000] m");
    /// A pixel's standard deviation, px.
    pub const PIXEL_STD_PX: Limit = param("estimator.pixel_std_px", 0.0, 1000.0, "must be in [0, 1000] px");
    /// An angle's standard deviation, rad.
    pub const ANGLE_STD_RAD: Limit = param("angle std", 0.0, 1.0, "must be in [0, 1] rad");
    /// A time constant or gap, s: an hour at most.
    pub const TIME_S: Limit = param("time", POS, 3600.0, "must be in (0, 3600] s");
    /// A share of a range (escort and guard thresholds), dimensionless.
    pub const SHARE: Limit = param("share", POS, 20.0, "must be in (0, 20]");
    /// A bearing, degrees.
    pub const BEARING_DEG: Limit = param("escort.station_bearing_deg", -360.0, 360.0, "must be within +-360 deg");
}
