//! Who may command a vehicle, decided at the vehicle: the one rule that the
//! simulated vehicle (`vehicle::simulated`) and the onboard bridge (`onboard`)
//! apply to every `cmd` before it moves anything (`docs/PROTOCOL.md`, "Who
//! may command a vehicle").
//!
//! A command is applied only when
//! 1. it answers a frame this vehicle sent (its `seq` and `t` echo one of
//!    the last [`GateConfig::frames`] frames), within
//!    [`GateConfig::window_s`] of sending it;
//! 2. it answers a newer frame than the last command applied;
//! 3. while the current command is valid, it comes from the station being
//!    followed, or from another station with a higher `term` (a takeover).
//!    Once the current command has lapsed, any station may take over.
//!
//! Its `valid_ms` is capped at [`GateConfig::max_valid_ms`], and a command
//! whose rates exceed the limits this vehicle announces in its `state`
//! ([`GateConfig::limits`]) is refused whole. Every refusal is
//! counted by kind and reported back in `state`. Pure: the caller passes the
//! vehicle's clock.

use crate::wire::Cmd;
use std::collections::VecDeque;

/// Why a command was refused.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Refusal {
    /// It echoes no frame this vehicle sent recently.
    NotAnAnswer,
    /// It answers a frame sent longer ago than the window.
    TooOld,
    /// It answers a frame no newer than the last command applied.
    Repeated,
    /// Another station's command of a lower term, while the followed
    /// station's command is valid.
    Superseded,
    /// Another station's command of the same term, while the followed
    /// station's command is valid.
    Conflict,
    /// A rate beyond the limits this vehicle announced (or not finite).
    BeyondLimits,
}

impl Refusal {
    /// Every refusal kind, in a fixed order.
    pub const ALL: [Refusal; 6] = [
        Refusal::NotAnAnswer,
        Refusal::TooOld,
        Refusal::Repeated,
        Refusal::Superseded,
        Refusal::Conflict,
        Refusal::BeyondLimits,
    ];

    /// The kind's name on the wire (`state.cmd_refusal`).
    pub fn as_str(self) -> &'static str {
        match self {
            Refusal::NotAnAnswer => "not_an_answer",
            Refusal::TooOld => "too_old",
            Refusal::Repeated => "repeated",
            Refusal::Superseded => "superseded",
            Refusal::Conflict => "conflict",
            Refusal::BeyondLimits => "beyond_limits",
        }
    }
}

impl std::fmt::Display for Refusal {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

/// The gate's settings.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GateConfig {
    /// The longest validity a command may claim, milliseconds.
    pub max_valid_ms: u32,
    /// A command must answer a frame sent at most this long ago, seconds.
    pub window_s: f64,
    /// Frames remembered.
    pub frames: usize,
    /// The largest rates this vehicle applies (the ones it announces in
    /// its `state`): a command beyond any of them is refused.
    pub limits: RateLimits,
}

impl Default for GateConfig {
    fn default() -> Self {
        Self {
            max_valid_ms: 1000,
            window_s: 1.0,
            frames: 256,
            limits: RateLimits::default(),
        }
    }
}

/// The largest yaw, pan and tilt rates a vehicle applies, rad/s.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RateLimits {
    /// Yaw rate, rad/s.
    pub yaw_rate: f64,
    /// Pan rate, rad/s.
    pub pan_rate: f64,
    /// Tilt rate, rad/s.
    pub tilt_rate: f64,
}

impl Default for RateLimits {
    /// The wire's bound on every rate (`wire::MAX_CMD_RATE`).
    fn default() -> Self {
        let m = crate::wire::MAX_CMD_RATE;
        Self {
            yaw_rate: m,
            pan_rate: m,
            tilt_rate: m,
        }
    }
}

impl RateLimits {
    /// The rates of the airframe and the gimbal in `params`
    /// (`uav.yaw_rate_max`, `gimbal.pan_rate_max`, `gimbal.tilt_rate_max`):
    /// what a vehicle flying them announces and admits.
    pub fn of(params: &crate::config::Params) -> Self {
        Self {
            yaw_rate: params.uav.yaw_rate_max,
            pan_rate: params.gimbal.pan_rate_max,
            tilt_rate: params.gimbal.tilt_rate_max,
        }
    }

    /// Whether every rate of `cmd` is finite and within these limits.
    pub fn admit(&self, cmd: &Cmd) -> bool {
        let ok = |x: f64, m: f64| x.is_finite() && x.abs() <= m;
        ok(cmd.yaw_rate, self.yaw_rate) && ok(cmd.pan_rate, self.pan_rate) && ok(cmd.tilt_rate, self.tilt_rate)
    }
}

/// A command the gate let through.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Accepted {
    /// When the frame it answers was sent, on the caller's clock, seconds.
    pub sent_at: f64,
    /// Its validity after the cap, milliseconds.
    pub valid_ms: u32,
    /// The command lapses at this time on the caller's clock, seconds.
    pub valid_until: f64,
    /// It came from another station than the one followed until now.
    pub new_station: bool,
}

#[derive(Debug, Clone, Copy)]
struct Sent {
    seq: u64,
    t: f64,
    at: f64,
}

/// The per-vehicle command gate (see the module docs).
#[derive(Debug, Clone)]
pub struct CommandGate {
    config: GateConfig,
    recent: VecDeque<Sent>,
    applied_seq: Option<u64>,
    station: Option<(String, u64)>,
    valid_until: f64,
    refused: [u64; Refusal::ALL.len()],
    last_refusal: Option<Refusal>,
}

/// How closely a command's `t` must echo its frame's, seconds (JSON
/// carries the shortest round-tripping decimal; this only absorbs a parser
/// that is not exact).
const T_ECHO_TOLERANCE_S: f64 = 1e-6;

impl CommandGate {
    /// A gate that has seen no frame and no command.
    pub fn new(config: GateConfig) -> Self {
        Self {
            config,
            recent: VecDeque::with_capacity(config.frames.max(1)),
            applied_seq: None,
            station: None,
            valid_until: f64::NEG_INFINITY,
            refused: [0; Refusal::ALL.len()],
            last_refusal: None,
        }
    }

    /// The vehicle sent frame `seq` captured at `t` at time `now`.
    pub fn sent(&mut self, seq: u64, t: f64, now: f64) {
        if self.recent.len() >= self.config.frames.max(1) {
            self.recent.pop_front();
        }
        self.recent.push_back(Sent { seq, t, at: now });
    }

    /// Whether `cmd`, arriving at `now`, may be applied; if so the gate
    /// now follows its station until it lapses.
    ///
    /// # Errors
    /// The [`Refusal`], which is also counted.
    pub fn check(&mut self, cmd: &Cmd, now: f64) -> Result<Accepted, Refusal> {
        let r = self.decide(cmd, now);
        if let Err(why) = r {
            self.refused[Refusal::ALL.iter().position(|k| *k == why).unwrap_or(0)] += 1;
            self.last_refusal = Some(why);
        }
        r
    }

    fn decide(&mut self, cmd: &Cmd, now: f64) -> Result<Accepted, Refusal> {
        let frame = self
            .recent
            .iter()
            .rev()
            .find(|f| f.seq == cmd.seq && (f.t - cmd.t).abs() <= T_ECHO_TOLERANCE_S)
            .copied()
            .ok_or(Refusal::NotAnAnswer)?;
        if !self.config.limits.admit(cmd) {
            return Err(Refusal::BeyondLimits);
        }
        if now - frame.at > self.config.window_s {
            return Err(Refusal::TooOld);
        }
        if self.applied_seq.is_some_and(|s| cmd.seq <= s) {
            return Err(Refusal::Repeated);
        }
        let new_station = self.station.as_ref().is_none_or(|(name, _)| *name != cmd.station);
        if let Some((_, term)) = &self.station {
            if new_station && now < self.valid_until {
                if cmd.term < *term {
                    return Err(Refusal::Superseded);
                }
                if cmd.term == *term {
                    return Err(Refusal::Conflict);
                }
            }
        }
        let valid_ms = cmd.valid_ms.min(self.config.max_valid_ms);
        self.applied_seq = Some(cmd.seq);
        self.station = Some((cmd.station.clone(), cmd.term));
        self.valid_until = now + f64::from(valid_ms) / 1000.0;
        Ok(Accepted {
            sent_at: frame.at,
            valid_ms,
            valid_until: self.valid_until,
            new_station,
        })
    }

    /// Whether the command applied last is still valid at `now`.
    pub fn valid_at(&self, now: f64) -> bool {
        now < self.valid_until
    }

    /// Commands refused so far, all kinds.
    pub fn refused(&self) -> u64 {
        self.refused.iter().sum()
    }

    /// Commands refused so far, per kind.
    pub fn refused_by_kind(&self) -> impl Iterator<Item = (Refusal, u64)> + '_ {
        Refusal::ALL.iter().copied().zip(self.refused.iter().copied())
    }

    /// The kind of the last refusal.
    pub fn last_refusal(&self) -> Option<Refusal> {
        self.last_refusal
    }

    /// The `seq` of the frame whose command was applied last.
    pub fn applied_seq(&self) -> Option<u64> {
        self.applied_seq
    }

    /// The station followed (the one whose command was applied last).
    pub fn station(&self) -> Option<&str> {
        self.station.as_ref().map(|(s, _)| s.as_str())
    }

    /// Fill the acceptance report of a `state` message.
    pub fn report(&self, state: &mut crate::wire::State) {
        state.cmd_seq = self.applied_seq;
        state.cmd_station = self.station().filter(|s| !s.is_empty()).map(str::to_owned);
        state.cmd_term = self.station.as_ref().map(|(_, term)| *term);
        state.cmds_refused = Some(self.refused());
        state.cmd_refusal = self.last_refusal.map(|r| r.as_str().to_owned());
        let l = self.config.limits;
        state.rate_limits = Some([l.yaw_rate, l.pan_rate, l.tilt_rate]);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cmd(seq: u64, t: f64, station: &str, term: u64) -> Cmd {
        Cmd {
            schema: 1,
            t,
            seq,
            yaw_rate: 0.1,
            pan_rate: 0.0,
            tilt_rate: 0.0,
            mode: crate::wire::Mode::J1,
            valid_ms: 60_000,
            station: station.into(),
            term,
        }
    }

    fn gate_with_frames(n: u64) -> CommandGate {
        let mut g = CommandGate::new(GateConfig::default());
        for s in 1..=n {
            g.sent(s, s as f64 * 0.0625, s as f64 * 0.0625);
        }
        g
    }

    #[test]
    fn a_forged_seq_is_no_answer_and_does_not_lock_out_the_station() {
        let mut g = gate_with_frames(10);
        assert_eq!(
            g.check(&cmd(u64::MAX, 0.625, "ground", 1), 0.63),
            Err(Refusal::NotAnAnswer)
        );
        // The right seq with the wrong capture time is no answer either.
        assert_eq!(g.check(&cmd(10, 0.5, "ground", 1), 0.63), Err(Refusal::NotAnAnswer));
        let a = g.check(&cmd(10, 0.625, "ground", 1), 0.64).unwrap();
        assert_eq!(a.valid_ms, 1000, "valid_ms is capped");
        assert!((a.valid_until - 1.64).abs() < 1e-12);
        assert_eq!(g.refused(), 2);
        assert_eq!(g.last_refusal(), Some(Refusal::NotAnAnswer));
    }

    #[test]
    fn old_and_repeated_answers_are_refused() {
        let mut g = gate_with_frames(40);
        let now = 40.0 * 0.0625;
        assert_eq!(g.check(&cmd(3, 3.0 * 0.0625, "ground", 1), now), Err(Refusal::TooOld));
        g.check(&cmd(39, 39.0 * 0.0625, "ground", 1), now).unwrap();
        assert_eq!(
            g.check(&cmd(38, 38.0 * 0.0625, "ground", 1), now),
            Err(Refusal::Repeated)
        );
        assert_eq!(
            g.check(&cmd(39, 39.0 * 0.0625, "ground", 1), now),
            Err(Refusal::Repeated)
        );
        g.check(&cmd(40, 40.0 * 0.0625, "ground", 1), now).unwrap();
        assert_eq!(g.applied_seq(), Some(40));
    }

    #[test]
    fn one_station_is_followed_until_its_command_lapses_or_a_higher_term_takes_over() {
        let mut g = gate_with_frames(20);
        let t = |s: u64| s as f64 * 0.0625;
        g.check(&cmd(10, t(10), "a", 5), 1.3).unwrap();
        assert_eq!(g.check(&cmd(11, t(11), "b", 4), 1.31), Err(Refusal::Superseded));
        assert_eq!(g.check(&cmd(11, t(11), "b", 5), 1.31), Err(Refusal::Conflict));
        // The followed station goes on; a higher term takes over at once.
        g.check(&cmd(11, t(11), "a", 5), 1.32).unwrap();
        let a = g.check(&cmd(12, t(12), "b", 6), 1.33).unwrap();
        assert!(a.new_station);
        assert_eq!(g.station(), Some("b"));
        // A lower-term station waits until b's command lapses (1 s cap).
        assert_eq!(g.check(&cmd(13, t(13), "a", 5), 1.4), Err(Refusal::Superseded));
        g.sent(30, 2.4, 2.4);
        assert!(!g.valid_at(2.4));
        g.check(&cmd(30, 2.4, "a", 5), 2.4).unwrap();
        assert_eq!(g.station(), Some("a"));
        let kinds: Vec<_> = g.refused_by_kind().filter(|(_, n)| *n > 0).collect();
        assert_eq!(kinds, vec![(Refusal::Superseded, 2), (Refusal::Conflict, 1)]);
    }

    #[test]
    fn a_command_beyond_the_announced_limits_is_refused_whole() {
        let mut g = CommandGate::new(GateConfig {
            limits: RateLimits {
                yaw_rate: 0.5,
                pan_rate: 1.5,
                tilt_rate: 1.5,
            },
            ..GateConfig::default()
        });
        for s in 1..=4 {
            g.sent(s, s as f64 * 0.0625, s as f64 * 0.0625);
        }
        let t = |s: u64| s as f64 * 0.0625;
        let mut fast = cmd(1, t(1), "ground", 1);
        fast.yaw_rate = 6.94;
        assert_eq!(g.check(&fast, 0.3), Err(Refusal::BeyondLimits));
        let mut pan = cmd(2, t(2), "ground", 1);
        pan.pan_rate = -1.51;
        assert_eq!(g.check(&pan, 0.3), Err(Refusal::BeyondLimits));
        // At the limit is applied; nothing of the refused ones was.
        let mut edge = cmd(3, t(3), "ground", 1);
        edge.yaw_rate = -0.5;
        g.check(&edge, 0.3).unwrap();
        assert_eq!(g.applied_seq(), Some(3));
        assert_eq!(g.last_refusal(), Some(Refusal::BeyondLimits));
        assert_eq!(g.refused(), 2);
    }

    #[test]
    fn a_forged_command_under_the_stations_name_ends_at_the_stations_next_command() {
        let mut g = gate_with_frames(10);
        let t = |s: u64| s as f64 * 0.0625;
        g.check(&cmd(8, t(8), "ground", 7), 0.7).unwrap();
        // A forger that echoes a real frame with a huge term and validity.
        let a = g.check(&cmd(9, t(9), "ground", u64::MAX), 0.7).unwrap();
        assert_eq!(a.valid_ms, 1000);
        // The station's next command (a newer frame) applies at once.
        g.check(&cmd(10, t(10), "ground", 7), 0.71).unwrap();
        assert_eq!(g.applied_seq(), Some(10));
    }
}
