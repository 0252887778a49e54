//! The bridge's latest readings of the autopilot and its gimbal, in
//! MAVLink's conventions as [`super::link`] decodes them, and the `state`
//! message they make (keepsight's frames, [`super::frames`]). Pure: the
//! caller passes each reading with its arrival instant; no I/O.

use super::frames;
use super::link::{Target, Telemetry};
use super::mount::{self, MountReport};
use crate::wire::{self, State};
use std::time::{Duration, Instant};

/// The latest readings of the autopilot and gimbal, MAVLink conventions.
#[derive(Debug, Default)]
pub struct Readings {
    pub(super) target: Option<Target>,
    pub(super) armed: bool,
    pub(super) custom_mode: Option<u32>,
    pub(super) last_heartbeat: Option<Instant>,
    pub(super) last_attitude: Option<Instant>,
    pub(super) attitude: Option<(f64, f64, f64, f64)>, // t, roll, pitch, yaw (NED)
    /// The roll's and the pitch's rates of change (Euler rates, not body
    /// rates), rad/s, from the same ATTITUDE; `None` if it had no rates.
    pub(super) lean_rates: Option<(f64, f64)>,
    pub(super) airspeed: Option<f64>,
    pub(super) relative_alt: Option<f64>,
    pub(super) alt_msl: Option<f64>,
    pub(super) latlon: Option<(f64, f64)>,
    pub(super) ground_velocity: Option<(f64, f64)>, // north, east
    pub(super) wind: Option<(f64, f64)>,            // north, east
    pub(super) local: Option<(f64, f64, f64)>,
    pub(super) global_origin: Option<(f64, f64)>,
    pub(super) global_xy: Option<(f64, f64)>,
    pub(super) gimbal: Option<([f64; 4], u16)>, // GIMBAL_DEVICE_ATTITUDE_STATUS q, flags
    /// That report and the one before it with their times and the
    /// aircraft's `(roll, pitch)` when each came: what a servo mount had
    /// levelled it with, and how it was moving ([`mount::servo_at`]).
    pub(super) servo_reports: (Option<mount::ServoReport>, Option<mount::ServoReport>),
    /// The mount's joint limits (GIMBAL_MANAGER_INFORMATION), when it sent
    /// them: a servo mount's joints are read and driven within them.
    pub(super) mount_limits: Option<mount::JointLimits>,
}

/// Heartbeats older than this mean the autopilot is gone: no setpoints.
pub const HEARTBEAT_TIMEOUT: Duration = Duration::from_secs(3);

/// The autopilot the bridge locked onto, and the senders it listens to: the
/// first autopilot HEARTBEAT locks its system and component; from then on
/// only that component's telemetry, acknowledgements and time are taken,
/// the gimbal's and the tracking camera's from components of the same
/// system (a MAVLink gimbal or camera is its own component). Everything
/// else (another vehicle on a shared router, a peripheral with an
/// autopilot-typed heartbeat, a GCS's ACKs) is dropped and counted.
#[derive(Debug, Default, Clone, Copy)]
pub struct SourceLock {
    locked: Option<(u8, u8)>,
}

impl SourceLock {
    /// Whether `t` from `from` (system, component) is taken; a first
    /// autopilot heartbeat locks.
    pub fn admit(&mut self, from: (u8, u8), t: &Telemetry) -> bool {
        if let (None, Telemetry::Heartbeat { .. }) = (self.locked, t) {
            self.locked = Some(from);
        }
        let Some(locked) = self.locked else { return false };
        match t {
            Telemetry::Gimbal { .. }
            | Telemetry::GimbalManager { .. }
            | Telemetry::GimbalLimits { .. }
            | Telemetry::CameraTracking { .. } => from.0 == locked.0,
            _ => from == locked,
        }
    }

    /// The autopilot locked onto, if any.
    pub fn locked(&self) -> Option<(u8, u8)> {
        self.locked
    }
}

impl Readings {
    /// Take reading `t`, arrived at `at`.
    pub fn apply(&mut self, t: Telemetry, at: Instant) {
        match t {
            Telemetry::Heartbeat {
                system,
                component,
                armed,
                custom_mode,
                ..
            } => {
                self.target = Some(Target { system, component });
                self.armed = armed;
                self.custom_mode = Some(custom_mode);
                self.last_heartbeat = Some(at);
            }
            Telemetry::Attitude {
                time_boot_s,
                roll,
                pitch,
                yaw,
                rates,
            } => {
                self.attitude = Some((time_boot_s, roll, pitch, yaw));
                self.lean_rates = rates.map(|body| frames::euler_rates(roll, pitch, body));
                self.last_attitude = Some(at);
            }
            Telemetry::Airspeed(v) => self.airspeed = Some(v),
            Telemetry::GlobalPosition {
                lat_deg,
                lon_deg,
                alt_msl_m,
                relative_alt_m,
                v_north,
                v_east,
            } => {
                self.relative_alt = Some(relative_alt_m);
                self.alt_msl = Some(alt_msl_m);
                self.latlon = Some((lat_deg, lon_deg));
                self.ground_velocity = Some((v_north, v_east));
                let (lat0, lon0) = *self.global_origin.get_or_insert((lat_deg, lon_deg));
                self.global_xy = Some(frames::enu_offset(lat0, lon0, lat_deg, lon_deg));
            }
            Telemetry::Wind { north, east } => self.wind = Some((north, east)),
            Telemetry::LocalPosition { north, east, down } => self.local = Some((north, east, down)),
            Telemetry::Gimbal { q, flags, time_boot_s } => {
                self.gimbal = Some((q, flags));
                // Without its own time, a report counts as of the latest
                // attitude's: levelled anew, never carried forward.
                let latest = self.servo_reports.0;
                self.servo_reports = (
                    self.attitude.map(|(t, roll, pitch, _)| mount::ServoReport {
                        q,
                        lean: (roll, pitch),
                        t: time_boot_s.unwrap_or(t),
                    }),
                    latest.filter(|_| time_boot_s.is_some()),
                );
            }
            // The bridge takes the limits of its own mount only (`bridge`).
            Telemetry::GimbalManager { .. }
            | Telemetry::GimbalLimits { .. }
            | Telemetry::Ack { .. }
            | Telemetry::Timesync { .. }
            | Telemetry::TimesyncRequest { .. }
            | Telemetry::CameraTracking { .. } => {}
        }
    }

    /// The latest gimbal report as the mount would give it at the latest
    /// attitude's time: a servo mount's carried forward to it and levelled
    /// with it ([`mount::servo_at`]), any other as it came.
    fn gimbal_now(&self, mount: MountReport) -> Option<([f64; 4], u16)> {
        let (q, flags) = self.gimbal?;
        match (mount, self.servo_reports, self.attitude) {
            (MountReport::ServoJoints, (Some(latest), before), Some((t, roll, pitch, _))) => {
                Some((mount::servo_at(latest, before, (roll, pitch), t)?, flags))
            }
            _ => Some((q, flags)),
        }
    }

    /// The gimbal rates to send the mount for the body-frame rates `body`
    /// (a MAVLink gimbal's body yaw and pitch rates, rad/s), as `mount`
    /// reads its reports ([`mount::mount_rates`]); `None` without a gimbal
    /// report or an attitude yet (an ATTITUDE without rates counts as a
    /// steady lean). Not clipped.
    pub fn mount_rates(&self, mount: MountReport, body: (f64, f64)) -> Option<(f64, f64)> {
        let (_, roll, pitch, yaw) = self.attitude?;
        let (q, flags) = self.gimbal_now(mount)?;
        let (roll_rate, pitch_rate) = self.lean_rates.unwrap_or((0.0, 0.0));
        let lean = mount::Lean {
            roll,
            pitch,
            roll_rate,
            pitch_rate,
        };
        mount::mount_rates(
            mount,
            q,
            flags,
            (roll, pitch, yaw),
            lean,
            body,
            self.mount_limits.as_ref(),
        )
    }

    /// Altitude above the target's ground, m.
    pub fn altitude(&self, ground_above_home: f64) -> Option<f64> {
        self.relative_alt
            .or_else(|| self.local.map(|(_, _, d)| -d))
            .map(|h| h - ground_above_home)
    }

    /// The `state` message, if every field is known and valid; the gimbal
    /// report is read as `mount` says ([`mount::body_direction`]; a servo
    /// mount's levelled with this attitude first), the
    /// ground velocity and the wind (NED) become ENU, and a wind or
    /// velocity beyond the contract is left out rather than the whole state.
    pub fn state(
        &self,
        ground_above_home: f64,
        failsafe: bool,
        gimbal_control: Option<&str>,
        mount: MountReport,
    ) -> Option<State> {
        let (t, roll, pitch, yaw_ned) = self.attitude?;
        let (q, flags) = self.gimbal_now(mount)?;
        let (gyaw_body, gpitch) =
            mount::body_direction(mount, q, flags, (roll, pitch, yaw_ned), self.mount_limits.as_ref())?;
        let (pan, tilt) = frames::pan_tilt_from_gimbal(gyaw_body, gpitch);
        let xy = self
            .local
            .map(|(n, e, d)| {
                let enu = frames::enu_from_ned([n, e, d]);
                (enu[0], enu[1])
            })
            .or(self.global_xy);
        let enu = |v: Option<(f64, f64)>, max: f64| {
            v.map(|(n, e)| frames::enu_from_ned([n, e, 0.0]))
                .filter(|v| v[0].abs() <= max && v[1].abs() <= max)
        };
        let ground = enu(self.ground_velocity, 150.0);
        let wind = enu(self.wind, 60.0);
        let s = State {
            schema: wire::SCHEMA,
            t,
            roll,
            pitch,
            yaw: frames::enu_yaw_from_ned(yaw_ned),
            pan,
            tilt,
            airspeed: self.airspeed?,
            altitude: self.altitude(ground_above_home)?,
            x: xy.map(|p| p.0),
            y: xy.map(|p| p.1),
            target_x: None,
            target_y: None,
            failsafe: Some(failsafe),
            ground_vx: ground.map(|v| v[0]),
            ground_vy: ground.map(|v| v[1]),
            wind_x: wind.map(|v| v[0]),
            wind_y: wind.map(|v| v[1]),
            gimbal_control: gimbal_control.map(str::to_owned),
            ..State::default()
        };
        s.validate().ok().map(|()| s)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::FRAC_PI_2;

    fn vehicle(gimbal_yaw: f64, flags: u16, airspeed: f64) -> Readings {
        let at = Instant::now();
        let mut v = Readings::default();
        for t in [
            Telemetry::Attitude {
                time_boot_s: 12.5,
                roll: 0.2,
                pitch: 0.05,
                yaw: 0.3,
                rates: Some((0.0, 0.0, 0.0)),
            },
            Telemetry::Airspeed(airspeed),
            Telemetry::GlobalPosition {
                lat_deg: 47.0,
                lon_deg: 8.0,
                alt_msl_m: 460.0,
                relative_alt_m: 60.0,
                v_north: 3.0,
                v_east: 4.0,
            },
            Telemetry::Wind { north: -2.0, east: 0.0 },
            Telemetry::LocalPosition {
                north: 10.0,
                east: -20.0,
                down: -60.0,
            },
            Telemetry::Gimbal {
                q: frames::quaternion_from_euler(0.0, -0.6, gimbal_yaw),
                flags,
                time_boot_s: Some(12.5),
            },
        ] {
            v.apply(t, at);
        }
        v
    }

    const BODY: MountReport = MountReport::Body;

    #[test]
    fn only_the_autopilot_locked_onto_is_heard() {
        let mut lock = SourceLock::default();
        let att = Telemetry::Attitude {
            time_boot_s: 1.0,
            roll: 0.0,
            pitch: 0.0,
            yaw: 0.0,
            rates: None,
        };
        let hb = Telemetry::Heartbeat {
            system: 1,
            component: 1,
            armed: true,
            custom_mode: 15,
            critical: false,
        };
        assert!(!lock.admit((1, 1), &att), "nothing before a heartbeat");
        assert!(lock.admit((1, 1), &hb) && lock.locked() == Some((1, 1)));
        assert!(lock.admit((1, 1), &att));
        // A second vehicle on the router, and a GCS's acknowledgement.
        assert!(!lock.admit((2, 1), &hb) && lock.locked() == Some((1, 1)));
        assert!(!lock.admit((2, 1), &att));
        let ack = Telemetry::Ack {
            command: 43001,
            accepted: false,
            result: 2,
            to: (1, 191),
        };
        assert!(!lock.admit((255, 190), &ack) && lock.admit((1, 1), &ack));
        // The gimbal device (154) and the camera (100) of the same system.
        let gimbal = Telemetry::Gimbal {
            q: [1.0, 0.0, 0.0, 0.0],
            flags: 0,
            time_boot_s: None,
        };
        assert!(lock.admit((1, 154), &gimbal) && !lock.admit((2, 154), &gimbal));
        let camera = Telemetry::CameraTracking {
            component: 100,
            active: true,
            point: None,
        };
        assert!(lock.admit((1, 100), &camera) && !lock.admit((3, 100), &camera));
        assert!(!lock.admit((1, 100), &att), "a camera's attitude is not the aircraft's");
    }

    #[test]
    fn state_is_in_keepsights_frames_whatever_the_mount_says() {
        // Gimbal 90 deg right of the nose in the body frame, its flags
        // saying vehicle frame, yaw-locked (ArduPlane under an ROI) or
        // earth frame: a body report is the body's whatever the flags.
        for v in [
            vehicle(FRAC_PI_2, 32, 16.0),
            vehicle(FRAC_PI_2, 60, 16.0),
            vehicle(FRAC_PI_2, 30, 16.0),
        ] {
            let s = v.state(10.0, false, Some("held"), BODY).unwrap();
            assert!((s.pan + FRAC_PI_2).abs() < 1e-12, "{s:?}");
            assert!((s.tilt + 0.6).abs() < 1e-12);
            assert!((s.yaw - (FRAC_PI_2 - 0.3)).abs() < 1e-12);
            assert!((s.roll - 0.2).abs() < 1e-12 && (s.pitch - 0.05).abs() < 1e-12);
            assert!((s.altitude - 50.0).abs() < 1e-12, "60 m above home, ground 10 m up");
            assert_eq!((s.x, s.y), (Some(-20.0), Some(10.0)));
            assert_eq!(s.t, 12.5);
            // Ground velocity 3 m/s north, 4 m/s east; the air mass moving
            // 2 m/s south (a wind from the north): ENU (4, 3) and (0, -2).
            assert_eq!((s.ground_vx, s.ground_vy), (Some(4.0), Some(3.0)));
            assert_eq!((s.wind_x, s.wind_y), (Some(0.0), Some(-2.0)));
            assert_eq!(s.gimbal_control.as_deref(), Some("held"));
        }
        // On the ground (airspeed 0) the state would break the contract: none.
        assert!(vehicle(0.0, 32, 0.0).state(0.0, false, None, BODY).is_none());
        // Without a gimbal reading, no state either.
        let mut v = vehicle(0.0, 32, 16.0);
        v.gimbal = None;
        assert!(v.state(0.0, false, None, BODY).is_none());
        // A spec-conforming mount reporting 90 deg right of north (heading
        // 0.3 rad, flag 64) is 90 - 17 deg right of the nose, below the
        // horizon by 0.6 rad, seen from the banked body: not the pan of
        // the flags' naive reading.
        let s = vehicle(FRAC_PI_2, 64, 16.0)
            .state(0.0, false, None, MountReport::Horizon)
            .unwrap();
        assert!((s.pan + FRAC_PI_2 - 0.3).abs() < 0.25, "{}", s.pan);
        // A wind beyond the contract is left out, not the state.
        let mut v = vehicle(0.0, 32, 16.0);
        v.wind = Some((90.0, 0.0));
        let s = v.state(0.0, false, None, BODY).unwrap();
        assert_eq!((s.wind_x, s.wind_y), (None, None));
    }

    #[test]
    fn a_servo_report_is_read_levelled_with_the_latest_attitude() {
        // The report came under a 0.2 rad bank (vehicle()); the aircraft
        // has rolled on to 0.3 rad since. The servo mount out of the right
        // wing (joint pan 90 deg) levels its tilt joint by the bank: the
        // state reads the tilt joint 0.1 rad higher than reported.
        let mut v = vehicle(FRAC_PI_2, 44, 16.0);
        let at = Instant::now();
        let att = |roll: f64| Telemetry::Attitude {
            time_boot_s: 12.6,
            roll,
            pitch: 0.05,
            yaw: 0.3,
            rates: Some((0.5, 0.0, 0.0)),
        };
        let servo = MountReport::ServoJoints;
        let before = v.state(0.0, false, None, servo).unwrap();
        v.apply(att(0.3), at);
        let after = v.state(0.0, false, None, servo).unwrap();
        assert!(
            (after.tilt - before.tilt - 0.1).abs() < 1e-9,
            "{} -> {}",
            before.tilt,
            after.tilt
        );
        // A body report is not levelled: read as it came.
        let body = v.state(0.0, false, None, BODY).unwrap();
        assert!((body.tilt + 0.6).abs() < 1e-12);
        // The Euler rates of ATTITUDE's body rates: level pitch-ish, a roll
        // rate of 0.5 rad/s.
        let (roll_rate, pitch_rate) = v.lean_rates.unwrap();
        assert!((roll_rate - 0.5).abs() < 1e-12 && pitch_rate.abs() < 1e-12);
    }
}
