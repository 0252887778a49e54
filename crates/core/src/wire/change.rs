//! A change of one vehicle's configuration: the one typed value that an
//! operator's action (the dashboard), a `PREFIX/uav/<id>/config` get's
//! payload and a station's forward of an operator's change all are. The
//! dashboard builds it, the station's vehicle task hands it to the loop
//! (`control::VehicleLoop::configure`), the loop records it (a `change`
//! entry) and forwards it to the other stations as this same JSON.
//!
//! Its JSON is the parameter tables of `config/default.toml`, any subset of
//! each, with `paused` beside them, e.g.
//! `{"perception": {"desired_radius_m": 60.0}, "paused": false}`. Decoding
//! is strict: an unknown table or field, or a value of the wrong type, is
//! refused naming its path (`perception.radius`). Whether the values are
//! acceptable is the parameters' own validation ([`Change::applied_to`]),
//! which names the field and its range. It owns no I/O and decides
//! nothing about when a change is applied.

use super::messages::{MAX_PAYLOAD_BYTES, WireError, printable};
use crate::config::{self, ConfigError, Formulation, Params, SwitchReading};
use serde::{Deserialize, Serialize};

/// A table's patch: each field of `config::$table` as an `Option`, and how
/// it applies. A test checks that every field of every table has its
/// patch (`every_parameter_has_its_patch`).
macro_rules! table_patch {
    ($name:ident for $table:ident { $($field:ident: $ty:ty),* $(,)? }) => {
        #[doc = concat!("Changes to the fields of [`config::", stringify!($table), "`] (absent: unchanged).")]
        #[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize, schemars::JsonSchema)]
        #[serde(deny_unknown_fields)]
        pub struct $name {
            $(
                #[doc = concat!("A new `", stringify!($field), "`, in the unit of `config/default.toml`.")]
                #[serde(default, skip_serializing_if = "Option::is_none")]
                pub $field: Option<$ty>,
            )*
        }

        impl $name {
            fn apply_to(&self, p: &mut config::$table) {
                $(
                    if let Some(v) = &self.$field {
                        p.$field = v.clone();
                    }
                )*
            }
        }
    };
}

table_patch!(CameraPatch for CameraParams { focal_px: f64, width_px: u32, height_px: u32 });
table_patch!(UavPatch for UavParams { airspeed_mps: f64, altitude_m: f64, yaw_rate_max: f64, yaw_rate_step_max: f64 });
table_patch!(PerceptionPatch for PerceptionParams {
    range_limit_m: f64, range_margin_m: f64, desired_radius_m: f64, coast_s: f64,
});
table_patch!(MpcPatch for MpcParams {
    horizon: usize, dt_s: f64, q_s: [f64; 2], q_s_g: [f64; 2], q_u: f64, beta_1: f64, beta_2: f64,
    beta_g: f64, a_2: f64, delta: f64, n_max: u32, switching: SwitchReading, hinge_smoothing: f64,
});
table_patch!(SolverPatch for SolverParams {
    formulation: Formulation, tolerance: f64, max_iterations: usize, deadline_us: u64, lbfgs_memory: usize,
});
table_patch!(GimbalPatch for GimbalParams { gain: f64, pan_rate_max: f64, tilt_rate_max: f64, tilt_min: f64, tilt_max: f64 });
table_patch!(LsmPatch for LsmParams { lambda: f64 });
table_patch!(PbvsPatch for PbvsParams { field_gain: f64, heading_gain: f64, target_accel_std: f64, geolocation_std_m: f64 });
table_patch!(EstimatorPatch for EstimatorParams {
    accel_std: f64, pixel_std_px: f64, angle_std_rad: f64, yaw_std_rad: f64, altitude_std_m: f64,
    min_fix_std_m: f64, initial_speed_std_mps: f64, max_gap_s: f64, trust_std_mps: f64,
});
table_patch!(EscortPatch for EscortParams {
    enabled: bool, enter_orbit_share: f64, exit_orbit_share: f64, enter_std_mps: f64, standoff_share: f64,
    station_bearing_deg: f64, speed_gain: f64, correction_share: f64, weave_share: f64, heading_gain: f64,
    standoff_m: Option<f64>, correction_max_mps: Option<f64>, weave_half_width_m: Option<f64>,
});
table_patch!(OrbitPatch for OrbitParams { adaptive: bool, speed_margin_mps: f64, time_s: f64 });
table_patch!(WindPatch for WindParams {
    time_s: f64, gps_time_s: f64, max_gap_s: f64, autopilot_std_mps: f64, ground_sample_std_mps: f64,
    gps_span_s: f64, gps_position_std_m: f64,
});
table_patch!(GuardPatch for GuardParams { enabled: bool, range_share: f64, release_share: f64, heading_gain: f64 });

/// The change itself: `paused` and a patch per parameter table, each
/// applied to the table of [`Params`] of the same name.
macro_rules! change {
    ($($table:ident: $patch:ident),* $(,)?) => {
        /// A change of one vehicle's configuration (see the module docs).
        /// Every part is optional; the empty change is a read.
        #[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize, schemars::JsonSchema)]
        #[serde(deny_unknown_fields)]
        #[schemars(title = "keepsight.Change")]
        pub struct Change {
            /// `true` pauses control (the vehicle loiters, the gimbal is
            /// held), `false` resumes it; absent: unchanged.
            #[serde(default, skip_serializing_if = "Option::is_none")]
            pub paused: Option<bool>,
            $(
                #[doc = concat!("Changes to the `[", stringify!($table), "]` table.")]
                #[serde(default, skip_serializing_if = "Option::is_none")]
                pub $table: Option<$patch>,
            )*
        }

        impl Change {
            /// Whether it changes any parameter (not only `paused`).
            pub fn changes_params(&self) -> bool {
                false $(|| self.$table.is_some())*
            }

            fn patch(&self, p: &mut Params) {
                $(
                    if let Some(t) = &self.$table {
                        t.apply_to(&mut p.$table);
                    }
                )*
            }
        }
    };
}

change!(
    camera: CameraPatch,
    uav: UavPatch,
    perception: PerceptionPatch,
    mpc: MpcPatch,
    solver: SolverPatch,
    gimbal: GimbalPatch,
    lsm: LsmPatch,
    pbvs: PbvsPatch,
    estimator: EstimatorPatch,
    escort: EscortPatch,
    orbit: OrbitPatch,
    wind: WindPatch,
    guard: GuardPatch,
);

impl Change {
    /// Pause (`true`) or resume (`false`).
    pub fn pause(paused: bool) -> Self {
        Change {
            paused: Some(paused),
            ..Change::default()
        }
    }

    /// New `R_d` and/or `R_M`, metres.
    pub fn ranges(desired_radius_m: Option<f64>, range_limit_m: Option<f64>) -> Self {
        Change {
            perception: Some(PerceptionPatch {
                desired_radius_m,
                range_limit_m,
                ..PerceptionPatch::default()
            }),
            ..Change::default()
        }
    }

    /// Whether it changes nothing (a read).
    pub fn is_empty(&self) -> bool {
        self.paused.is_none() && !self.changes_params()
    }

    /// `params` with this change's parameters, validated as a whole.
    ///
    /// # Errors
    /// [`ConfigError::Invalid`] naming the field (its TOML path) and its range.
    pub fn applied_to(&self, params: &Params) -> Result<Params, ConfigError> {
        let mut p = params.clone();
        self.patch(&mut p);
        p.validate()?;
        Ok(p)
    }
}

/// Decode a change (a `config` get's payload, a dashboard's body): one
/// JSON object of at most [`MAX_PAYLOAD_BYTES`]; an empty payload is the
/// empty change (a read).
///
/// # Errors
/// [`WireError::TooLarge`], or [`WireError::Malformed`] whose reason starts
/// with the path of the field at fault (`perception.radius: unknown field ...`).
pub fn decode_change(bytes: &[u8]) -> Result<Change, WireError> {
    if bytes.len() > MAX_PAYLOAD_BYTES {
        return Err(WireError::TooLarge {
            len: bytes.len(),
            max: MAX_PAYLOAD_BYTES,
        });
    }
    let malformed = |reason: String| WireError::Malformed {
        message_kind: "config",
        reason: printable(&reason),
    };
    match bytes.iter().find(|b| !b.is_ascii_whitespace()) {
        None => return Ok(Change::default()),
        Some(b'{') => {}
        Some(_) => return Err(malformed("expected one JSON object of parameter tables".to_owned())),
    }
    let mut de = serde_json::Deserializer::from_slice(bytes);
    let change: Change = serde_path_to_error::deserialize(&mut de).map_err(|e| {
        let path = e.path().to_string();
        if path == "." {
            malformed(e.into_inner().to_string())
        } else {
            malformed(format!("{path}: {}", e.into_inner()))
        }
    })?;
    de.end().map_err(|e| malformed(e.to_string()))?;
    Ok(change)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every field of every table of the defaults, given as a change,
    /// decodes (each has its patch field) and, applied to parameters that
    /// differ in every field, gives the defaults back (each is applied).
    #[test]
    fn every_parameter_has_its_patch() {
        let defaults = Params::default();
        let text = serde_json::to_vec(&defaults).unwrap();
        let change = decode_change(&text).unwrap();
        let mut other = serde_json::to_value(&defaults).unwrap();
        let mut n = 0;
        for (_, table) in other.as_object_mut().unwrap() {
            for (_, v) in table.as_object_mut().unwrap() {
                n += 1;
                *v = match v.take() {
                    serde_json::Value::Bool(b) => (!b).into(),
                    serde_json::Value::Number(x) if x.is_u64() => (x.as_u64().unwrap() + 1).into(),
                    serde_json::Value::Number(x) => (x.as_f64().unwrap() * 1.5 + 1.0).into(),
                    serde_json::Value::Array(a) => a.iter().map(|x| x.as_f64().unwrap() + 1.0).collect(),
                    serde_json::Value::String(s) => match s.as_str() {
                        "default" => "literal".into(),
                        "sqp" => "rates".into(),
                        _ => "sqp".into(),
                    },
                    x => x,
                };
            }
        }
        let mut changed: Params = serde_json::from_value(other).unwrap();
        assert!(n >= 60, "only {n} parameters seen");
        assert_ne!(changed, defaults);
        change.patch(&mut changed);
        assert_eq!(changed, defaults);
        assert_eq!(decode_change(&encode(&change)).unwrap(), change, "round trip");
    }

    fn encode(c: &Change) -> Vec<u8> {
        serde_json::to_vec(c).unwrap()
    }

    #[test]
    fn a_bad_change_is_refused_naming_its_path() {
        let cases = [
            (
                &br#"{"perception":{"radius":60.0}}"#[..],
                "perception.radius: unknown field `radius`",
            ),
            (br#"{"perceptio":{}}"#, "unknown field `perceptio`"),
            (br#"{"mpc":{"n_max":-1}}"#, "mpc.n_max: invalid value"),
            (br#"{"paused":"yes"}"#, "paused: invalid type"),
            (br#"{"uav":{"yaw_rate_max":1e999}}"#, "uav.yaw_rate_max"),
            (b"[1]", "expected one JSON object"),
            (br#"{"paused":true} {}"#, "trailing characters"),
        ];
        for (bytes, want) in cases {
            let err = decode_change(bytes).unwrap_err().to_string();
            assert!(err.contains(want), "{}: {err}", String::from_utf8_lossy(bytes));
        }
        let big = vec![b' '; MAX_PAYLOAD_BYTES + 1];
        assert!(matches!(decode_change(&big), Err(WireError::TooLarge { .. })));
    }

    #[test]
    fn a_change_applies_validated_and_an_empty_one_is_a_read() {
        assert!(decode_change(b"").unwrap().is_empty());
        assert!(decode_change(b" {} ").unwrap().is_empty());
        let p = Params::default();
        let c = decode_change(br#"{"perception":{"desired_radius_m":60.0},"paused":true}"#).unwrap();
        assert_eq!((c.paused, c.changes_params()), (Some(true), true));
        assert_eq!(c.applied_to(&p).unwrap().perception.desired_radius_m, 60.0);
        let err = Change::ranges(Some(5.0), None).applied_to(&p).unwrap_err().to_string();
        assert!(err.contains("perception.desired_radius_m"), "{err}");
        assert_eq!(Change::pause(false).applied_to(&p).unwrap(), p);
    }
}
