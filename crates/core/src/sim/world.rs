//! The truth simulator: the UAV, its pan-tilt camera, the target, the
//! detector and the sensors, stepped in simulated time.
//!
//! - UAV: a unicycle at constant airspeed and altitude (Eq. 1) whose yaw rate
//!   follows the command through a first-order lag, banking in a coordinated
//!   turn `roll = atan(-V_t psi_dot / g)` (a right turn rolls positive); its
//!   ground velocity is `V_t (cos psi, sin psi) + w(t)`, with the air mass's
//!   velocity `w(t)` from `sim::wind` (mean, veer, strengthening, Dryden
//!   gusts) plus the older steady `uav.wind_mps`. Heading (where the body,
//!   and the camera, points) and course (where it goes) differ by the crab
//!   angle.
//! - Gimbal: commanded rates act after a delay, rate-limited; tilt stops at
//!   its mechanical range, pan is unlimited (wrapped to `(-pi, pi]`).
//! - Camera: frames captured at a fixed rate; the target's pixel is the truth
//!   projection through `geometry::world_from_camera` and
//!   `geometry::project` with the truth (miscalibrated) focal length, plus
//!   Gaussian noise and random dropouts; nothing when it is behind the
//!   camera or outside the image. Frames are delivered after a latency.
//! - Sensors: attitude with noise and bias, gimbal encoders with bias,
//!   airspeed, altitude, GPS with white noise and a Gauss-Markov drift; when
//!   the scenario says they exist, the ground velocity (white noise) and the
//!   autopilot's wind estimate (the true air-mass velocity through a
//!   first-order lag, plus white noise).
//!
//! A real-time vehicle steps it like the closed-loop runner does:
//!
//! ```text
//! let mut world = World::new(&scenario, seed);
//! loop {
//!     world.advance(elapsed_wall_seconds);      // or up to world.next_delivery_t()
//!     for frame in world.take_frames() {        // oldest first
//!         publish(observation(&frame));         // what the station's controller needs
//!     }
//!     publish_state(world.sensors(), world.truth());
//!     if let Some(cmd) = received_command() { world.apply(&cmd); }
//! }
//! ```
//!
//! Everything is deterministic for a seed: each noise source draws from its
//! own `ChaCha8Rng` stream, so frames do not depend on how often a caller
//! reads [`World::sensors`]. This module is pure core: no clock, no I/O,
//! no tokio, zenoh or axum. It must not reach into the controller.

use crate::controller::{Command, Observation};
use crate::geometry::{self, Attitude, GimbalAngles, Pixel};
use crate::sim::scenario::{Scenario, ScenarioSpec};
use crate::sim::wind::Wind;
use crate::wire::{self, Pixels, State};
use nalgebra::Vector3;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use serde::Serialize;
use std::collections::VecDeque;

/// Standard gravity, m/s^2, for the coordinated-turn bank.
pub use crate::geometry::GRAVITY;

/// Longest internal integration step, seconds.
pub const SUBSTEP_S: f64 = 0.005;

/// Longest span one [`World::advance`] call integrates, seconds; a longer
/// request is cut to it (a caller's bad `dt` cannot stall the process).
pub const MAX_ADVANCE_S: f64 = 600.0;

/// Most gimbal commands waiting out their delay; older ones are dropped.
const MAX_PENDING: usize = 256;

/// Most captured frames waiting out their latency; older ones are dropped.
const MAX_IN_FLIGHT: usize = 256;

/// What the vehicle's sensors report at one instant (with their errors), plus
/// truth positions for the map. World frame ENU, radians, metres, m/s.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Sensors {
    /// Sample time, seconds on the truth clock.
    pub t: f64,
    /// Measured attitude (noise and bias included).
    pub attitude: Attitude,
    /// Gimbal encoder angles (bias included).
    pub gimbal: GimbalAngles,
    /// Measured airspeed `V_t`, m/s.
    pub airspeed: f64,
    /// Measured altitude above the target's ground `H`, metres.
    pub altitude: f64,
    /// GPS position `[x, y]`, metres ENU (noise and drift included).
    pub gps_xy: [f64; 2],
    /// True UAV position `[x, y]`, metres ENU (for the map, not the controller).
    pub truth_xy: [f64; 2],
    /// True target position `[x, y]`, metres ENU (for the map, not the controller).
    pub truth_target_xy: [f64; 2],
    /// Measured ground velocity `[east, north]`, m/s, when the vehicle has
    /// the sensor (`sensors.ground_velocity`).
    pub ground_velocity: Option<[f64; 2]>,
    /// The autopilot's wind estimate `[east, north]` (ENU m/s, blowing
    /// towards), when it makes one (`sensors.wind_estimate`).
    pub wind: Option<[f64; 2]>,
}

/// The true state at one instant. World frame ENU, radians, metres.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Truth {
    /// Truth time, seconds.
    pub t: f64,
    /// UAV position `[x, y]`, metres.
    pub uav_xy: [f64; 2],
    /// UAV heading `psi`, radians, counter-clockwise from east, wrapped to `(-pi, pi]`.
    pub yaw: f64,
    /// UAV roll, radians, positive right wing down (coordinated turn).
    pub roll: f64,
    /// UAV yaw rate `psi_dot`, rad/s.
    pub yaw_rate: f64,
    /// True gimbal angles, radians.
    pub gimbal: GimbalAngles,
    /// Target position `[x, y]`, metres.
    pub target_xy: [f64; 2],
    /// Target heading, radians, counter-clockwise from east.
    pub target_heading: f64,
    /// Target ground speed, m/s.
    pub target_speed: f64,
    /// `R`: true horizontal distance from the UAV to the target, metres.
    pub range_m: f64,
    /// Altitude above the target's ground, metres.
    pub altitude: f64,
    /// The air mass's velocity `w` `[east, north]`, m/s (blowing towards).
    pub wind: [f64; 2],
    /// The UAV's ground velocity `V_t (cos psi, sin psi) + w`, ENU m/s.
    pub ground_velocity: [f64; 2],
}

/// One camera frame as the vehicle delivers it: the detection and the sensor
/// readings at capture time.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Frame {
    /// Capture time, seconds on the truth clock.
    pub capture_t: f64,
    /// The detected target centre `(u1, v1)`, pixels from the image centre,
    /// or `None` (not visible, or dropped by the detector).
    pub pixel: Option<Pixel>,
    /// The focal length the vehicle reports (the nominal one), pixels.
    pub focal_px: f64,
    /// Image width, pixels.
    pub width: u32,
    /// Image height, pixels.
    pub height: u32,
    /// The sensor readings at capture time.
    pub sensors: Sensors,
    /// The truth at capture time (for metrics; a controller must not read it).
    pub truth: Truth,
    /// Whether the target truly projected inside the image (before dropouts).
    pub in_image: bool,
}

impl Sensors {
    /// The `state` message of a vehicle with these readings, stamped `t`
    /// (its map position from GPS, the truth target for the dashboard, and
    /// the air data only when the scenario gives the vehicle the sensor:
    /// `sensors.ground_velocity`, `sensors.wind_estimate`).
    pub fn wire_state(&self, t: f64, failsafe: bool) -> State {
        State {
            schema: wire::SCHEMA,
            t,
            roll: self.attitude.roll,
            pitch: self.attitude.pitch,
            yaw: self.attitude.yaw,
            pan: self.gimbal.pan,
            tilt: self.gimbal.tilt,
            airspeed: self.airspeed,
            altitude: self.altitude,
            x: Some(self.gps_xy[0]),
            y: Some(self.gps_xy[1]),
            target_x: Some(self.truth_target_xy[0]),
            target_y: Some(self.truth_target_xy[1]),
            failsafe: Some(failsafe),
            ground_vx: self.ground_velocity.map(|v| v[0]),
            ground_vy: self.ground_velocity.map(|v| v[1]),
            wind_x: self.wind.map(|w| w[0]),
            wind_y: self.wind.map(|w| w[1]),
            ..State::default()
        }
    }
}

impl Frame {
    /// The `pixels` message of this frame, numbered `seq`.
    pub fn wire_pixels(&self, seq: u64) -> Pixels {
        Pixels {
            schema: wire::SCHEMA,
            t: self.capture_t,
            seq,
            detected: self.pixel.is_some(),
            u: self.pixel.map(|p| p.u),
            v: self.pixel.map(|p| p.v),
            f: self.focal_px,
            width: self.width,
            height: self.height,
        }
    }

    /// The `state` message that goes with this frame: the readings at its
    /// capture time.
    pub fn wire_state(&self) -> State {
        self.sensors.wire_state(self.capture_t, false)
    }
}

/// The controller's input from a frame: the detection, the measured attitude
/// and gimbal angles, airspeed and altitude at capture time, and the GPS
/// position (which only PBVS uses).
pub fn observation(frame: &Frame) -> Observation {
    Observation::from_wire(&frame.wire_state(), &frame.wire_pixels(0))
}

#[derive(Debug, Clone, Copy)]
struct Pending {
    at: f64,
    pan_rate: f64,
    tilt_rate: f64,
}

/// The truth world of one scenario and seed.
#[derive(Debug, Clone)]
pub struct World {
    spec: ScenarioSpec,
    airspeed: f64,
    altitude: f64,
    yaw_limit: f64,
    focal_true: f64,
    t: f64,
    x: f64,
    y: f64,
    yaw: f64,
    yaw_rate: f64,
    yaw_cmd: f64,
    gimbal: GimbalAngles,
    gimbal_rate: (f64, f64),
    pending: VecDeque<Pending>,
    target: [f64; 2],
    target_heading: f64,
    frame_index: u64,
    in_flight: VecDeque<Frame>,
    gps_drift: [f64; 2],
    gps_drift_t: f64,
    rng_camera: ChaCha8Rng,
    rng_frame_sensors: ChaCha8Rng,
    rng_live: ChaCha8Rng,
    rng_gps: ChaCha8Rng,
    wind: Wind,
    /// The air-mass velocity at `t`, ENU m/s.
    wind_now: [f64; 2],
    /// The autopilot's lagged wind estimate (before its noise), ENU m/s.
    wind_lagged: [f64; 2],
    rng_air_frame: ChaCha8Rng,
    rng_air_live: ChaCha8Rng,
}

fn rng_stream(seed: u64, stream: u64) -> ChaCha8Rng {
    let mut r = ChaCha8Rng::seed_from_u64(seed);
    r.set_stream(stream);
    r
}

fn gauss(rng: &mut ChaCha8Rng, sigma: f64) -> f64 {
    if sigma <= 0.0 {
        return 0.0;
    }
    let z: f64 = StandardNormal.sample(rng);
    sigma * z
}

impl World {
    /// The world at time 0 of `scenario`, with every random draw seeded from
    /// `seed`.
    pub fn new(scenario: &Scenario, seed: u64) -> World {
        let spec = scenario.spec().clone();
        let airspeed = scenario.airspeed_mps();
        let altitude = scenario.altitude_m();
        let yaw_limit = spec.uav.yaw_rate_limit.unwrap_or(spec.params.uav.yaw_rate_max);
        let focal_true = spec.params.camera.focal_px * (1.0 + spec.camera.focal_error);
        let [x, y] = spec.uav.position_m;
        let yaw = geometry::wrap_pi(spec.uav.yaw_rad);
        let target = spec.target.position_m;
        let [tlo, thi] = spec.gimbal.tilt_range_rad;
        let gimbal = match spec.gimbal.initial_rad {
            Some([pan, tilt]) => GimbalAngles {
                pan: geometry::wrap_pi(pan),
                tilt: tilt.clamp(tlo, thi),
            },
            None => {
                let (dx, dy) = (target[0] - x, target[1] - y);
                let ground = dx.hypot(dy);
                GimbalAngles {
                    pan: geometry::wrap_pi(dy.atan2(dx) - yaw),
                    tilt: (-(altitude.atan2(ground))).clamp(tlo, thi),
                }
            }
        };
        let target_heading = spec.target.heading_rad;
        let mut wind = Wind::new(&spec.wind, spec.duration_s, altitude, airspeed, rng_stream(seed, 5));
        let w0 = wind.at(0.0);
        let wind_now = [w0[0] + spec.uav.wind_mps[0], w0[1] + spec.uav.wind_mps[1]];
        let mut world = World {
            spec,
            airspeed,
            altitude,
            yaw_limit,
            focal_true,
            t: 0.0,
            x,
            y,
            yaw,
            yaw_rate: 0.0,
            yaw_cmd: 0.0,
            gimbal,
            gimbal_rate: (0.0, 0.0),
            pending: VecDeque::new(),
            target,
            target_heading,
            frame_index: 0,
            in_flight: VecDeque::new(),
            gps_drift: [0.0, 0.0],
            gps_drift_t: 0.0,
            rng_camera: rng_stream(seed, 1),
            rng_frame_sensors: rng_stream(seed, 2),
            rng_live: rng_stream(seed, 3),
            rng_gps: rng_stream(seed, 4),
            wind,
            wind_now,
            wind_lagged: wind_now,
            rng_air_frame: rng_stream(seed, 6),
            rng_air_live: rng_stream(seed, 7),
        };
        let sigma = world.spec.sensors.gps_drift_m;
        world.gps_drift = [gauss(&mut world.rng_gps, sigma), gauss(&mut world.rng_gps, sigma)];
        world
    }

    /// Member `member` of a team in the world of `scenario` and `seed`
    /// (`sim::team`): the same air mass (the wind's draws from `seed`) and
    /// target script, its own sensor, GPS and camera noise. Member 0's world
    /// is `World::new(scenario, seed)`.
    pub fn member(scenario: &Scenario, seed: u64, member: u64) -> World {
        let mut w = World::new(scenario, seed.wrapping_add(member.wrapping_mul(0x9E37_79B9_7F4A_7C15)));
        let wind = Wind::new(
            &w.spec.wind,
            w.spec.duration_s,
            w.altitude,
            w.airspeed,
            rng_stream(seed, 5),
        );
        w.wind = wind;
        let w0 = w.wind.at(0.0);
        w.wind_now = [w0[0] + w.spec.uav.wind_mps[0], w0[1] + w.spec.uav.wind_mps[1]];
        w.wind_lagged = w.wind_now;
        w
    }

    /// The truth clock, seconds.
    pub fn time(&self) -> f64 {
        self.t
    }

    /// The scenario spec the world runs.
    pub fn spec(&self) -> &ScenarioSpec {
        &self.spec
    }

    /// Apply a command from now on: the yaw rate (rad/s) feeds the airframe's
    /// lag at once, clamped to the airframe's limit; the pan and tilt rates
    /// (rad/s) act after the gimbal's delay, clamped to its rate limits. A
    /// command with any non-finite field is ignored.
    pub fn apply(&mut self, cmd: &Command) {
        if !(cmd.yaw_rate.is_finite() && cmd.pan_rate.is_finite() && cmd.tilt_rate.is_finite()) {
            return;
        }
        self.yaw_cmd = cmd.yaw_rate.clamp(-self.yaw_limit, self.yaw_limit);
        let g = &self.spec.gimbal;
        let p = Pending {
            at: self.t + g.delay_s,
            pan_rate: cmd.pan_rate.clamp(-g.pan_rate_max, g.pan_rate_max),
            tilt_rate: cmd.tilt_rate.clamp(-g.tilt_rate_max, g.tilt_rate_max),
        };
        if self.pending.len() >= MAX_PENDING {
            self.pending.pop_front();
        }
        self.pending.push_back(p);
        self.activate_pending();
    }

    fn activate_pending(&mut self) {
        while let Some(p) = self.pending.front() {
            if p.at <= self.t + 1e-12 {
                self.gimbal_rate = (p.pan_rate, p.tilt_rate);
                self.pending.pop_front();
            } else {
                break;
            }
        }
    }

    /// Time of the next capture, seconds.
    fn next_capture_t(&self) -> f64 {
        self.frame_index as f64 / self.spec.camera.rate_hz
    }

    /// When the next frame will be delivered (capture time plus latency),
    /// seconds on the truth clock. A runner advances to it, then calls
    /// [`World::take_frames`].
    pub fn next_delivery_t(&self) -> f64 {
        match self.in_flight.front() {
            Some(f) => f.capture_t + self.spec.camera.latency_s,
            None => self.next_capture_t() + self.spec.camera.latency_s,
        }
    }

    /// Integrate the truth by `dt` seconds, in substeps of at most
    /// [`SUBSTEP_S`], capturing every frame whose time falls in the span
    /// (`dt = 0` captures a frame due now). A non-finite or negative `dt`
    /// does nothing; one above [`MAX_ADVANCE_S`] is cut to it.
    pub fn advance(&mut self, dt: f64) {
        if !dt.is_finite() || dt < 0.0 {
            return;
        }
        // A frame due exactly now is captured even by `advance(0.0)`.
        self.capture_due();
        let end = self.t + dt.min(MAX_ADVANCE_S);
        while self.t < end - 1e-12 {
            let mut next = end.min(self.next_capture_t());
            if let Some(p) = self.pending.front() {
                next = next.min(p.at);
            }
            if next <= self.t {
                next = end.min(self.t + SUBSTEP_S);
            }
            self.integrate_to(next);
            self.activate_pending();
            self.capture_due();
        }
    }

    fn capture_due(&mut self) {
        while self.next_capture_t() <= self.t + 1e-9 {
            let frame = self.capture();
            if self.in_flight.len() >= MAX_IN_FLIGHT {
                self.in_flight.pop_front();
            }
            self.in_flight.push_back(frame);
            self.frame_index += 1;
        }
    }

    fn integrate_to(&mut self, t_end: f64) {
        while self.t < t_end - 1e-12 {
            let h = (t_end - self.t).min(SUBSTEP_S);
            self.substep(h);
            self.t = if t_end - self.t - h < 1e-12 { t_end } else { self.t + h };
        }
    }

    fn substep(&mut self, h: f64) {
        // Yaw rate: exact first-order lag towards the command.
        let tau = self.spec.uav.yaw_lag_s;
        let r0 = self.yaw_rate;
        let c = self.yaw_cmd;
        let (r1, dpsi) = if tau <= 1e-9 {
            (c, c * h)
        } else {
            let e = (-h / tau).exp();
            (c + (r0 - c) * e, c * h + (r0 - c) * tau * (1.0 - e))
        };
        let psi_mid = self.yaw + 0.5 * dpsi;
        let [wx, wy] = self.wind_now;
        self.x += (self.airspeed * psi_mid.cos() + wx) * h;
        self.y += (self.airspeed * psi_mid.sin() + wy) * h;
        self.yaw = geometry::wrap_pi(self.yaw + dpsi);
        self.yaw_rate = r1;
        // Gimbal: the active rates, with tilt held at its stops.
        let [tlo, thi] = self.spec.gimbal.tilt_range_rad;
        self.gimbal.pan = geometry::wrap_pi(self.gimbal.pan + self.gimbal_rate.0 * h);
        self.gimbal.tilt = (self.gimbal.tilt + self.gimbal_rate.1 * h).clamp(tlo, thi);
        // Target: midpoint rule on its scripted speed and turn rate.
        let (v, w) = self.spec.target.motion_at(self.t + 0.5 * h);
        let mid = self.target_heading + 0.5 * w * h;
        self.target[0] += v * mid.cos() * h;
        self.target[1] += v * mid.sin() * h;
        self.target_heading = geometry::wrap_pi(self.target_heading + w * h);
        // Wind: the air mass at the step's end; the autopilot's estimate
        // lags it.
        let g = self.wind.at(self.t + h);
        let steady = self.spec.uav.wind_mps;
        self.wind_now = [g[0] + steady[0], g[1] + steady[1]];
        let lag = self.spec.sensors.wind_estimate_lag_s;
        let e = if lag <= 1e-9 { 0.0 } else { (-h / lag).exp() };
        for i in 0..2 {
            self.wind_lagged[i] = self.wind_now[i] + (self.wind_lagged[i] - self.wind_now[i]) * e;
        }
    }

    /// The UAV's true ground velocity now, ENU m/s.
    fn ground_velocity(&self) -> [f64; 2] {
        let (s, c) = self.yaw.sin_cos();
        [
            self.airspeed * c + self.wind_now[0],
            self.airspeed * s + self.wind_now[1],
        ]
    }

    /// The true roll of a coordinated turn at the current yaw rate, radians.
    fn roll(&self) -> f64 {
        geometry::coordinated_roll(self.yaw_rate, self.airspeed)
    }

    fn true_attitude(&self) -> Attitude {
        Attitude {
            roll: self.roll(),
            pitch: 0.0,
            yaw: self.yaw,
        }
    }

    /// The truth now.
    pub fn truth(&self) -> Truth {
        let (speed, _) = self.spec.target.motion_at(self.t);
        Truth {
            t: self.t,
            uav_xy: [self.x, self.y],
            yaw: self.yaw,
            roll: self.roll(),
            yaw_rate: self.yaw_rate,
            gimbal: self.gimbal,
            target_xy: self.target,
            target_heading: self.target_heading,
            target_speed: speed,
            range_m: (self.target[0] - self.x).hypot(self.target[1] - self.y),
            altitude: self.altitude,
            wind: self.wind_now,
            ground_velocity: self.ground_velocity(),
        }
    }

    fn advance_gps_drift(&mut self) {
        let s = &self.spec.sensors;
        let dt = self.t - self.gps_drift_t;
        if dt <= 0.0 {
            return;
        }
        let phi = (-dt / s.gps_drift_time_s).exp();
        let q = s.gps_drift_m * (1.0 - phi * phi).max(0.0).sqrt();
        for d in &mut self.gps_drift {
            *d = phi * *d + gauss(&mut self.rng_gps, q);
        }
        self.gps_drift_t = self.t;
    }

    fn sample_sensors(&mut self, live: bool) -> Sensors {
        self.advance_gps_drift();
        let s = self.spec.sensors.clone();
        let truth_att = self.true_attitude();
        let rng = if live {
            &mut self.rng_live
        } else {
            &mut self.rng_frame_sensors
        };
        let attitude = Attitude {
            roll: truth_att.roll + s.attitude_bias_rad[0] + gauss(rng, s.attitude_noise_rad[0]),
            pitch: truth_att.pitch + s.attitude_bias_rad[1] + gauss(rng, s.attitude_noise_rad[1]),
            yaw: geometry::wrap_pi(truth_att.yaw + s.attitude_bias_rad[2] + gauss(rng, s.attitude_noise_rad[2])),
        };
        let gimbal = GimbalAngles {
            pan: geometry::wrap_pi(self.gimbal.pan + s.gimbal_bias_rad[0]),
            tilt: self.gimbal.tilt + s.gimbal_bias_rad[1],
        };
        let airspeed = (self.airspeed + gauss(rng, s.airspeed_noise_mps)).max(1.0);
        let altitude = (self.altitude + gauss(rng, s.altitude_noise_m)).max(1.0);
        let gps_xy = [
            self.x + self.gps_drift[0] + gauss(rng, s.gps_noise_m),
            self.y + self.gps_drift[1] + gauss(rng, s.gps_noise_m),
        ];
        // The air data draw from their own streams, so enabling them does
        // not change any other reading.
        let v = self.ground_velocity();
        let air = if live {
            &mut self.rng_air_live
        } else {
            &mut self.rng_air_frame
        };
        let ground_velocity = s.ground_velocity.then(|| {
            let n = s.ground_velocity_noise_mps;
            [v[0] + gauss(air, n), v[1] + gauss(air, n)]
        });
        let wind = s.wind_estimate.then(|| {
            let n = s.wind_estimate_noise_mps;
            [self.wind_lagged[0] + gauss(air, n), self.wind_lagged[1] + gauss(air, n)]
        });
        Sensors {
            t: self.t,
            attitude,
            gimbal,
            airspeed,
            altitude,
            gps_xy,
            truth_xy: [self.x, self.y],
            truth_target_xy: self.target,
            ground_velocity,
            wind,
        }
    }

    /// What the sensors report now (its own noise stream: calling it does not
    /// change the frames).
    pub fn sensors(&mut self) -> Sensors {
        self.sample_sensors(true)
    }

    /// The true pixel of the target in the truth camera (miscalibrated focal
    /// length), or `None` when it is behind the camera.
    fn true_pixel(&self) -> Option<Pixel> {
        let r = geometry::world_from_camera(self.true_attitude(), self.gimbal);
        let d = Vector3::new(self.target[0] - self.x, self.target[1] - self.y, -self.altitude);
        geometry::project(r.transpose() * d, self.focal_true)
    }

    fn capture(&mut self) -> Frame {
        // Integration lands exactly on capture times; stamp the nominal one.
        let capture_t = self.next_capture_t();
        let (w, h) = (self.spec.params.camera.width_px, self.spec.params.camera.height_px);
        let (half_w, half_h) = (f64::from(w) / 2.0, f64::from(h) / 2.0);
        let inside = |p: Pixel| p.u.abs() <= half_w && p.v.abs() <= half_h;
        let truth_px = self.true_pixel();
        let in_image = truth_px.is_some_and(inside);
        let cam = self.spec.camera.clone();
        // Draw the noise every frame, seen or not, so the streams stay aligned.
        let nu = gauss(&mut self.rng_camera, cam.pixel_noise_px);
        let nv = gauss(&mut self.rng_camera, cam.pixel_noise_px);
        let drop: f64 = self.rng_camera.random();
        let pixel = match truth_px {
            Some(p) if in_image && drop >= cam.dropout_prob => {
                Some(Pixel::new(p.u + nu, p.v + nv)).filter(|q| inside(*q))
            }
            _ => None,
        };
        let sensors = self.sample_sensors(false);
        Frame {
            capture_t,
            pixel,
            focal_px: self.spec.params.camera.focal_px,
            width: w,
            height: h,
            sensors,
            truth: self.truth(),
            in_image,
        }
    }

    /// Frames whose delivery time (capture + latency) has come, oldest first.
    pub fn take_frames(&mut self) -> Vec<Frame> {
        let latency = self.spec.camera.latency_s;
        let mut out = Vec::new();
        while let Some(f) = self.in_flight.front() {
            if f.capture_t + latency <= self.t + 1e-9 {
                if let Some(f) = self.in_flight.pop_front() {
                    out.push(f);
                }
            } else {
                break;
            }
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sim::scenario::Scenario;
    use std::f64::consts::PI;

    fn scenario(extra: &str) -> Scenario {
        let text = format!("duration_s = 30.0\n{extra}\n[target]\n");
        Scenario::from_toml(&text, "input", "t").unwrap()
    }

    #[test]
    fn starts_looking_at_the_target_and_detects_it() {
        let s = scenario(
            "[sensors]\nattitude_bias_rad = [0.0, 0.0, 0.0]\n[camera]\ndropout_prob = 0.0\npixel_noise_px = 0.0\nfocal_error = 0.0",
        );
        let mut w = World::new(&s, 1);
        w.advance(0.1);
        let frames = w.take_frames();
        assert!(!frames.is_empty());
        let p = frames[0].pixel.unwrap();
        assert!(p.norm() < 1e-6, "{p:?}");
        assert!((frames[0].truth.range_m - 85.0).abs() < 1e-9);
    }

    #[test]
    fn right_turn_rolls_right_and_follows_the_lag() {
        let s = scenario("");
        let mut w = World::new(&s, 1);
        w.apply(&Command {
            yaw_rate: -0.3,
            pan_rate: 0.0,
            tilt_rate: 0.0,
        });
        w.advance(0.3);
        let t = w.truth();
        // One time constant: 63% of the command.
        assert!(
            (t.yaw_rate + 0.3 * (1.0 - (-1.0f64).exp())).abs() < 1e-6,
            "{}",
            t.yaw_rate
        );
        assert!(t.roll > 0.0);
        w.advance(5.0);
        let t = w.truth();
        assert!((t.roll - (16.0 * 0.3 / GRAVITY).atan()).abs() < 1e-3);
    }

    #[test]
    fn frames_arrive_at_the_rate_after_the_latency() {
        let s = scenario("");
        let mut w = World::new(&s, 7);
        w.advance(0.059);
        assert!(w.take_frames().is_empty());
        w.advance(1.0 - 0.059);
        let frames = w.take_frames();
        // Captures at 0, 1/16, ..., up to 0.94 s arrive by 1.0 s: 16 frames.
        assert_eq!(frames.len(), 16);
        for (i, f) in frames.iter().enumerate() {
            assert!((f.capture_t - i as f64 / 16.0).abs() < 1e-12);
        }
    }

    #[test]
    fn same_seed_same_frames_whatever_the_sensor_reads() {
        let s = scenario("");
        let mut a = World::new(&s, 42);
        let mut b = World::new(&s, 42);
        for _ in 0..50 {
            a.advance(0.0625);
            b.advance(0.0625);
            let _ = b.sensors();
        }
        assert_eq!(a.take_frames(), b.take_frames());
        let mut c = World::new(&s, 43);
        c.advance(50.0 * 0.0625);
        assert_ne!(a.sensors().gps_xy, c.sensors().gps_xy);
    }

    #[test]
    fn bad_commands_and_steps_change_nothing_dangerous() {
        let s = scenario("");
        let mut w = World::new(&s, 3);
        w.apply(&Command {
            yaw_rate: f64::NAN,
            pan_rate: 1.0,
            tilt_rate: 1.0,
        });
        w.advance(f64::INFINITY);
        w.advance(-1.0);
        assert_eq!(w.time(), 0.0);
        w.apply(&Command {
            yaw_rate: 100.0,
            pan_rate: -100.0,
            tilt_rate: -100.0,
        });
        w.advance(3.0);
        let t = w.truth();
        assert!(t.yaw_rate.abs() <= 0.5 + 1e-12);
        assert!(t.gimbal.tilt >= -1.55 - 1e-12);
        assert!(t.gimbal.pan.abs() <= PI);
    }

    #[test]
    fn the_wind_carries_the_uav_and_heading_and_course_differ_by_the_crab() {
        let s = scenario(
            "[uav]\nyaw_rad = 0.0\nyaw_lag_s = 0.0\n[wind]\nspeed_mps = 8.0\nfrom_deg = 180.0\n[sensors]\nground_velocity = true\nwind_estimate = true\nwind_estimate_noise_mps = 0.0\nground_velocity_noise_mps = 0.0\nairspeed_noise_mps = 0.0",
        );
        let mut w = World::new(&s, 1);
        let start = w.truth().uav_xy;
        w.advance(10.0);
        let t = w.truth();
        // Heading east at 16 m/s through air that moves north at 8 m/s.
        assert!((t.uav_xy[0] - start[0] - 160.0).abs() < 1e-6, "{:?}", t.uav_xy);
        assert!((t.uav_xy[1] - start[1] - 80.0).abs() < 1e-6, "{:?}", t.uav_xy);
        assert!(t.yaw.abs() < 1e-12);
        let course = t.ground_velocity[1].atan2(t.ground_velocity[0]);
        assert!((course - 0.5f64.atan()).abs() < 1e-12, "crab {course}");
        let sensed = w.sensors();
        assert_eq!(sensed.ground_velocity, Some(t.ground_velocity));
        let est = sensed.wind.unwrap();
        assert!(est[0].abs() < 1e-9 && (est[1] - 8.0).abs() < 1e-9, "{est:?}");
        let obs = observation(&w.take_frames()[0]);
        assert!(obs.ground_velocity.is_some() && obs.wind.is_some());
    }

    #[test]
    fn the_air_data_sensors_do_not_change_the_frames() {
        let base = "[wind]\nspeed_mps = 5.0\nturbulence = \"moderate\"\n";
        let plain = scenario(base);
        let sensed = scenario(&format!(
            "{base}[sensors]\nground_velocity = true\nwind_estimate = true"
        ));
        let (mut a, mut b) = (World::new(&plain, 9), World::new(&sensed, 9));
        a.advance(3.0);
        b.advance(3.0);
        let (fa, fb) = (a.take_frames(), b.take_frames());
        assert_eq!(fa.len(), fb.len());
        for (x, y) in fa.iter().zip(&fb) {
            assert_eq!(x.pixel, y.pixel);
            assert_eq!(x.truth, y.truth);
            assert_eq!(x.sensors.gps_xy, y.sensors.gps_xy);
            assert!(x.sensors.wind.is_none() && y.sensors.wind.is_some());
        }
    }
}
