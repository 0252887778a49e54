//! One vehicle's task: the control loop (`control::VehicleLoop`) between
//! its queue and its publishers. It decodes nothing itself and decides
//! nothing: it hands each message to the loop and carries out the effects.

use super::context::{VehicleContext, VehicleMsg};
use super::inbox::FrameSlot;
use crate::control::{Effect, Membership, RejectKind, Rejection, Slots, Source, VehicleLoop};
use crate::record::Event;
use crate::wire;
use crate::wire::keys::Topic;
use std::sync::Arc;
use std::sync::atomic::Ordering;
use std::time::Duration;
use tokio::sync::{mpsc, watch};
use zenoh::bytes::Encoding;
use zenoh::qos::{CongestionControl, Priority};

/// A vehicle task's state: the loop, and the I/O around it.
struct Vehicle {
    id: String,
    ctx: Arc<VehicleContext>,
    lp: VehicleLoop,
    effects: Vec<Effect>,
    cmd_pub: zenoh::pubsub::Publisher<'static>,
    status_pub: zenoh::pubsub::Publisher<'static>,
    /// This station's claim token for the vehicle, while it owns or
    /// commands it.
    claim: Option<zenoh::liveliness::LivelinessToken>,
    forget: bool,
}

/// Run vehicle `id`'s loop until the station stops or the loop forgets
/// the vehicle; true when the vehicle is to be forgotten (the router then
/// drops its queue and its row).
/// The longest a vehicle's task sleeps without ticking its loop, seconds,
/// whatever [`VehicleLoop::next_deadline`] says.
const MAX_IDLE_S: f64 = 1.0;

pub(super) async fn vehicle_task(
    ctx: Arc<VehicleContext>,
    id: String,
    mut rx: mpsc::Receiver<VehicleMsg>,
    frame: Arc<FrameSlot>,
    mut stop: watch::Receiver<bool>,
) -> bool {
    let cmd_pub = ctx
        .session
        .declare_publisher(ctx.keys.cmd(&id))
        .encoding(Encoding::APPLICATION_JSON)
        .congestion_control(CongestionControl::Block)
        .priority(Priority::RealTime)
        .express(true)
        .await;
    let status_pub = ctx
        .session
        .declare_publisher(ctx.keys.status(&id))
        .encoding(Encoding::APPLICATION_JSON)
        .await;
    let (cmd_pub, status_pub) = match (cmd_pub, status_pub) {
        (Ok(c), Ok(s)) => (c, s),
        (Err(e), _) | (_, Err(e)) => {
            tracing::error!(%id, "cannot declare the vehicle's publishers: {e}");
            return true;
        }
    };
    ctx.fleet.register(&id, ctx.config.method.as_str());
    tracing::info!(%id, "vehicle discovered");
    let mut effects = Vec::new();
    let lp = VehicleLoop::new(
        &id,
        ctx.config.loop_config(),
        ctx.config.params.clone(),
        ctx.now(),
        &mut effects,
    );
    let mut v = Vehicle {
        id: id.clone(),
        ctx,
        lp,
        effects,
        cmd_pub,
        status_pub,
        claim: None,
        forget: false,
    };
    v.apply().await;
    while !v.forget {
        let wake = v.ctx.instant_at(v.lp.next_deadline().min(v.ctx.now() + MAX_IDLE_S));
        tokio::select! {
            // The queue first: the states that came before a frame are in
            // the history when the frame's turn comes.
            biased;
            m = rx.recv() => match m {
                Some(m) => v.handle(m).await,
                None => break,
            },
            () = frame.ready() => {
                if let Some((at, p)) = frame.take() {
                    v.frame(at, p).await;
                }
            }
            () = tokio::time::sleep_until(wake) => {
                let now = v.ctx.now();
                v.lp.tick(now, &mut v.effects);
                v.apply().await;
            }
            _ = stop.changed() => break,
        }
    }
    if !v.forget {
        let now = v.ctx.now();
        v.lp.flush_tally(now, &mut v.effects);
        v.apply().await;
    }
    v.ctx.slots.release(&v.id);
    if let Some(t) = v.claim.take() {
        let _ = t.undeclare().await;
    }
    let _ = v.cmd_pub.undeclare().await;
    let _ = v.status_pub.undeclare().await;
    v.forget
}

impl Vehicle {
    async fn handle(&mut self, m: VehicleMsg) {
        let now = self.ctx.now();
        let out = &mut self.effects;
        match m {
            VehicleMsg::Token(alive) => self.lp.on_token(now, alive, out),
            VehicleMsg::State(bytes) => self.lp.on_state_bytes(now, &bytes, out),
            VehicleMsg::Frame(bytes) => {
                // Not queued by the router (it decodes frames into the
                // slot); kept for completeness.
                match wire::decode_pixels(&bytes) {
                    Ok(p) => self.on_frame(now, None, p),
                    Err(e) => self.lp.reject(Rejection::decoding(Source::Pixels, &e), out),
                }
            }
            VehicleMsg::Oversized(topic, len) => {
                let source = if topic == Topic::Pixels {
                    Source::Pixels
                } else {
                    Source::State
                };
                self.lp.on_oversized(source, len, out);
            }
            VehicleMsg::Request(r) => {
                let reply = self
                    .lp
                    .configure(&r.change, out)
                    .and_then(|c| serde_json::to_value(c).map_err(|e| e.to_string()));
                let _ = r.reply.send(reply);
            }
        }
        self.apply().await;
    }

    /// A frame from the slot, which arrived at `at`: dropped and counted
    /// when it waited longer than `max_frame_age_ms`, else one step.
    async fn frame(&mut self, at: std::time::Instant, p: wire::Pixels) {
        let waited = at.elapsed();
        let limit = Duration::from_millis(self.ctx.config.max_frame_age_ms);
        if waited > limit {
            self.ctx.fleet.frame_waited(self.lp.id(), waited.as_secs_f64());
            self.ctx.frames.late.fetch_add(1, Ordering::Relaxed);
            let r = Rejection::new(
                Source::Station,
                RejectKind::Late,
                format!(
                    "pixels: waited {} ms for its turn (max_frame_age_ms {}): dropped, not answered late",
                    waited.as_millis(),
                    limit.as_millis()
                ),
            );
            self.lp.reject(r, &mut self.effects);
        } else {
            let now = self.ctx.now();
            self.on_frame(now, Some(waited.as_secs_f64()), p);
        }
        self.apply().await;
    }

    /// One step on frame `p`, which waited `waited` seconds for its turn
    /// in the frame slot (`None`: it came another way).
    fn on_frame(&mut self, now: f64, waited: Option<f64>, p: wire::Pixels) {
        self.ctx.fleet.frame_started(self.lp.id(), waited);
        let roster = self.ctx.roster.borrow().clone();
        let members = Membership {
            stations: &roster,
            unix_ms: unix_ms(),
            slots: &*self.ctx.slots,
        };
        self.lp.on_pixels(now, p, members, &mut self.effects);
    }

    /// Carry out the loop's effects, in order.
    async fn apply(&mut self) {
        // The buffer goes back afterwards: no allocation per message.
        let mut effects = std::mem::take(&mut self.effects);
        let id = self.id.as_str();
        for fx in effects.drain(..) {
            match fx {
                Effect::Command(cmd) => match self.cmd_pub.put(wire::encode(&cmd)).await {
                    Ok(()) => {
                        self.lp.command_sent(self.ctx.now());
                        self.ctx.record(id, || Event::Command(cmd));
                    }
                    Err(e) => tracing::warn!(%id, "cannot publish cmd: {e}"),
                },
                Effect::Status(status) => {
                    if let Err(e) = self.status_pub.put(wire::encode(&status)).await {
                        tracing::debug!(%id, "cannot publish status: {e}");
                    }
                }
                Effect::Record(event) => self.ctx.record(id, || event),
                Effect::Sample { sample, commanded } => {
                    self.ctx.record(id, || Event::Sample(sample.clone()));
                    self.ctx.fleet.record(id, *sample, commanded);
                }
                Effect::Fleet(update) => self.ctx.fleet_update(id, update),
                Effect::Claim(Some(term)) => {
                    // The new claim first, then the old one goes: the other
                    // stations never see this station without a claim.
                    let key = self.ctx.keys.claim(id, &self.ctx.config.name, term);
                    let previous = match self.ctx.session.liveliness().declare_token(key).await {
                        Ok(t) => self.claim.replace(t),
                        Err(e) => {
                            tracing::warn!(%id, "cannot declare the claim token: {e}");
                            None
                        }
                    };
                    if let Some(t) = previous {
                        let _ = t.undeclare().await;
                    }
                }
                Effect::Claim(None) => {
                    // No claim, no command slot (a stale vehicle gives its
                    // slot back at once).
                    self.ctx.slots.release(id);
                    if let Some(t) = self.claim.take() {
                        let _ = t.undeclare().await;
                    }
                }
                Effect::Forget => self.forget = true,
            }
        }
        self.effects = effects;
    }
}

/// Milliseconds since the Unix epoch (a claimed term starts here).
fn unix_ms() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| u64::try_from(d.as_millis()).unwrap_or(u64::MAX))
}
