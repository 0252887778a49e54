//! The station's file format (`config/station.toml`): strict, validated,
//! with paths resolved against the file's folder.

use super::error::StationError;
use crate::config::Params;
use crate::control::LoopConfig;
use crate::controller::Method;
use crate::session::SessionParams;
use crate::wire::keys::{self, Keys};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// The station's settings, as in `config/station.toml` (strict: unknown keys
/// are errors; missing keys take the defaults shown there).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct StationConfig {
    /// The station's name: one key chunk, used in `PREFIX/station/<name>/alive`.
    pub name: String,
    /// The key prefix (one or more chunks).
    pub prefix: String,
    /// The controller each vehicle gets.
    pub method: Method,
    /// A controller parameter file (as `config/default.toml`); relative paths
    /// are resolved against the station config's directory. None: defaults.
    pub params_file: Option<PathBuf>,
    /// The parameters in force (loaded from `params_file`, not read from TOML).
    #[serde(skip)]
    pub params: Params,
    /// How long a command stays valid at the vehicle, milliseconds.
    pub valid_ms: u32,
    /// No data for this long marks a vehicle stale, milliseconds.
    pub data_timeout_ms: u64,
    /// A frame may lead the newest state by at most this, milliseconds
    /// (the newest state is then held), else it is dropped.
    pub max_state_lead_ms: u64,
    /// States kept per vehicle for interpolation.
    pub state_history: usize,
    /// A timestamp jumping further than this ahead of the previous one is
    /// refused as "far in the future", seconds.
    pub max_time_jump_s: f64,
    /// The most vehicles this station commands at once (its capacity, and
    /// its weight in the ownership rule): a full station claims no more,
    /// and the next station in a vehicle's order takes it.
    pub max_vehicles: usize,
    /// The most vehicles it keeps a row for (commanded, standing by or
    /// passive); further ids are refused. 0: four times `max_vehicles`.
    pub max_tracked: usize,
    /// A frame that waited longer than this for its turn is dropped and
    /// counted, never answered late, milliseconds.
    pub max_frame_age_ms: u64,
    /// A vehicle stale for this long is forgotten (its task, its row in the
    /// fleet view), seconds.
    pub forget_stale_s: f64,
    /// The Zenoh session.
    pub zenoh: SessionParams,
    /// Where to record every accepted message, every published command and
    /// every control step (`docs/RECORDING.md`); `None`: no recording.
    pub record_dir: Option<PathBuf>,
    /// The `[dashboard]` table of the same file (`bind`, `token`, ...):
    /// the serve command's dashboard reads it
    /// (`dashboard::DashboardConfig::from_table`); the station does not.
    /// Never serialised: the token is a secret.
    #[serde(skip_serializing)]
    pub dashboard: Option<toml::Table>,
}

impl Default for StationConfig {
    /// The per-vehicle settings' defaults are the loop's own
    /// ([`LoopConfig::default`]): one set, which the file's keys override.
    fn default() -> Self {
        let per_vehicle = LoopConfig::default();
        Self {
            name: per_vehicle.station,
            prefix: keys::DEFAULT_PREFIX.to_owned(),
            method: per_vehicle.method,
            params_file: None,
            params: Params::default(),
            valid_ms: per_vehicle.valid_ms,
            data_timeout_ms: per_vehicle.data_timeout_ms,
            max_state_lead_ms: per_vehicle.max_state_lead_ms,
            state_history: per_vehicle.state_history,
            max_time_jump_s: per_vehicle.max_time_jump_s,
            max_vehicles: 1000,
            max_tracked: 0,
            max_frame_age_ms: 100,
            forget_stale_s: per_vehicle.forget_stale_s,
            zenoh: SessionParams::default(),
            record_dir: None,
            dashboard: None,
        }
    }
}

impl StationConfig {
    /// Parse TOML text, load the parameter file it names (relative to
    /// `base_dir`) and validate.
    ///
    /// # Errors
    /// [`StationError::Config`] naming the key, or [`StationError::Params`].
    pub fn from_toml(text: &str, base_dir: &Path) -> Result<Self, StationError> {
        let mut c: StationConfig = toml::from_str(text).map_err(|e| StationError::Config(e.to_string()))?;
        if let Some(p) = &c.params_file {
            let p = if p.is_relative() { base_dir.join(p) } else { p.clone() };
            c.params = Params::from_file(&p)?;
        }
        if let Some(p) = &c.zenoh.config_file {
            if p.is_relative() {
                c.zenoh.config_file = Some(base_dir.join(p));
            }
        }
        if let Some(p) = &c.record_dir {
            if p.is_relative() {
                c.record_dir = Some(base_dir.join(p));
            }
        }
        c.validate()?;
        Ok(c)
    }

    /// Read a station config file.
    ///
    /// # Errors
    /// As [`StationConfig::from_toml`], or a read error naming the path.
    pub fn from_file(path: &Path) -> Result<Self, StationError> {
        let text = std::fs::read_to_string(path)
            .map_err(|e| StationError::Config(format!("cannot read {}: {e}", path.display())))?;
        let base = path.parent().unwrap_or(Path::new("."));
        Self::from_toml(&text, base).map_err(|e| match e {
            StationError::Config(m) => StationError::Config(format!("{}: {m}", path.display())),
            other => other,
        })
    }

    /// The most vehicles with a row: `max_tracked`, or four times
    /// `max_vehicles` when that is 0.
    pub fn tracked_limit(&self) -> usize {
        if self.max_tracked == 0 {
            self.max_vehicles.saturating_mul(4)
        } else {
            self.max_tracked
        }
    }

    /// The per-vehicle loop's settings.
    pub fn loop_config(&self) -> LoopConfig {
        LoopConfig {
            station: self.name.clone(),
            method: self.method,
            valid_ms: self.valid_ms,
            data_timeout_ms: self.data_timeout_ms,
            max_state_lead_ms: self.max_state_lead_ms,
            state_history: self.state_history,
            max_time_jump_s: self.max_time_jump_s,
            forget_stale_s: self.forget_stale_s,
            record: self.record_dir.is_some(),
            standby: crate::control::StandbyRule::CURRENT,
        }
    }

    /// Check every value.
    ///
    /// # Errors
    /// [`StationError::Config`] naming the field.
    pub fn validate(&self) -> Result<(), StationError> {
        let bad = |field: &str, why: &str| Err(StationError::Config(format!("`{field}` {why}")));
        keys::validate_id(&self.name).map_err(|e| StationError::Config(format!("`name`: {e}")))?;
        Keys::new(&self.prefix).map_err(|e| StationError::Config(format!("`prefix`: {e}")))?;
        if !(1..=60_000).contains(&self.valid_ms) {
            return bad("valid_ms", "must be in [1, 60000]");
        }
        if !(10..=60_000).contains(&self.data_timeout_ms) {
            return bad("data_timeout_ms", "must be in [10, 60000]");
        }
        if self.max_state_lead_ms > 10_000 {
            return bad("max_state_lead_ms", "must be at most 10000");
        }
        if !(2..=10_000).contains(&self.state_history) {
            return bad("state_history", "must be in [2, 10000]");
        }
        if !(self.max_time_jump_s.is_finite() && self.max_time_jump_s > 0.0) {
            return bad("max_time_jump_s", "must be a finite number > 0");
        }
        if !(1..=100_000).contains(&self.max_vehicles) {
            return bad("max_vehicles", "must be in [1, 100000]");
        }
        if self.max_tracked != 0 && !(self.max_vehicles..=400_000).contains(&self.max_tracked) {
            return bad("max_tracked", "must be 0 or in [max_vehicles, 400000]");
        }
        if !(10..=5_000).contains(&self.max_frame_age_ms) {
            return bad("max_frame_age_ms", "must be in [10, 5000]");
        }
        if !(self.forget_stale_s.is_finite() && (1.0..=86_400.0).contains(&self.forget_stale_s)) {
            return bad("forget_stale_s", "must be in [1, 86400] s");
        }
        self.params.validate()?;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The station's defaults for the per-vehicle settings are the loop's.
    #[test]
    fn the_station_defaults_are_the_loops() {
        let from_station = StationConfig::default().loop_config();
        assert_eq!(
            from_station,
            LoopConfig {
                record: false,
                ..LoopConfig::default()
            }
        );
    }

    #[test]
    fn shipped_station_config_loads_and_bad_fields_are_named() {
        let root = Path::new(env!("CARGO_MANIFEST_DIR"));
        StationConfig::from_file(&root.join("config/station.toml")).unwrap();
        let e = StationConfig::from_toml("valid_msx = 3\n", root)
            .unwrap_err()
            .to_string();
        assert!(e.contains("valid_msx"), "{e}");
        // The `[dashboard]` table is the serve command's: the station keeps
        // it unread, and the dashboard's own parser names a bad key.
        let c = StationConfig::from_toml("[dashboard]\nbindx = \"127.0.0.1:1\"\n", root).unwrap();
        let e = crate::dashboard::DashboardConfig::from_table(c.dashboard.as_ref()).unwrap_err();
        assert!(e.contains("bindx"), "{e}");
        let e = StationConfig::from_toml("valid_ms = 0\n", root)
            .unwrap_err()
            .to_string();
        assert!(e.contains("valid_ms"), "{e}");
    }
}
