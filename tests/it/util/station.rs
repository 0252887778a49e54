//! The station and hand-driven vehicles in the test process: a station on
//! a free loopback port, a vehicle that publishes hand-written `state` and
//! `pixels` and hears every `cmd`, and the messages it sends.

use keepsight::session::{SessionParams, free_loopback_endpoint};
use keepsight::station::{Station, StationConfig, StationHandle};
use keepsight::telemetry::Fleet;
use keepsight::wire::keys::Keys;
use keepsight::wire::{self, Cmd, Pixels, State};
use std::sync::Arc;
use std::time::{Duration, Instant};
use tokio::sync::mpsc;

/// A station on a free loopback port; returns it, its fleet and its endpoint.
pub async fn start_station(prefix: &str, tweak: impl Fn(&mut StationConfig)) -> (StationHandle, Arc<Fleet>, String) {
    let mut last_err = None;
    for _ in 0..5 {
        let endpoint = free_loopback_endpoint().unwrap();
        let mut config = StationConfig {
            prefix: prefix.to_owned(),
            zenoh: SessionParams::listening_on(&endpoint),
            ..StationConfig::default()
        };
        tweak(&mut config);
        let fleet = Fleet::new(256, 256);
        match Station::start(config, fleet.clone()).await {
            Ok(h) => return (h, fleet, endpoint),
            Err(e) => last_err = Some(e),
        }
    }
    panic!("cannot start a station: {last_err:?}");
}

/// A state message: wings level, gimbal in the ideal state, at time `t`.
pub fn state_msg(t: f64) -> State {
    State {
        schema: 1,
        t,
        roll: 0.0,
        pitch: 0.0,
        yaw: 1.0,
        pan: -std::f64::consts::FRAC_PI_2,
        tilt: -(50.0f64 / 70.0).atan(),
        airspeed: 16.0,
        altitude: 50.0,
        x: Some(0.0),
        y: Some(0.0),
        target_x: None,
        target_y: None,
        failsafe: None,
        ..State::default()
    }
}

/// A frame at `t`, detected at (40, -20) px or not.
pub fn pixels_msg(t: f64, seq: u64, detected: bool) -> Pixels {
    Pixels {
        schema: 1,
        t,
        seq,
        detected,
        u: detected.then_some(40.0),
        v: detected.then_some(-20.0),
        f: 700.0,
        width: 1280,
        height: 720,
    }
}

/// A hand-driven vehicle: its own session (any config), its token, state
/// and frame publication, and every command it hears with its arrival time.
pub struct RawVehicle {
    pub session: zenoh::Session,
    pub keys: Keys,
    pub id: String,
    /// The liveliness token; drop it (`token.take()`) to vanish.
    pub token: Option<zenoh::liveliness::LivelinessToken>,
    pub cmds: mpsc::Receiver<(Cmd, Instant)>,
    pub t: f64,
    pub seq: u64,
}

impl RawVehicle {
    /// Open `params`, subscribe to `PREFIX/uav/ID/cmd`, declare the token.
    pub async fn new(params: &SessionParams, prefix: &str, id: &str) -> Self {
        let session = params.open().await.expect("vehicle session");
        let keys = Keys::new(prefix).unwrap();
        let (tx, cmds) = mpsc::channel(4096);
        session
            .declare_subscriber(keys.cmd(id))
            .callback(move |s| {
                if let Ok(c) = wire::decode_cmd(&s.payload().to_bytes()) {
                    let _ = tx.try_send((c, Instant::now()));
                }
            })
            .background()
            .await
            .unwrap();
        let token = session.liveliness().declare_token(keys.alive(id)).await.unwrap();
        Self {
            session,
            keys,
            id: id.to_owned(),
            token: Some(token),
            cmds,
            t: 0.0,
            seq: 0,
        }
    }

    /// One 20 ms pass: a state (if `state`), and on every third pass a
    /// frame with `detected(seq)`. Returns the frame's seq if one was sent.
    pub async fn pass(&mut self, i: usize, state: bool, detected: impl Fn(u64) -> bool) -> Option<u64> {
        self.t += 0.02;
        if state {
            let _ = self
                .session
                .put(self.keys.state(&self.id), wire::encode(&state_msg(self.t)))
                .await;
        }
        let mut sent = None;
        if i % 3 == 2 {
            self.seq += 1;
            let p = pixels_msg(self.t - 0.005, self.seq, detected(self.seq));
            let _ = self.session.put(self.keys.pixels(&self.id), wire::encode(&p)).await;
            sent = Some(self.seq);
        }
        tokio::time::sleep(Duration::from_millis(20)).await;
        sent
    }

    /// `seconds` of state at 50 Hz and frames at ~16 Hz.
    pub async fn fly(&mut self, seconds: f64, detected: bool) {
        let n = (seconds * 50.0).round() as usize;
        for i in 0..n {
            self.pass(i, true, |_| detected).await;
        }
    }

    /// Put `bytes` on `key` from this vehicle's session.
    pub async fn put_raw(&self, key: String, bytes: Vec<u8>) {
        self.session.put(key, bytes).await.unwrap();
    }

    /// Every command received so far, without the arrival times.
    pub fn drain_cmds(&mut self) -> Vec<Cmd> {
        self.drain().into_iter().map(|(c, _)| c).collect()
    }

    /// Every command received so far.
    pub fn drain(&mut self) -> Vec<(Cmd, Instant)> {
        let mut out = Vec::new();
        while let Ok(c) = self.cmds.try_recv() {
            out.push(c);
        }
        out
    }
}

/// Nothing vehicle `id` sent was refused. Faster than real time on a
/// loaded machine the station may drop a frame that a newer one overtook
/// before its turn, or one that waited too long (`station:superseded`,
/// `station:late`: counted, never answered late); those are the station's
/// own overload protection, not a refusal of what was sent.
pub fn assert_nothing_refused(fleet: &Fleet, id: &str) {
    let ops = fleet.ops();
    let (_, o) = ops.iter().find(|(v, _)| v.id == id).unwrap();
    let refused: u64 = o
        .rejections
        .iter()
        .filter(|(k, _)| !matches!(k.as_str(), "station:superseded" | "station:late"))
        .map(|(_, n)| n)
        .sum();
    assert_eq!(refused, 0, "{id}: {:?}", o.rejections);
}
