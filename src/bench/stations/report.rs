//! What `bench fleet --stations` reports: the per-station figures, the
//! takeover trials and the two-station comparison, and the readers of the
//! vehicles' timelines they are computed from.

use super::*;

/// Two applied commands from different stations closer than this, seconds,
/// count as "two stations in the same second".
pub const SAME_SECOND_S: f64 = 1.0;

/// One station process's figures over the measured window.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct StationFigures {
    /// Its name.
    pub name: String,
    /// CPU seconds (`utime + stime`) over the window.
    pub cpu_s: f64,
    /// Frames it accepted over the window (its vehicles' `frames`).
    pub frames_received: u64,
    /// Commands it published over the window (its vehicles' `commands`).
    pub frames_answered: u64,
    /// `cpu_s / frames_answered`, microseconds (`None` without answers).
    pub cpu_us_per_answered: Option<f64>,
    /// `cpu_s / frames_received`, microseconds.
    pub cpu_us_per_received: Option<f64>,
    /// Vehicles it knows (rows of its fleet reply) at the window's end.
    pub vehicles_known: usize,
    /// Vehicles whose `owner` it says it is, at the window's end.
    pub owned: usize,
    /// Every numeric field of its fleet reply's `summary` at the window's
    /// end (nested keys joined with `.`), whatever the station reports.
    pub summary: BTreeMap<String, f64>,
    /// The process had exited by the window's end (a crash: its figures
    /// are then partial).
    pub exited: bool,
}

/// One takeover trial.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Trial {
    /// The station killed.
    pub killed: String,
    /// Seconds since the measured window's end, of the kill.
    pub kill_at_s: f64,
    /// Vehicles whose last applied command, at the kill, was the killed
    /// station's.
    pub affected: usize,
    /// Of those, vehicles that applied another station's command before
    /// the restart.
    pub taken_over: usize,
    /// Takeover times of this trial (kill to first applied command from
    /// another station), ms.
    pub takeover_ms: Percentiles,
    /// Failsafe entries from the kill to the restart plus `--settle`.
    pub failsafe_entries: usize,
    /// Of those, entries before the restart (the takeover's).
    pub failsafe_entries_before_restart: usize,
    /// Vehicles whose commanding station differs between the kill and the
    /// restart.
    pub moved_at_kill: usize,
    /// Of those, vehicles not commanded by the killed station at the kill
    /// (they should not have moved).
    pub moved_at_kill_unexpected: usize,
    /// Vehicles whose commanding station differs between the restart and
    /// `--settle` seconds later.
    pub moved_at_restart: usize,
    /// Of those, vehicles that did not move to the restarted station.
    pub moved_at_restart_unexpected: usize,
    /// Seconds from the restart's spawn to its liveliness token seen.
    pub restart_token_s: f64,
}

/// Consecutive applied commands of two stations at one vehicle, closer
/// than [`SAME_SECOND_S`].
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize)]
pub struct TwoStations {
    /// Changes of the applied command's station, all vehicles.
    pub switches: u64,
    /// Of those, the previous station's last command applied less than
    /// 1 s before the new station's first.
    pub within_1s: u64,
    /// Of those, switches within `--settle` seconds after a kill or a
    /// restart (a takeover, or the hand-back to a restarted owner).
    pub within_1s_at_changes: u64,
    /// The others: takeovers no kill or restart explains (a slow owner
    /// replaced, a saturated station shedding).
    pub within_1s_outside_changes: u64,
    /// Switches back to the station left, less than 1 s after leaving it
    /// (two stations commanding by turns, split-brain): the goal is 0.
    pub flaps: u64,
}

/// The result of `bench fleet --stations K`.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct StationsReport {
    /// Station processes.
    pub stations: usize,
    /// Vehicles.
    pub vehicles: usize,
    /// `max_vehicles` of every station.
    pub max_vehicles: usize,
    /// Controller method.
    pub method: String,
    /// Build profile: `dev` or `release`.
    pub profile: &'static str,
    /// Seconds before the measured window.
    pub warmup_s: f64,
    /// The measured window, seconds.
    pub duration_s: f64,
    /// Frames the vehicles sent in the window.
    pub frames: u64,
    /// Of those, frames whose command was applied.
    pub answered: u64,
    /// `answered / frames`.
    pub answered_frac: f64,
    /// Frame to first echoing command (any station), window, ms.
    pub latency_ms: Percentiles,
    /// Age at the vehicle of each applied command, window, ms.
    pub age_ms: Percentiles,
    /// Failsafe entries in the window.
    pub failsafe_entries: usize,
    /// Failsafe entries over the whole run (warm-up and trials included).
    pub failsafe_entries_total: usize,
    /// Commands the vehicles' gates refused, by kind, whole run.
    pub refused: BTreeMap<String, u64>,
    /// Commands the vehicles could not decode, whole run.
    pub rejected_cmds: u64,
    /// Each station's figures over the window.
    pub per_station: Vec<StationFigures>,
    /// CPU of the vehicles process per frame sent, window, microseconds.
    pub vehicles_cpu_us_per_frame: Option<f64>,
    /// Whether every station names the same owner for every vehicle it
    /// knows, at the window's end.
    pub owners_agree: bool,
    /// Vehicles no station named an owner of, at the window's end.
    pub vehicles_without_owner: usize,
    /// Vehicles that applied no command in the window.
    pub vehicles_never_answered: usize,
    /// Two stations' commands within one second at a vehicle.
    pub two_stations: TwoStations,
    /// The takeover trials.
    pub trials: Vec<Trial>,
    /// Takeover times over every trial and affected vehicle, ms.
    pub takeover_ms: Percentiles,
    /// Affected vehicles never taken over before the restart, all trials.
    pub not_taken_over: usize,
    /// Failsafe entries during the trials (kill to restart + settle).
    pub failsafe_entries_in_trials: usize,
    /// Latency of frames sent during the trials, ms.
    pub trials_latency_ms: Percentiles,
    /// Age of commands applied during the trials, ms.
    pub trials_age_ms: Percentiles,
}

/// The station whose command vehicle `v` applied last at `at` (Unix s).
pub fn station_at(v: &BenchVehicle, at: f64) -> Option<&str> {
    v.runs.iter().rev().find(|r| r.first <= at).map(|r| r.station.as_str())
}

/// The takeover time of `v` after station `killed` died at `at`: the first
/// applied command of another station after `at`, before `until`, ms.
pub fn takeover_ms(v: &BenchVehicle, killed: &str, at: f64, until: f64) -> Option<f64> {
    v.runs
        .iter()
        .find(|r| r.station != killed && r.first > at && r.first < until)
        .map(|r| (r.first - at) * 1e3)
}

/// Count station switches at every vehicle (see [`TwoStations`]);
/// `changes` are the Unix times of kills and restarts.
pub fn two_stations(vehicles: &[BenchVehicle], changes: &[f64], settle_s: f64) -> TwoStations {
    let mut t = TwoStations::default();
    for v in vehicles {
        for w in v.runs.windows(2) {
            if w[0].station == w[1].station {
                continue;
            }
            t.switches += 1;
            if w[1].first - w[0].last < SAME_SECOND_S {
                t.within_1s += 1;
                if changes.iter().any(|c| w[1].first >= *c && w[1].first <= c + settle_s) {
                    t.within_1s_at_changes += 1;
                } else {
                    t.within_1s_outside_changes += 1;
                }
            }
        }
        for w in v.runs.windows(3) {
            if w[0].station == w[2].station && w[1].station != w[0].station && w[2].first - w[0].last < SAME_SECOND_S {
                t.flaps += 1;
            }
        }
    }
    t
}
