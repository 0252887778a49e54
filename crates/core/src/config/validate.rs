//! The validation of [`Params`]: every value against its physical bound
//! (`crate::limits::params`) and the relations between them, the error
//! naming the first bad parameter by its TOML path.

use super::{ConfigError, Params, invalid};
use crate::limits::{Limit, params as L};

/// `x` within `limit`, or the error naming `field` (the TOML path) with
/// the limit's rule and the value given.
pub(super) fn within(field: &str, limit: &Limit, x: f64) -> Result<(), ConfigError> {
    if limit.admits(x) {
        Ok(())
    } else {
        Err(invalid(field, format!("{}, got {x}", limit.reason)))
    }
}

/// The dotted path of the first non-finite number in `v` (serde_json writes
/// NaN and the infinities as `null`; no parameter is optional).
pub(super) fn first_non_finite(v: &serde_json::Value, path: &mut String) -> Option<String> {
    use serde_json::Value;
    match v {
        Value::Null => Some(path.clone()),
        Value::Number(n) => (!n.as_f64().is_some_and(f64::is_finite)).then(|| path.clone()),
        Value::Array(items) => items.iter().enumerate().find_map(|(i, item)| {
            let len = path.len();
            path.push_str(&format!("[{i}]"));
            let found = first_non_finite(item, path);
            path.truncate(len);
            found
        }),
        Value::Object(fields) => fields.iter().find_map(|(k, item)| {
            let len = path.len();
            if !path.is_empty() {
                path.push('.');
            }
            path.push_str(k);
            let found = first_non_finite(item, path);
            path.truncate(len);
            found
        }),
        _ => None,
    }
}

/// [`within`] for an integer field.
fn within_count(field: &str, limit: &Limit, n: u64) -> Result<(), ConfigError> {
    within(field, limit, n as f64)
}

impl Params {
    /// Check every value against its physical bound
    /// ([`crate::limits::params`]) and the relations between them; the
    /// error names the first bad parameter.
    ///
    /// # Errors
    /// [`ConfigError::Invalid`] naming the parameter and its admissible range.
    pub fn validate(&self) -> Result<(), ConfigError> {
        self.validate_flight()?;
        self.validate_mpc()?;
        self.validate_gimbal()?;
        self.validate_baselines()?;
        self.validate_escort()?;
        self.validate_wind_and_guard()?;
        self.validate_all_finite()
    }

    /// The net under the bounds above: no number anywhere in the parameters
    /// is NaN or infinite, so a field whose bound is forgotten still cannot
    /// carry a NaN into a command. The error names the field's path.
    pub(super) fn validate_all_finite(&self) -> Result<(), ConfigError> {
        let value =
            serde_json::to_value(self).map_err(|e| invalid("parameters", format!("cannot be serialised: {e}")))?;
        match first_non_finite(&value, &mut String::new()) {
            Some(path) => Err(invalid(&path, "must be a finite number".to_owned())),
            None => Ok(()),
        }
    }

    /// The camera, the airframe and the perception range (Eqs. 12-13,
    /// 17-18, 27).
    fn validate_flight(&self) -> Result<(), ConfigError> {
        let c = &self.camera;
        within("camera.focal_px", &L::FOCAL_PX, c.focal_px)?;
        within_count("camera.width_px", &L::IMAGE_PX, c.width_px.into())?;
        within_count("camera.height_px", &L::IMAGE_PX, c.height_px.into())?;
        let u = &self.uav;
        within("uav.airspeed_mps", &L::AIRSPEED_MPS, u.airspeed_mps)?;
        within("uav.altitude_m", &L::ALTITUDE_M, u.altitude_m)?;
        within("uav.yaw_rate_max", &L::YAW_RATE_MAX, u.yaw_rate_max)?;
        within("uav.yaw_rate_step_max", &L::YAW_RATE_STEP_MAX, u.yaw_rate_step_max)?;
        let p = &self.perception;
        within("perception.range_limit_m", &L::RANGE_LIMIT_M, p.range_limit_m)?;
        within("perception.range_margin_m", &L::RANGE_MARGIN_M, p.range_margin_m)?;
        if p.range_margin_m >= p.range_limit_m {
            return Err(invalid(
                "perception.range_margin_m",
                format!("must be below perception.range_limit_m ({})", p.range_limit_m),
            ));
        }
        within("perception.desired_radius_m", &L::DESIRED_RADIUS_M, p.desired_radius_m)?;
        within("perception.coast_s", &L::COAST_S, p.coast_s)?;
        let alpha = self.alpha();
        let (lo, hi) = crate::geometry::alpha_bounds(u.altitude_m, p.range_limit_m, u.airspeed_mps, u.yaw_rate_max);
        if alpha < lo - 1e-12 || alpha > hi + 1e-12 {
            let r_min = u.airspeed_mps / u.yaw_rate_max;
            return Err(invalid(
                "perception.desired_radius_m",
                format!(
                    "alpha = atan(H / R_d) = {alpha:.4} rad lies outside [{lo:.4}, {hi:.4}] (Eqs. 17-18): \
                     R_d must be in [{r_min:.1}, {:.1}] m (V_t / u_max .. R_M)",
                    p.range_limit_m
                ),
            ));
        }
        Ok(())
    }

    /// The MPC's horizon, weights and switching, and the solver's budget.
    fn validate_mpc(&self) -> Result<(), ConfigError> {
        let m = &self.mpc;
        within_count("mpc.horizon", &L::HORIZON, m.horizon as u64)?;
        within("mpc.dt_s", &L::DT_S, m.dt_s)?;
        for (i, q) in m.q_s.iter().enumerate() {
            within(&format!("mpc.q_s[{i}]"), &L::WEIGHT, *q)?;
        }
        for (i, q) in m.q_s_g.iter().enumerate() {
            within(&format!("mpc.q_s_g[{i}]"), &L::WEIGHT, *q)?;
        }
        within("mpc.q_u", &L::WEIGHT, m.q_u)?;
        within("mpc.beta_1", &L::PENALTY, m.beta_1)?;
        within("mpc.beta_2", &L::PENALTY, m.beta_2)?;
        within("mpc.beta_g", &L::PENALTY, m.beta_g)?;
        within("mpc.a_2", &L::PENALTY, m.a_2)?;
        if !(m.delta > 0.0 && m.delta < 1.0) {
            return Err(invalid("mpc.delta", format!("must be in (0, 1), got {}", m.delta)));
        }
        within_count("mpc.n_max", &L::N_MAX, m.n_max.into())?;
        within("mpc.hinge_smoothing", &L::HINGE_SMOOTHING, m.hinge_smoothing)?;
        let s = &self.solver;
        within("solver.tolerance", &L::TOLERANCE, s.tolerance)?;
        within_count("solver.max_iterations", &L::MAX_ITERATIONS, s.max_iterations as u64)?;
        within_count("solver.deadline_us", &L::DEADLINE_US, s.deadline_us)?;
        within_count("solver.lbfgs_memory", &L::LBFGS_MEMORY, s.lbfgs_memory as u64)
    }

    /// The pan-tilt law and the gimbal's range (Eqs. 2, 9).
    fn validate_gimbal(&self) -> Result<(), ConfigError> {
        let g = &self.gimbal;
        within("gimbal.gain", &L::GAIN, g.gain)?;
        within("gimbal.pan_rate_max", &L::GIMBAL_RATE_MAX, g.pan_rate_max)?;
        within("gimbal.tilt_rate_max", &L::GIMBAL_RATE_MAX, g.tilt_rate_max)?;
        if !(g.tilt_min.is_finite() && g.tilt_min > -std::f64::consts::FRAC_PI_2) {
            return Err(invalid("gimbal.tilt_min", "must be finite and > -pi/2 (Eq. 2)"));
        }
        if !(g.tilt_max.is_finite() && g.tilt_max > g.tilt_min && g.tilt_max < std::f64::consts::FRAC_PI_2) {
            return Err(invalid("gimbal.tilt_max", "must be in (gimbal.tilt_min, pi/2)"));
        }
        let alpha = self.alpha();
        if -alpha < g.tilt_min || -alpha > g.tilt_max {
            return Err(invalid(
                "perception.desired_radius_m",
                format!(
                    "the ideal tilt -alpha = {:.4} rad is outside the gimbal's tilt range",
                    -alpha
                ),
            ));
        }
        Ok(())
    }

    /// The baselines (LSM, PBVS) and the target-velocity estimator.
    fn validate_baselines(&self) -> Result<(), ConfigError> {
        within("lsm.lambda", &L::GAIN, self.lsm.lambda)?;
        let b = &self.pbvs;
        within("pbvs.field_gain", &L::GAIN, b.field_gain)?;
        within("pbvs.heading_gain", &L::GAIN, b.heading_gain)?;
        within("pbvs.target_accel_std", &L::ACCEL_MPS2, b.target_accel_std)?;
        within("pbvs.geolocation_std_m", &L::POSITIVE_DISTANCE_M, b.geolocation_std_m)?;
        let e = &self.estimator;
        within("estimator.accel_std", &L::ACCEL_MPS2, e.accel_std)?;
        within("estimator.pixel_std_px", &L::PIXEL_STD_PX, e.pixel_std_px)?;
        within("estimator.angle_std_rad", &L::ANGLE_STD_RAD, e.angle_std_rad)?;
        within("estimator.yaw_std_rad", &L::ANGLE_STD_RAD, e.yaw_std_rad)?;
        within("estimator.altitude_std_m", &L::DISTANCE_M, e.altitude_std_m)?;
        within("estimator.min_fix_std_m", &L::POSITIVE_DISTANCE_M, e.min_fix_std_m)?;
        within(
            "estimator.initial_speed_std_mps",
            &L::SPEED_MPS,
            e.initial_speed_std_mps,
        )?;
        within("estimator.max_gap_s", &L::TIME_S, e.max_gap_s)?;
        within("estimator.trust_std_mps", &L::SPEED_MPS, e.trust_std_mps)
    }

    /// The escort law of `proposed+est`.
    fn validate_escort(&self) -> Result<(), ConfigError> {
        let o = &self.orbit;
        within("orbit.speed_margin_mps", &L::SPEED_MPS, o.speed_margin_mps)?;
        within("orbit.time_s", &L::TIME_S, o.time_s)?;
        let s = &self.escort;
        within("escort.enter_orbit_share", &L::SHARE, s.enter_orbit_share)?;
        within("escort.exit_orbit_share", &L::SHARE, s.exit_orbit_share)?;
        if s.exit_orbit_share >= s.enter_orbit_share || s.enter_orbit_share > 10.0 {
            return Err(invalid(
                "escort.exit_orbit_share",
                format!(
                    "must be below escort.enter_orbit_share ({}), which must be at most 10",
                    s.enter_orbit_share
                ),
            ));
        }
        within("escort.enter_std_mps", &L::SPEED_MPS, s.enter_std_mps)?;
        within("escort.standoff_share", &L::SHARE, s.standoff_share)?;
        within("escort.correction_share", &L::SHARE, s.correction_share)?;
        within("escort.weave_share", &L::SHARE, s.weave_share)?;
        let overrides = [
            ("escort.standoff_m", &L::POSITIVE_DISTANCE_M, s.standoff_m),
            ("escort.correction_max_mps", &L::SPEED_MPS, s.correction_max_mps),
            ("escort.weave_half_width_m", &L::DISTANCE_M, s.weave_half_width_m),
        ];
        for (field, limit, value) in overrides {
            value.map_or(Ok(()), |x| within(field, limit, x))?;
        }
        let range_limit = self.perception.range_limit_m;
        let g = self.escort_geometry();
        if g.standoff_m >= range_limit {
            let field = if s.standoff_m.is_some() {
                "escort.standoff_m"
            } else {
                "escort.standoff_share"
            };
            return Err(invalid(
                field,
                format!(
                    "puts the station {} m from the target, not below perception.range_limit_m ({range_limit})",
                    g.standoff_m
                ),
            ));
        }
        within("escort.station_bearing_deg", &L::BEARING_DEG, s.station_bearing_deg)?;
        within("escort.speed_gain", &L::GAIN, s.speed_gain)?;
        within("escort.heading_gain", &L::GAIN, s.heading_gain)
    }

    /// The station's wind estimate and the no-runaway guard.
    fn validate_wind_and_guard(&self) -> Result<(), ConfigError> {
        let w = &self.wind;
        within("wind.time_s", &L::TIME_S, w.time_s)?;
        within("wind.gps_time_s", &L::TIME_S, w.gps_time_s)?;
        within("wind.max_gap_s", &L::TIME_S, w.max_gap_s)?;
        within("wind.autopilot_std_mps", &L::SPEED_MPS, w.autopilot_std_mps)?;
        within("wind.ground_sample_std_mps", &L::SPEED_MPS, w.ground_sample_std_mps)?;
        within("wind.gps_span_s", &L::TIME_S, w.gps_span_s)?;
        within("wind.gps_position_std_m", &L::POSITIVE_DISTANCE_M, w.gps_position_std_m)?;
        let g = &self.guard;
        within("guard.release_share", &L::SHARE, g.release_share)?;
        within("guard.range_share", &L::SHARE, g.range_share)?;
        if g.release_share < 1.0 || g.range_share <= g.release_share || g.range_share > 20.0 {
            return Err(invalid(
                "guard.range_share",
                format!(
                    "must be above guard.release_share ({}), which must be at least 1, and at most 20",
                    g.release_share
                ),
            ));
        }
        within("guard.heading_gain", &L::GAIN, g.heading_gain)
    }
}
