//! The per-vehicle loop's settings ([`LoopConfig`]): the station file's
//! names and units, the one set of defaults, and how a recording written
//! before those units reads. Data only: the loop (`control`) uses them.

use super::ownership::StandbyRule;
use crate::controller::Method;
use serde::{Deserialize, Serialize};

/// The loop's settings: the per-vehicle part of the station's config, with
/// the station file's names and units (`config/station.toml`), and the one
/// set of defaults the station's file falls back on. A recording written
/// before the settings took the file's units (`data_timeout_s`,
/// `max_state_lead_s` in seconds) still reads, and one written before the
/// standby rule was recorded replays with the rule it ran
/// ([`StandbyRule::BEFORE`]).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(from = "RecordedLoopConfig")]
pub struct LoopConfig {
    /// The station's name (in every command it sends).
    pub station: String,
    /// The controller the vehicle gets.
    pub method: Method,
    /// How long a command stays valid at the vehicle, milliseconds.
    pub valid_ms: u32,
    /// No accepted data for this long marks the vehicle stale, milliseconds.
    pub data_timeout_ms: u64,
    /// A frame may lead the newest state by at most this, milliseconds.
    pub max_state_lead_ms: u64,
    /// States kept for interpolation.
    pub state_history: usize,
    /// A timestamp leaping further than this ahead is refused, seconds.
    pub max_time_jump_s: f64,
    /// A vehicle stale for this long is forgotten, seconds.
    pub forget_stale_s: f64,
    /// Whether the host records: without a recording the loop does not
    /// copy each accepted state and frame into a recording entry.
    #[serde(default = "recording")]
    pub record: bool,
    /// How a hot standby follows the vehicle and replaces a silent owner.
    pub standby: StandbyRule,
}

fn recording() -> bool {
    true
}

impl LoopConfig {
    /// `data_timeout_ms` in seconds (the loop's clock).
    pub fn data_timeout_s(&self) -> f64 {
        self.data_timeout_ms as f64 / 1000.0
    }

    /// `max_state_lead_ms` in seconds (the loop's clock).
    pub fn max_state_lead_s(&self) -> f64 {
        self.max_state_lead_ms as f64 / 1000.0
    }
}

/// [`LoopConfig`] as a recording holds it: today's names, or the seconds
/// of recordings written before the settings took the station file's units.
#[derive(Deserialize)]
struct RecordedLoopConfig {
    station: String,
    method: Method,
    valid_ms: u32,
    data_timeout_ms: Option<u64>,
    data_timeout_s: Option<f64>,
    max_state_lead_ms: Option<u64>,
    max_state_lead_s: Option<f64>,
    state_history: usize,
    max_time_jump_s: f64,
    forget_stale_s: f64,
    #[serde(default = "recording")]
    record: bool,
    standby: Option<StandbyRule>,
}

impl From<RecordedLoopConfig> for LoopConfig {
    fn from(r: RecordedLoopConfig) -> Self {
        let defaults = LoopConfig::default();
        let ms = |ms: Option<u64>, s: Option<f64>, default: u64| {
            ms.or_else(|| {
                s.filter(|s| s.is_finite() && *s >= 0.0)
                    .map(|s| (s * 1000.0).round() as u64)
            })
            .unwrap_or(default)
        };
        Self {
            station: r.station,
            method: r.method,
            valid_ms: r.valid_ms,
            data_timeout_ms: ms(r.data_timeout_ms, r.data_timeout_s, defaults.data_timeout_ms),
            max_state_lead_ms: ms(r.max_state_lead_ms, r.max_state_lead_s, defaults.max_state_lead_ms),
            state_history: r.state_history,
            max_time_jump_s: r.max_time_jump_s,
            forget_stale_s: r.forget_stale_s,
            record: r.record,
            // A recording that holds no rule was made before the standby
            // rested between steps.
            standby: r.standby.unwrap_or(StandbyRule::BEFORE),
        }
    }
}

impl Default for LoopConfig {
    /// The station's defaults (`config/station.toml`).
    fn default() -> Self {
        Self {
            station: "ground".to_owned(),
            method: Method::Proposed,
            valid_ms: 500,
            data_timeout_ms: 1000,
            max_state_lead_ms: 250,
            state_history: 100,
            max_time_jump_s: 5.0,
            forget_stale_s: 60.0,
            record: true,
            standby: StandbyRule::CURRENT,
        }
    }
}
