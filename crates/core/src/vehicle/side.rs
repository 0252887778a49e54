//! One vehicle's side of the loop, sans-IO: everything a vehicle decides
//! between the bytes it receives and the setpoints it sends, the same for
//! the simulated vehicle, the bench's vehicles and the onboard bridge,
//! which only do I/O around it (quinn-proto's shape: the host feeds events
//! with its clock and sleeps until [`VehicleCore::next_deadline`]).
//!
//! It owns:
//! - the frame numbering (`pixels.seq`) and the frames waiting for their
//!   command, for the latency accounting: the first command that echoes a
//!   frame (applied or not) gives its latency, the applied one its age, on
//!   the host's latency clock (wall seconds: a simulated vehicle running
//!   faster than real time measures the network, not its simulated time);
//! - the command decoder and the gate ([`super::gate`]) on the vehicle's
//!   clock;
//! - the failsafe timer and the loiter decision ([`super::failsafe`]);
//! - the counts every host reports (commands, refusals, mode and station
//!   switches, failsafe episodes and seconds) and a compressed trace of its
//!   decisions ([`Event`]), which the hosts report so a test can compare
//!   what each host decided with what the core decides for the same
//!   sequence.
//!
//! It does not own the vehicle's truth or its metrics (the simulated hosts
//! hand their frames to `sim::metrics::FrameTally`), the setpoints
//! (`onboard::setpoints`) or any socket.

use super::failsafe::{Decision, Failsafe};
use super::gate::{Accepted, CommandGate, GateConfig, Refusal};
use crate::wire::{self, Cmd, Mode, State, WireError};
use std::collections::VecDeque;

/// Frames remembered while they wait for their command.
const PENDING: usize = 256;

/// The most trace entries kept (after compression).
pub const MAX_TRACE: usize = 4096;

/// A switch back to a station within this long of leaving it is a flap
/// (two stations commanding by turns), seconds of the vehicle's clock.
const FLAP_S: f64 = 1.0;

/// The settings of a vehicle core.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CoreConfig {
    /// The command gate's settings, on the vehicle's clock.
    pub gate: GateConfig,
    /// The vehicle counts as commanded until this time of its clock
    /// (seconds) before any command: it flies straight, then its failsafe.
    /// `None`: no failsafe before a first command (the onboard bridge: the
    /// autopilot flies until the station takes over).
    pub grace_until: Option<f64>,
}

/// One decision, as the trace records it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Event {
    /// A command was applied.
    Applied,
    /// A command was refused at the gate.
    Refused(Refusal),
    /// A failsafe episode began.
    Failsafe,
    /// The loiter request of the episode went out.
    Loiter,
    /// A command ended the episode.
    Resumed,
}

impl Event {
    /// Its name in reports: `applied`, `refused:KIND`, `failsafe`,
    /// `loiter`, `resumed`.
    pub fn label(self) -> String {
        match self {
            Event::Applied => "applied".to_owned(),
            Event::Refused(r) => format!("refused:{}", r.as_str()),
            Event::Failsafe => "failsafe".to_owned(),
            Event::Loiter => "loiter".to_owned(),
            Event::Resumed => "resumed".to_owned(),
        }
    }
}

/// A frame's echo: the command answering it, when the frame was still
/// waiting.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Echo {
    /// When the frame was sent, on the host's latency clock, seconds.
    pub sent_wall: f64,
    /// From its sending to this command's arrival, latency clock, seconds.
    pub latency_s: f64,
    /// This is the first command to echo it.
    pub first: bool,
}

/// What became of one `cmd` payload.
#[derive(Debug, Clone, PartialEq)]
pub enum Outcome {
    /// The decoder refused it: not a valid `cmd`.
    Rejected(WireError),
    /// The gate refused it.
    Refused {
        /// The command.
        cmd: Cmd,
        /// Why.
        why: Refusal,
        /// Its frame, if still waiting.
        echo: Option<Echo>,
    },
    /// It was applied: the host moves the vehicle by it.
    Applied {
        /// The command.
        cmd: Cmd,
        /// The gate's verdict (validity after the cap, new station).
        accepted: Accepted,
        /// Its frame, if still waiting (the frame is then answered).
        echo: Option<Echo>,
        /// It ended a failsafe episode.
        resumed: bool,
    },
}

/// The counts every host reports.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Counts {
    /// Frames sent.
    pub frames: u64,
    /// Commands applied.
    pub commands: u64,
    /// Frames whose command was applied while they waited.
    pub answered: u64,
    /// Commands the decoder refused.
    pub rejected_cmds: u64,
    /// Changes of the commanded mode between consecutive applied commands.
    pub mode_switches: u64,
    /// The stations whose commands were applied, in the order first applied.
    pub stations: Vec<String>,
    /// Times the applied command's station changed.
    pub station_switches: u64,
    /// Switches back to a station within 1 s of leaving it.
    pub flaps: u64,
}

#[derive(Debug, Clone, Copy)]
struct Pending {
    seq: u64,
    sent_wall: f64,
    heard: bool,
}

/// One vehicle's core (see the module docs).
#[derive(Debug, Clone)]
pub struct VehicleCore {
    gate: CommandGate,
    failsafe: Failsafe,
    seq: u64,
    pending: VecDeque<Pending>,
    counts: Counts,
    last_mode: Option<Mode>,
    followed: Option<String>,
    left: Option<(String, f64)>,
    trace: Vec<Event>,
}

impl VehicleCore {
    /// A vehicle that has sent nothing and applied nothing.
    pub fn new(config: CoreConfig) -> Self {
        Self {
            gate: CommandGate::new(config.gate),
            failsafe: Failsafe::new(config.grace_until),
            seq: 0,
            pending: VecDeque::with_capacity(PENDING),
            counts: Counts::default(),
            last_mode: None,
            followed: None,
            left: None,
            trace: Vec::new(),
        }
    }

    /// The `seq` the next frame will carry.
    pub fn next_seq(&self) -> u64 {
        self.seq + 1
    }

    /// A frame captured at `t` (the `pixels.t` it carries) is sent at `now`
    /// (vehicle clock) and `wall` (latency clock); returns its `seq`.
    pub fn frame_sent(&mut self, t: f64, now: f64, wall: f64) -> u64 {
        self.seq += 1;
        self.counts.frames += 1;
        if self.pending.len() >= PENDING {
            self.pending.pop_front();
        }
        self.pending.push_back(Pending {
            seq: self.seq,
            sent_wall: wall,
            heard: false,
        });
        self.gate.sent(self.seq, t, now);
        self.seq
    }

    /// A `cmd` payload arrived at `now` (vehicle clock) and `wall`
    /// (latency clock): decoded, checked at the gate, and, if applied, in
    /// force until its validity lapses.
    pub fn on_cmd(&mut self, bytes: &[u8], now: f64, wall: f64) -> Outcome {
        let cmd = match wire::decode_cmd(bytes) {
            Ok(c) => c,
            Err(e) => {
                self.counts.rejected_cmds += 1;
                return Outcome::Rejected(e);
            }
        };
        let heard = self.hear(cmd.seq, wall);
        match self.gate.check(&cmd, now) {
            Err(why) => {
                self.record(Event::Refused(why));
                Outcome::Refused { cmd, why, echo: heard }
            }
            Ok(accepted) => {
                let echo = heard.filter(|_| self.answer(cmd.seq));
                let resumed = self.failsafe.on_command(now, accepted.valid_until);
                if resumed {
                    self.record(Event::Resumed);
                }
                self.record(Event::Applied);
                self.count_applied(&cmd, accepted.new_station, now);
                Outcome::Applied {
                    cmd,
                    accepted,
                    echo,
                    resumed,
                }
            }
        }
    }

    /// A command that arrives after the vehicle stopped flying: counted as
    /// an answer to its frame (latency included) but neither checked nor
    /// applied. `None` when it echoes no waiting frame.
    pub fn late_answer(&mut self, bytes: &[u8], wall: f64) -> Option<Echo> {
        let cmd = wire::decode_cmd(bytes).ok()?;
        let echo = self.hear(cmd.seq, wall)?;
        self.answer(cmd.seq).then_some(echo)
    }

    /// Mark frame `seq` heard at `wall`; its echo if it was waiting.
    fn hear(&mut self, seq: u64, wall: f64) -> Option<Echo> {
        let p = self.pending.iter_mut().find(|p| p.seq == seq)?;
        let first = !p.heard;
        p.heard = true;
        Some(Echo {
            sent_wall: p.sent_wall,
            latency_s: (wall - p.sent_wall).max(0.0),
            first,
        })
    }

    /// Frame `seq` is answered: it and every older frame stop waiting.
    fn answer(&mut self, seq: u64) -> bool {
        let Some(pos) = self.pending.iter().position(|p| p.seq == seq) else {
            return false;
        };
        self.pending.drain(..=pos);
        self.counts.answered += 1;
        true
    }

    fn count_applied(&mut self, cmd: &Cmd, new_station: bool, now: f64) {
        self.counts.commands += 1;
        if self.last_mode.is_some_and(|m| m != cmd.mode) {
            self.counts.mode_switches += 1;
        }
        self.last_mode = Some(cmd.mode);
        if !new_station {
            return;
        }
        if let Some(previous) = self.followed.replace(cmd.station.clone()) {
            self.counts.station_switches += 1;
            if self
                .left
                .as_ref()
                .is_some_and(|(s, at)| *s == cmd.station && now - at < FLAP_S)
            {
                self.counts.flaps += 1;
            }
            self.left = Some((previous, now));
        }
        if !self.counts.stations.contains(&cmd.station) {
            self.counts.stations.push(cmd.station.clone());
        }
    }

    /// The decision at `now` for a host that is (or not) in control (see
    /// [`super::failsafe`]); a host calls it whenever it wakes, and at
    /// [`VehicleCore::next_deadline`] at the latest.
    pub fn poll(&mut self, now: f64, in_control: bool) -> Decision {
        let entries = self.failsafe.entries();
        let d = self.failsafe.decide(now, in_control);
        if self.failsafe.entries() != entries {
            self.record(Event::Failsafe);
        }
        if d == Decision::RequestLoiter {
            self.record(Event::Loiter);
        }
        d
    }

    /// When the host must call [`VehicleCore::poll`] next at the latest
    /// (the command in force lapses), vehicle clock; `None`: nothing is due
    /// by itself.
    pub fn next_deadline(&self) -> Option<f64> {
        self.failsafe.next_deadline()
    }

    /// Whether a command (or the grace period) is in force at `now`.
    pub fn commanded(&self, now: f64) -> bool {
        self.failsafe.command_valid(now)
    }

    /// Whether the failsafe flies the vehicle at `now` (`state.failsafe`).
    pub fn in_failsafe(&self, now: f64) -> bool {
        self.failsafe.active(now)
    }

    /// Fill a `state` message's acceptance report and failsafe flag.
    pub fn report(&self, state: &mut State, now: f64) {
        self.gate.report(state);
        state.failsafe = Some(self.in_failsafe(now));
    }

    /// Frames still waiting for their command.
    pub fn waiting(&self) -> usize {
        self.pending.len()
    }

    /// The counts so far.
    pub fn counts(&self) -> &Counts {
        &self.counts
    }

    /// The gate, for its refusal counts.
    pub fn gate(&self) -> &CommandGate {
        &self.gate
    }

    /// Failsafe episodes begun so far.
    pub fn failsafe_entries(&self) -> u64 {
        self.failsafe.entries()
    }

    /// Loiter requests so far.
    pub fn loiter_requests(&self) -> u64 {
        self.failsafe.loiter_requests()
    }

    /// Seconds in failsafe up to `now`.
    pub fn failsafe_seconds(&self, now: f64) -> f64 {
        self.failsafe.seconds(now)
    }

    /// The decisions so far, consecutive repeats folded into one.
    pub fn trace(&self) -> &[Event] {
        &self.trace
    }

    /// The trace as labels ([`Event::label`]), for reports.
    pub fn trace_labels(&self) -> Vec<String> {
        self.trace.iter().map(|e| e.label()).collect()
    }

    fn record(&mut self, e: Event) {
        if self.trace.last() != Some(&e) && self.trace.len() < MAX_TRACE {
            self.trace.push(e);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cmd_bytes(seq: u64, t: f64, station: &str, mode: &str) -> Vec<u8> {
        format!(
            r#"{{"schema":1,"t":{t},"seq":{seq},"yaw_rate":0.1,"pan_rate":0.0,"tilt_rate":0.0,"mode":"{mode}","valid_ms":300,"station":"{station}","term":1}}"#
        )
        .into_bytes()
    }

    fn core(grace: Option<f64>) -> VehicleCore {
        VehicleCore::new(CoreConfig {
            gate: GateConfig::default(),
            grace_until: grace,
        })
    }

    #[test]
    fn latency_is_the_first_echo_and_an_applied_command_answers_its_frame() {
        let mut c = core(None);
        let s1 = c.frame_sent(0.0, 0.0, 100.0);
        let s2 = c.frame_sent(0.0625, 0.0625, 100.0625);
        assert_eq!((s1, s2, c.next_seq()), (1, 2, 3));
        // A refused echo of frame 2 (another station's, same term, while
        // nothing is in force yet, is fine: so refuse by a wrong t instead).
        match c.on_cmd(&cmd_bytes(2, 0.5, "a", "J1"), 0.07, 100.07) {
            Outcome::Refused { why, echo, .. } => {
                assert_eq!(why, Refusal::NotAnAnswer);
                let e = echo.unwrap();
                assert!(e.first && (e.latency_s - 0.0075).abs() < 1e-9);
            }
            o => panic!("{o:?}"),
        }
        match c.on_cmd(&cmd_bytes(2, 0.0625, "a", "J1"), 0.08, 100.08) {
            Outcome::Applied {
                echo,
                resumed,
                accepted,
                ..
            } => {
                let e = echo.unwrap();
                assert!(!e.first && (e.latency_s - 0.0175).abs() < 1e-9);
                assert!(!resumed && accepted.new_station);
            }
            o => panic!("{o:?}"),
        }
        // Frame 1 is older than the answered one: no longer waiting.
        assert_eq!(c.waiting(), 0);
        assert!(c.late_answer(&cmd_bytes(1, 0.0, "a", "J1"), 100.1).is_none());
        assert_eq!((c.counts().answered, c.counts().commands), (1, 1));
        assert!(matches!(c.on_cmd(b"{", 0.1, 100.1), Outcome::Rejected(_)));
        assert_eq!(c.counts().rejected_cmds, 1);
    }

    #[test]
    fn the_failsafe_sequence_is_traced_and_its_time_counted() {
        let mut c = core(Some(0.5));
        assert_eq!(c.poll(0.1, true), Decision::Stream, "the grace period");
        assert_eq!(c.next_deadline(), Some(0.5));
        let s = c.frame_sent(0.2, 0.2, 0.2);
        assert!(matches!(
            c.on_cmd(&cmd_bytes(s, 0.2, "a", "J1"), 0.25, 0.25),
            Outcome::Applied { .. }
        ));
        assert_eq!(c.next_deadline(), Some(0.55), "valid_ms 300 from 0.25 s");
        assert_eq!(c.poll(0.55, true), Decision::RequestLoiter);
        assert!(c.in_failsafe(0.6) && c.next_deadline().is_none());
        assert_eq!(c.poll(0.7, true), Decision::Hold);
        let s = c.frame_sent(0.9, 0.9, 0.9);
        match c.on_cmd(&cmd_bytes(s, 0.9, "b", "J2"), 1.0, 1.0) {
            Outcome::Applied { resumed, .. } => assert!(resumed),
            o => panic!("{o:?}"),
        }
        assert!((c.failsafe_seconds(5.0) - 0.45).abs() < 1e-12);
        let mut st = State::default();
        c.report(&mut st, 1.1);
        assert_eq!((st.failsafe, st.cmd_seq), (Some(false), Some(2)));
        assert_eq!(
            c.trace_labels(),
            ["applied", "failsafe", "loiter", "resumed", "applied"]
        );
        let n = c.counts();
        assert_eq!((n.mode_switches, n.station_switches, n.flaps), (1, 1, 0));
        assert_eq!(n.stations, ["a", "b"]);
    }
}
