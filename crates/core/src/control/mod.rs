//! The per-vehicle control loop, without I/O: one [`VehicleLoop`] per
//! vehicle takes what the vehicle sent (its `state`s and `pixels`, its
//! liveliness token, operator requests, the passing of time) and says what
//! to do about it as [`Effect`]s: a command and a status to publish,
//! entries to record, updates to the fleet view.
//!
//! Everything that decides is here: message ordering and restart
//! detection, the state history and its interpolation at a frame's capture
//! time, the observation, the controller step, operator pause, the last
//! clamps on the command (Eqs. 12-13 and the gimbal rate limits), the
//! ownership of the vehicle among several stations, the link's liveness,
//! the "uncommanded" rule and the counting of rejections. The station's
//! Zenoh task (`station`) only decodes, calls it and publishes; the
//! simulator's runner (`sim::runner`) drives the very same loop, so every
//! simulation, claim test and sweep exercises the station's logic, and a
//! recording replays through it ([`replay`]).
//!
//! Time comes in as `now`: seconds on a monotonic clock of the caller's
//! choosing (the station's uptime, the simulator's time). Nothing here
//! reads a clock, touches a socket or spawns a task: it builds and is
//! tested in the pure core crate, which has no network stack.

mod configure;
pub mod effect;
pub mod event;
pub mod history;
pub mod ownership;
mod publish;
pub mod reject;
pub mod replay;
mod reported;
mod settings;

use crate::config::Params;
use crate::controller::{self, Controller, Observation, Step};
use crate::geometry::{Attitude, GimbalAngles};
use crate::wire::{self, LinkState, Mode, Pixels, State, Status};
pub use effect::{Effect, FleetUpdate};
use event::{Event, LinkChange, LinkEvent, RestartedEvent, Stream, UncommandedEvent, VehicleEvent};
pub use history::{MAX_SEQ_LEAP, RESTART_RUN};
use history::{Restart, state_at};
pub use ownership::{
    Applied, Evidence, FLAP_GUARD_S, Membership, Ownership, REHOME_HOLD_S, Slots, StandbyRule, Unlimited,
};
pub use reject::{RejectKind, Rejection, Source, Tally};
use reported::Reported;
pub use settings::LoopConfig;
use std::collections::VecDeque;

/// Seconds after an accepted message by which [`VehicleLoop::next_deadline`]
/// asks for a tick, so a change a `state` reports (a failsafe, another
/// station's command) shows in the uncommanded rule within that time.
pub const RECHECK_S: f64 = 0.1;

/// Why an alive vehicle is not under this station's control.
#[derive(Debug, Clone, PartialEq)]
enum Uncommanded {
    /// No command went out for longer than `valid_ms`.
    NoCommand {
        valid_ms: u32,
        last_rejection: Option<String>,
    },
    /// The vehicle says it flies its failsafe.
    Failsafe,
    /// The vehicle applied another station's command last.
    Follows(String),
    /// No alive station takes the vehicle: every one is full.
    NoStation,
}

impl Uncommanded {
    fn reason(&self) -> String {
        match self {
            Uncommanded::NoCommand {
                valid_ms,
                last_rejection,
            } => match last_rejection {
                Some(r) => format!("no command sent within valid_ms ({valid_ms} ms); last rejection: {r}"),
                None => format!("no command sent within valid_ms ({valid_ms} ms): no usable frame"),
            },
            Uncommanded::Failsafe => "the vehicle reports its failsafe loiter".to_owned(),
            Uncommanded::Follows(s) => format!("the vehicle follows station `{s}`"),
            Uncommanded::NoStation => "no station takes the vehicle: every station is full".to_owned(),
        }
    }

    fn same_kind(&self, other: &Self) -> bool {
        std::mem::discriminant(self) == std::mem::discriminant(other)
            && !matches!((self, other), (Uncommanded::Follows(a), Uncommanded::Follows(b)) if a != b)
    }
}

/// One vehicle's control loop (see the module docs).
pub struct VehicleLoop {
    id: String,
    config: LoopConfig,
    params: Params,
    controller: Box<dyn Controller>,
    states: VecDeque<State>,
    last_frame: Option<(f64, u64)>,
    /// When the last message was accepted (rejected ones do not count).
    last_data: f64,
    token: Option<bool>,
    link: LinkState,
    stale_since: Option<f64>,
    paused: bool,
    rejected: u64,
    last_rejection: Option<String>,
    /// Rejections since the last write to the recording (also the log-once set).
    tally: Tally,
    last_tally_flush: f64,
    /// When [`VehicleLoop::tick`] last ran.
    last_tick: f64,
    frame_restart: Restart,
    state_restart: Restart,
    born: f64,
    last_cmd_at: Option<f64>,
    reported: Reported,
    uncommanded: Option<Uncommanded>,
    /// Owner, heir or passive among the stations ([`Ownership`]).
    ownership: Ownership,
    /// When the vehicle applied its commands (`state.cmd_seq` changing),
    /// for the silent-owner rule ([`Applied`]).
    applied: Applied,
    /// Frames a hot standby let pass without a step since its last step.
    standby_skipped: u32,
    previous_yaw_rate: f64,
}

impl std::fmt::Debug for VehicleLoop {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("VehicleLoop")
            .field("id", &self.id)
            .field("link", &self.link)
            .field("paused", &self.paused)
            .finish_non_exhaustive()
    }
}

impl VehicleLoop {
    /// The loop of a vehicle discovered at `now`, with `params` (already
    /// validated). Its first effect records the vehicle, its method and
    /// what the loop runs with (so a recording replays: [`replay`]).
    pub fn new(id: &str, config: LoopConfig, params: Params, now: f64, out: &mut Vec<Effect>) -> Self {
        out.push(Effect::Record(Event::Vehicle(Box::new(VehicleEvent {
            method: config.method,
            params: Some(params.clone()),
            loop_config: Some(config.clone()),
        }))));
        Self {
            controller: controller::build(config.method, &params),
            id: id.to_owned(),
            states: VecDeque::with_capacity(config.state_history),
            config,
            params,
            last_frame: None,
            last_data: now,
            token: None,
            link: LinkState::Alive,
            stale_since: None,
            paused: false,
            rejected: 0,
            last_rejection: None,
            tally: Tally::default(),
            last_tally_flush: now,
            last_tick: now,
            frame_restart: Restart::default(),
            state_restart: Restart::default(),
            born: now,
            last_cmd_at: None,
            reported: Reported::default(),
            uncommanded: None,
            ownership: Ownership::default(),
            applied: Applied::default(),
            standby_skipped: 0,
            previous_yaw_rate: 0.0,
        }
    }

    /// The vehicle's id.
    pub fn id(&self) -> &str {
        &self.id
    }

    /// The loop's settings.
    pub fn config(&self) -> &LoopConfig {
        &self.config
    }

    /// The controller parameters in force.
    pub fn params(&self) -> &Params {
        &self.params
    }

    /// The controller (for its estimates).
    pub fn controller(&self) -> &dyn Controller {
        &*self.controller
    }

    /// The link state.
    pub fn link(&self) -> LinkState {
        self.link
    }

    /// Messages rejected so far.
    pub fn rejected(&self) -> u64 {
        self.rejected
    }

    /// Refuse a message: counted, shown in the fleet view, logged the
    /// first time its kind is seen, tallied for the recording.
    pub fn reject(&mut self, r: Rejection, out: &mut Vec<Effect>) {
        self.rejected += 1;
        let label = r.label();
        if self.tally.add(&label, &r.reason) {
            tracing::warn!(
                id = %self.id,
                "rejected a message: {} (further `{label}` rejections are counted, not logged)",
                r.reason
            );
        }
        self.last_rejection = Some(r.reason.clone());
        out.push(Effect::Fleet(FleetUpdate::Rejected {
            label,
            reason: r.reason,
        }));
    }

    /// Write the rejections counted since the last call as one entry.
    pub fn flush_tally(&mut self, now: f64, out: &mut Vec<Effect>) {
        self.last_tally_flush = now;
        if let Some(r) = self.tally.take() {
            out.push(Effect::Record(Event::Rejected(r)));
        }
    }

    /// Forget the ordering, the history and the controller's state: the
    /// vehicle's clock may have restarted.
    pub fn reset(&mut self) {
        self.states.clear();
        self.last_frame = None;
        self.controller.reset();
        self.previous_yaw_rate = 0.0;
        self.frame_restart.clear();
        self.state_restart.clear();
    }

    /// Fresh data from a stale vehicle: it is back, and its clock may have
    /// restarted, so the ordering and the controller start over.
    fn revive(&mut self, out: &mut Vec<Effect>) {
        if self.link == LinkState::Stale && self.token != Some(false) {
            self.link = LinkState::Alive;
            self.stale_since = None;
            self.reset();
            out.push(Effect::Fleet(FleetUpdate::Link(LinkState::Alive)));
            out.push(link_event(LinkChange::Alive));
            tracing::info!(id = %self.id, "link back: control resumes");
        }
    }

    /// A consistent run of `what` refused for its order: the vehicle
    /// restarted its clock or sequence. Start over from this message.
    fn restarted(&mut self, stream: Stream, out: &mut Vec<Effect>) {
        tracing::warn!(id = %self.id, ?stream, "restarted its clock or sequence: ordering and history reset");
        out.push(Effect::Record(Event::Restarted(RestartedEvent { stream })));
        self.reset();
    }

    /// The vehicle's liveliness token appeared (`true`) or vanished.
    pub fn on_token(&mut self, now: f64, alive: bool, out: &mut Vec<Effect>) {
        self.token = Some(alive);
        if !alive {
            self.tick(now, out);
        }
    }

    /// A message over the wire's size limit, refused unread.
    pub fn on_oversized(&mut self, source: Source, len: usize, out: &mut Vec<Effect>) {
        let e = wire::WireError::TooLarge {
            len,
            max: wire::MAX_PAYLOAD_BYTES,
        };
        self.reject(Rejection::decoding(source, &e), out);
    }

    /// A `state` payload, still encoded.
    pub fn on_state_bytes(&mut self, now: f64, bytes: &[u8], out: &mut Vec<Effect>) {
        match wire::decode_state(bytes) {
            Ok(s) => self.on_state(now, s, out),
            Err(e) => self.reject(Rejection::decoding(Source::State, &e), out),
        }
    }

    /// A decoded `state`: kept for interpolation when in order.
    pub fn on_state(&mut self, now: f64, s: State, out: &mut Vec<Effect>) {
        self.revive(out);
        let jump = self.config.max_time_jump_s;
        let refusal = self.states.back().and_then(|last| {
            if s.t <= last.t {
                Some((RejectKind::Order, "state: timestamp out of order or repeated"))
            } else if s.t > last.t + jump {
                Some((RejectKind::Future, "state: timestamp far in the future"))
            } else {
                None
            }
        });
        match refusal {
            Some(_) if self.state_restart.refused(s.t, None, jump) => self.restarted(Stream::State, out),
            Some((kind, reason)) => return self.reject(Rejection::new(Source::State, kind, reason), out),
            None => self.state_restart.clear(),
        }
        if self.states.len() >= self.config.state_history {
            self.states.pop_front();
        }
        self.last_data = now;
        if self.config.record {
            out.push(Effect::Record(Event::State(Box::new(s.clone()))));
        }
        self.report(&s, out);
        self.states.push_back(s);
    }

    /// Why the vehicle is alive but not under this station's control.
    fn uncommanded_now(&self, now: f64) -> Option<Uncommanded> {
        if self.link != LinkState::Alive {
            return None;
        }
        let valid_ms = self.config.valid_ms;
        let since = self.last_cmd_at.unwrap_or(self.born);
        if self.owns() && now >= since + f64::from(valid_ms) / 1000.0 {
            return Some(Uncommanded::NoCommand {
                valid_ms,
                last_rejection: self.last_rejection.clone(),
            });
        }
        if self.reported.failsafe {
            return Some(Uncommanded::Failsafe);
        }
        let expected = if self.owns() {
            &self.config.station
        } else {
            match self.ownership.owner() {
                Some(o) => o,
                None => return Some(Uncommanded::NoStation),
            }
        };
        match &self.reported.cmd_station {
            Some(s) if s != expected => Some(Uncommanded::Follows(s.clone())),
            _ => None,
        }
    }

    /// Whether this station commands the vehicle ([`Ownership::owns`]).
    pub fn owns(&self) -> bool {
        self.ownership.owns()
    }

    /// Whether this station runs no controller for the vehicle
    /// ([`Ownership::passive`]).
    pub fn passive(&self) -> bool {
        self.ownership.passive()
    }

    /// The owner by the ownership rule, once a frame decided it.
    pub fn owner(&self) -> Option<&str> {
        self.ownership.owner()
    }

    /// Whether the vehicle's commanding station is silent (frozen, cut
    /// off) while its liveliness token may stay for a whole Zenoh lease
    /// ([`Applied::silent`]).
    fn owner_silent(&self, now: f64) -> bool {
        self.states.back().is_some_and(|newest| {
            self.applied
                .silent(newest.t, now, self.config.valid_ms, &self.config.standby)
        })
    }

    /// Who commands the vehicle, recomputed on every frame
    /// ([`Ownership::update`]).
    fn update_owner(&mut self, now: f64, members: Membership<'_>, out: &mut Vec<Effect>) {
        let evidence = Evidence {
            cmd_station: self.reported.cmd_station.as_deref(),
            cmd_term: self.reported.cmd_term,
            silent: self.owner_silent(now),
            vehicle_t: self.states.back().map_or(0.0, |s| s.t),
        };
        if self
            .ownership
            .update(&self.id, &self.config.station, members, evidence, out)
        {
            self.controller.reset();
        }
    }

    /// Whether a hot standby lets this frame pass without a step: it steps
    /// on one frame in `standby.step_every` ([`ownership::StandbyRule`]) while the owner
    /// answers in rhythm (its controller stays warm at a quarter of the
    /// owner's cost), and on every frame once the owner's answers are late
    /// ([`Applied::late`]), so that the frame it takes over on follows
    /// steps of its own.
    fn standby_rests(&mut self) -> bool {
        if !self.ownership.standing_by() {
            self.standby_skipped = 0;
            return false;
        }
        let late = self
            .states
            .back()
            .is_none_or(|newest| self.applied.late(newest.t, self.config.valid_ms));
        if late || self.standby_skipped + 1 >= self.config.standby.step_every {
            self.standby_skipped = 0;
            return false;
        }
        self.standby_skipped += 1;
        true
    }

    /// The camera a frame names is the vehicle's camera: when it differs
    /// from the controller's, the controller takes it, after the same
    /// validation as any parameter change.
    fn adopt_camera(&mut self, p: &Pixels) -> Result<(), String> {
        let cam = &self.params.camera;
        if cam.focal_px == p.f && cam.width_px == p.width && cam.height_px == p.height {
            return Ok(());
        }
        let mut params = self.params.clone();
        params.camera.focal_px = p.f;
        params.camera.width_px = p.width;
        params.camera.height_px = p.height;
        params.validate().map_err(|e| e.to_string())?;
        tracing::info!(
            id = %self.id,
            f = p.f,
            width = p.width,
            height = p.height,
            "the vehicle's camera differs from the configured one: the controller takes it"
        );
        self.controller.set_params(&params);
        self.params = params;
        Ok(())
    }

    /// The command of the latest frame went out at `now`.
    pub fn command_sent(&mut self, now: f64) {
        self.last_cmd_at = Some(now);
    }

    /// The passing of time (a host calls it at
    /// [`VehicleLoop::next_deadline`]): the tally goes to the recording each
    /// second, the "uncommanded" rule is
    /// checked, a vehicle without data for `data_timeout_s` (or whose token
    /// vanished) turns stale, and one stale for `forget_stale_s` is
    /// forgotten.
    pub fn tick(&mut self, now: f64, out: &mut Vec<Effect>) {
        self.last_tick = now;
        if now >= self.last_tally_flush + 1.0 {
            self.flush_tally(now, out);
        }
        let current = self.uncommanded_now(now);
        let changed = match (&current, &self.uncommanded) {
            (Some(a), Some(b)) => !a.same_kind(b),
            (a, b) => a.is_some() != b.is_some(),
        };
        if changed {
            let reason = current.as_ref().map(Uncommanded::reason);
            match &reason {
                Some(r) => tracing::warn!(id = %self.id, "vehicle uncommanded: {r}"),
                None => tracing::info!(id = %self.id, "vehicle commanded again"),
            }
            out.push(Effect::Record(Event::Uncommanded(UncommandedEvent {
                reason: reason.clone(),
            })));
            out.push(Effect::Fleet(FleetUpdate::Uncommanded(reason)));
            self.uncommanded = current;
        }
        if self.link == LinkState::Stale {
            if self.stale_since.is_some_and(|t| now >= t + self.config.forget_stale_s) {
                out.push(link_event(LinkChange::Forgotten));
                tracing::info!(id = %self.id, "stale for forget_stale_s: vehicle forgotten");
                self.flush_tally(now, out);
                out.push(Effect::Forget);
            }
            return;
        }
        let why = if self.token == Some(false) {
            "liveliness token gone"
        } else if now >= self.last_data + self.config.data_timeout_s() {
            "no data within data_timeout_ms"
        } else {
            return;
        };
        self.mark_stale(now, out);
        tracing::warn!(id = %self.id, "link lost ({why}): vehicle stale, no further commands");
    }

    /// When [`VehicleLoop::tick`] next has something to do, on the clock of
    /// `now`: a host sleeps until then (or until a message comes) instead
    /// of ticking blindly, as quinn-proto's `poll_timeout`. It is the
    /// earliest of: the rejections' flush (a second after the last one,
    /// while any are counted); a re-check of the uncommanded rule
    /// [`RECHECK_S`] after the last tick when a message was accepted since
    /// (what a `state` reports changes it); the link's timeout
    /// (`data_timeout_s` without data, or at once when the liveliness token
    /// went); the uncommanded rule's own timeout (`valid_ms` after the
    /// last command); forgetting a stale vehicle (`forget_stale_s`).
    /// Calling `tick` at or after it does the work (the rules compare `now`
    /// with the same sums, so a host that wakes at the deadline never spins);
    /// calling it earlier is harmless.
    pub fn next_deadline(&self) -> f64 {
        let mut at = f64::INFINITY;
        if !self.tally.is_empty() {
            at = at.min(self.last_tally_flush + 1.0);
        }
        if self.last_data > self.last_tick {
            at = at.min(self.last_tick + RECHECK_S);
        }
        if self.link == LinkState::Stale {
            if let Some(t) = self.stale_since {
                at = at.min(t + self.config.forget_stale_s);
            }
            return at;
        }
        if self.token == Some(false) {
            at = at.min(self.last_tick);
        }
        at = at.min(self.last_data + self.config.data_timeout_s());
        if self.owns() && self.uncommanded.is_none() {
            let since = self.last_cmd_at.unwrap_or(self.born);
            at = at.min(since + f64::from(self.config.valid_ms) / 1000.0);
        }
        at
    }

    /// The link is lost: no further commands until fresh data revives it.
    pub fn mark_stale(&mut self, now: f64, out: &mut Vec<Effect>) {
        self.link = LinkState::Stale;
        self.stale_since = Some(now);
        self.ownership.vacate(out);
        out.push(Effect::Fleet(FleetUpdate::Link(LinkState::Stale)));
        out.push(link_event(LinkChange::Stale));
        // The fleet view learns it from the link update; no sample is
        // recorded, so `frames` keeps counting frames only.
        out.push(Effect::Status(Status {
            t: self.last_frame.map_or(0.0, |(t, _)| t),
            mode: Mode::Stale,
            range_limit_m: self.params.perception.range_limit_m,
            rejected: self.rejected,
            ..Status::default()
        }));
    }

    /// Why frame `p` is out of order, if it is.
    fn frame_order(&self, p: &Pixels) -> Option<(RejectKind, &'static str)> {
        let (t, seq) = self.last_frame?;
        if p.seq <= seq || p.t <= t {
            Some((
                RejectKind::Order,
                "pixels: frame out of order or repeated (seq or t not increasing)",
            ))
        } else if p.t > t + self.config.max_time_jump_s {
            Some((RejectKind::Future, "pixels: timestamp far in the future"))
        } else if p.seq > seq.saturating_add(MAX_SEQ_LEAP) {
            Some((RejectKind::Leap, "pixels: seq leaps ahead by more than 1000"))
        } else {
            None
        }
    }

    /// A `pixels` payload, still encoded (see [`VehicleLoop::on_pixels`]).
    pub fn on_pixels_bytes(
        &mut self,
        now: f64,
        bytes: &[u8],
        members: Membership<'_>,
        out: &mut Vec<Effect>,
    ) -> Option<Step> {
        match wire::decode_pixels(bytes) {
            Ok(p) => self.on_pixels(now, p, members, out),
            Err(e) => {
                self.reject(Rejection::decoding(Source::Pixels, &e), out);
                None
            }
        }
    }

    /// A decoded camera frame: one control step. Returns the step as
    /// commanded (after pause and the last clamps), or `None` when the
    /// frame was refused. The command goes out (an [`Effect::Command`])
    /// only while the link is alive and this station owns the vehicle.
    pub fn on_pixels(&mut self, now: f64, p: Pixels, members: Membership<'_>, out: &mut Vec<Effect>) -> Option<Step> {
        let (s, obs) = self.accept_frame(now, &p, out)?;
        self.applied.frame(now);
        self.update_owner(now, members, out);
        if self.ownership.passive() || self.standby_rests() {
            return None;
        }
        let mut step = match self.controller.step(&obs) {
            Ok(step) => step,
            Err(e) => {
                self.reject(
                    Rejection::new(Source::Pixels, RejectKind::Observation, format!("pixels: {e}")),
                    out,
                );
                return None;
            }
        };
        if self.paused {
            // Operator pause: loiter on the safe clockwise orbit, gimbal held.
            let pr = &self.params;
            step.command.yaw_rate = controller::lost_yaw_rate(&obs, pr, self.previous_yaw_rate);
            let (pan, tilt) = controller::gimbal::hold(obs.gimbal, pr.mpc.dt_s, &pr.gimbal);
            step.command.pan_rate = pan;
            step.command.tilt_rate = tilt;
            step.mode = Mode::Paused;
        }
        self.clamp(&mut step);
        self.publish(&p, &step, &s, &obs, out);
        Some(step)
    }

    /// The checks a frame passes before it makes a step: its order (or a
    /// restart of the vehicle's clock), the state at its capture time, a
    /// valid observation and camera. Returns that state and the
    /// observation, or `None` with the refusal counted.
    fn accept_frame(&mut self, now: f64, p: &Pixels, out: &mut Vec<Effect>) -> Option<(State, Observation)> {
        self.revive(out);
        match self.frame_order(p) {
            Some(_)
                if self
                    .frame_restart
                    .refused(p.t, Some(p.seq), self.config.max_time_jump_s) =>
            {
                self.restarted(Stream::Pixels, out);
            }
            Some((kind, reason)) => {
                self.reject(Rejection::new(Source::Pixels, kind, reason), out);
                return None;
            }
            None => self.frame_restart.clear(),
        }
        // A frame in order proves the vehicle is there (even if no command
        // can answer it: that shows as `uncommanded`); one refused for its
        // order proves nothing.
        self.last_data = now;
        let s = match state_at(&self.states, p.t, self.config.max_state_lead_s()) {
            Ok(s) => s,
            Err(why) => {
                self.reject(
                    Rejection::new(Source::Pixels, RejectKind::NoState, format!("pixels: {why}")),
                    out,
                );
                return None;
            }
        };
        self.last_frame = Some((p.t, p.seq));
        out.push(Effect::Fleet(FleetUpdate::Failsafe(s.failsafe == Some(true))));
        if self.config.record {
            out.push(Effect::Record(Event::Pixels(p.clone())));
        }
        let obs = Observation::from_wire(&s, p);
        if let Err(e) = obs.validate(p.width, p.height) {
            self.reject(
                Rejection::new(Source::Pixels, RejectKind::Observation, format!("pixels: {e}")),
                out,
            );
            return None;
        }
        if let Err(why) = self.adopt_camera(p) {
            self.reject(
                Rejection::new(Source::Pixels, RejectKind::Camera, format!("pixels: {why}")),
                out,
            );
            return None;
        }
        Some((s, obs))
    }
}

/// A `link` event for the recording.
fn link_event(link: LinkChange) -> Effect {
    Effect::Record(Event::Link(LinkEvent { link }))
}

impl Observation {
    /// The controller's input from a frame and the vehicle state at its
    /// capture time: the one path from the wire to the controller.
    pub fn from_wire(s: &State, p: &Pixels) -> Observation {
        Observation {
            t: p.t,
            pixel: p.pixel(),
            attitude: Attitude {
                roll: s.roll,
                pitch: s.pitch,
                yaw: s.yaw,
            },
            gimbal: GimbalAngles {
                pan: s.pan,
                tilt: s.tilt,
            },
            airspeed: s.airspeed,
            altitude: s.altitude,
            gps_position: s.x.zip(s.y).map(|(x, y)| [x, y]),
            ground_velocity: s.ground_vx.zip(s.ground_vy).map(|(x, y)| [x, y]),
            wind: s.wind_x.zip(s.wind_y).map(|(x, y)| [x, y]),
        }
    }
}

#[cfg(test)]
mod tests;
