//! The MAVLink 2 connection to the autopilot (the `mavlink` crate,
//! ardupilotmega dialect, which includes common: ArduPilot's WIND is only
//! there; over UDP or serial): opening it with optional message signing, a
//! receiving thread that turns the messages the bridge reads into
//! [`Telemetry`], and the messages it sends (HEARTBEAT, TIMESYNC, stream
//! requests, SET_ATTITUDE_TARGET, SET_POSITION_TARGET_GLOBAL_INT, the
//! gimbal manager's configure and rate setpoints, the mode and loiter
//! commands, GUIDED_CHANGE_*).
//!
//! Angles stay in MAVLink's conventions here (NED, FRD, gimbal yaw positive
//! right); [`super::frames`] converts them. This module knows no keys, no
//! station and no safety rule.

use super::config::GimbalSetpoint;
use super::setpoints::{AttitudeSetpoint, GimbalRates, PathSetpoint};
pub use super::telemetry::{Telemetry, decode};
use mavlink::dialects::ardupilotmega::{self as mav, MavMessage};
use mavlink::{MavConnection, MavHeader};
use std::sync::Arc;
use std::time::Instant;
use tokio::sync::mpsc;

/// A problem opening the link.
#[derive(Debug, thiserror::Error)]
pub enum LinkError {
    /// The address cannot be opened (bad form, busy port, missing device).
    #[error("cannot open MAVLink address `{address}`: {message}")]
    Open {
        /// The address.
        address: String,
        /// The OS message.
        message: String,
    },
    /// The receiving thread cannot be started.
    #[error("cannot start the MAVLink receiver: {0}")]
    Thread(String),
}

/// Which attitude-target fields the autopilot is to use.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum AttitudeUse {
    /// The whole attitude and the thrust (type_mask 7: body rates ignored).
    Full,
    /// The roll only: ArduPlane's convention (GCS_Mavlink.cpp,
    /// handle_set_attitude_target): ATTITUDE_IGNORE set and the body roll
    /// rate bit clear takes the roll from the quaternion; pitch, yaw and
    /// throttle ignored, so TECS keeps altitude and airspeed.
    RollOnly,
}

/// The streams the bridge reads, `(message id, Hz)`: ATTITUDE and
/// GIMBAL_DEVICE_ATTITUDE_STATUS at `attitude_hz`, VFR_HUD,
/// GLOBAL_POSITION_INT, LOCAL_POSITION_NED, GIMBAL_MANAGER_STATUS and the
/// wind message `wind_id` (WIND_COV 231 or WIND 168) at `position_hz`.
pub fn stream_requests(attitude_hz: f64, position_hz: f64, wind_id: u16) -> Vec<(u16, f64)> {
    vec![
        (30, attitude_hz),  // ATTITUDE
        (285, attitude_hz), // GIMBAL_DEVICE_ATTITUDE_STATUS
        (74, position_hz),  // VFR_HUD
        (33, position_hz),  // GLOBAL_POSITION_INT
        (32, position_hz),  // LOCAL_POSITION_NED
        (281, position_hz), // GIMBAL_MANAGER_STATUS
        (wind_id, position_hz),
    ]
}

/// A loiter around a point.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Orbit {
    /// Centre latitude, degrees.
    pub lat_deg: f64,
    /// Centre longitude, degrees.
    pub lon_deg: f64,
    /// Altitude: MSL for DO_ORBIT, above home for DO_REPOSITION, m.
    pub alt_m: f64,
    /// Radius, m.
    pub radius_m: f64,
    /// Clockwise seen from above.
    pub clockwise: bool,
}

/// A telemetry item and the instant it arrived.
#[derive(Debug, Clone, Copy)]
pub struct Received {
    /// What arrived.
    pub telemetry: Telemetry,
    /// When, on the bridge's monotonic clock.
    pub at: Instant,
    /// Its sender: MAVLink system and component id.
    pub from: (u8, u8),
}

/// MAVLink 2 signing settings for [`Link::open`].
#[derive(Debug, Clone)]
pub struct SigningSettings {
    /// The 32-byte secret.
    pub key: [u8; 32],
    /// The link id stamped on outgoing messages.
    pub link_id: u8,
    /// Accept unsigned incoming messages.
    pub allow_unsigned: bool,
}

/// The autopilot's system and component ids, learned from its HEARTBEAT.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Target {
    /// System id.
    pub system: u8,
    /// Component id.
    pub component: u8,
}

/// An open MAVLink connection.
pub struct Link {
    conn: Arc<mavlink::Connection<MavMessage>>,
    header: MavHeader,
    started: Instant,
}

/// Items buffered between the receiving thread and the bridge.
const QUEUE: usize = 1024;

impl Link {
    /// Open `address` (`udpin:`, `udpout:` or `serial:`) as system
    /// `system_id`, component `component_id`, and start the receiving
    /// thread; telemetry arrives on the returned channel.
    ///
    /// # Errors
    /// [`LinkError`] naming the address.
    pub fn open(
        address: &str,
        system_id: u8,
        component_id: u8,
        signing: Option<SigningSettings>,
    ) -> Result<(Self, mpsc::Receiver<Received>), LinkError> {
        let mut conn = mavlink::connect::<MavMessage>(address).map_err(|e| LinkError::Open {
            address: address.to_owned(),
            message: e.to_string(),
        })?;
        conn.set_protocol_version(mavlink::MavlinkVersion::V2);
        if let Some(s) = signing {
            conn.setup_signing(Some(mavlink::SigningConfig::new(
                s.key,
                s.link_id,
                true,
                s.allow_unsigned,
            )));
        }
        let conn = Arc::new(conn);
        let (tx, rx) = mpsc::channel(QUEUE);
        let reader = conn.clone();
        std::thread::Builder::new()
            .name("mavlink-rx".to_owned())
            .spawn(move || receive(&reader, &tx))
            .map_err(|e| LinkError::Thread(e.to_string()))?;
        Ok((
            Self {
                conn,
                header: MavHeader {
                    system_id: u32::from(system_id),
                    component_id,
                    sequence: 0,
                },
                started: Instant::now(),
            },
            rx,
        ))
    }

    fn send(&self, msg: &MavMessage) {
        if let Err(e) = self.conn.send(&self.header, msg) {
            tracing::debug!("cannot send MAVLink message: {e}");
        }
    }

    fn time_boot_ms(&self) -> u32 {
        u32::try_from(self.started.elapsed().as_millis()).unwrap_or(u32::MAX)
    }

    /// Our HEARTBEAT: an onboard controller, no autopilot (1 Hz).
    pub fn heartbeat(&self) {
        self.send(&MavMessage::HEARTBEAT(mav::HEARTBEAT_DATA {
            custom_mode: 0,
            mavtype: mav::MavType::MAV_TYPE_ONBOARD_CONTROLLER,
            autopilot: mav::MavAutopilot::MAV_AUTOPILOT_INVALID,
            base_mode: mav::MavModeFlag::empty(),
            system_status: mav::MavState::MAV_STATE_ACTIVE,
            mavlink_version: 3,
        }));
    }

    fn command_long(&self, target: Target, command: mav::MavCmd, p: [f32; 7]) {
        self.send(&MavMessage::COMMAND_LONG(mav::COMMAND_LONG_DATA {
            param1: p[0],
            param2: p[1],
            param3: p[2],
            param4: p[3],
            param5: p[4],
            param6: p[5],
            param7: p[6],
            command,
            target_system: target.system,
            target_component: target.component,
            confirmation: 0,
        }));
    }

    fn command_int(
        &self,
        target: Target,
        command: mav::MavCmd,
        frame: mav::MavFrame,
        p: [f32; 4],
        xyz: (i32, i32, f32),
    ) {
        self.send(&MavMessage::COMMAND_INT(mav::COMMAND_INT_DATA {
            param1: p[0],
            param2: p[1],
            param3: p[2],
            param4: p[3],
            x: xyz.0,
            y: xyz.1,
            z: xyz.2,
            command,
            target_system: target.system,
            target_component: target.component,
            frame,
            current: 0,
            autocontinue: 0,
        }));
    }

    /// MAV_CMD_SET_MESSAGE_INTERVAL: message `id` at `hz` (the answer is
    /// the COMMAND_ACK of command 511; [`super::streams`] asks one at a time).
    pub fn request_interval(&self, target: Target, id: u16, hz: f64) {
        self.command_long(
            target,
            mav::MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL,
            [f32::from(id), (1e6 / hz) as f32, 0.0, 0.0, 0.0, 0.0, 0.0],
        );
    }

    /// CAMERA_TRACKING_IMAGE_STATUS from the camera component at `hz`.
    pub fn request_tracking(&self, target: Target, hz: f64) {
        self.command_long(
            target,
            mav::MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL,
            [275.0, (1e6 / hz) as f32, 0.0, 0.0, 0.0, 0.0, 0.0],
        );
    }

    /// MAV_CMD_REQUEST_MESSAGE: message `id` once (ArduPilot answers 280,
    /// GIMBAL_MANAGER_INFORMATION, only when asked).
    pub fn request_message(&self, target: Target, id: u16) {
        self.command_long(
            target,
            mav::MavCmd::MAV_CMD_REQUEST_MESSAGE,
            [f32::from(id), 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
        );
    }

    /// TIMESYNC request to `target`: `tc1 = 0`, `ts1` our time, ns.
    pub fn timesync_request(&self, target: Target, ts1_ns: i64) {
        self.send(&MavMessage::TIMESYNC(mav::TIMESYNC_DATA {
            tc1: 0,
            ts1: ts1_ns,
            target_system: target.system,
            target_component: target.component,
        }));
    }

    /// Answer the TIMESYNC request `ts1` of `to` with our time `tc1`, ns.
    pub fn timesync_answer(&self, to: Target, tc1_ns: i64, ts1: i64) {
        self.send(&MavMessage::TIMESYNC(mav::TIMESYNC_DATA {
            tc1: tc1_ns,
            ts1,
            target_system: to.system,
            target_component: to.component,
        }));
    }

    /// MAV_CMD_DO_GIMBAL_MANAGER_CONFIGURE: primary control for
    /// `(system, component)`, secondary unchanged (-1), gimbal `device_id`.
    pub fn gimbal_configure(&self, target: Target, (system, component): (u8, u8), device_id: u8) {
        self.command_long(
            target,
            mav::MavCmd::MAV_CMD_DO_GIMBAL_MANAGER_CONFIGURE,
            [
                f32::from(system),
                f32::from(component),
                -1.0,
                -1.0,
                0.0,
                0.0,
                f32::from(device_id),
            ],
        );
    }

    /// MAV_CMD_DO_ORBIT (COMMAND_INT, MAV_FRAME_GLOBAL): radius signed
    /// (positive clockwise), centre, MSL altitude (PX4 fixed wing: Hold
    /// around the centre; navigator_main.cpp).
    pub fn orbit(&self, target: Target, o: Orbit) {
        let r = if o.clockwise { o.radius_m } else { -o.radius_m };
        self.command_int(
            target,
            mav::MavCmd::MAV_CMD_DO_ORBIT,
            mav::MavFrame::MAV_FRAME_GLOBAL,
            [r as f32, f32::NAN, f32::NAN, 0.0],
            latlon_e7(o),
        );
    }

    /// MAV_CMD_DO_SET_ROI_LOCATION (COMMAND_INT, MAV_FRAME_GLOBAL): the
    /// gimbal manager points the camera at `(lat, lon)` degrees, `alt_msl`
    /// m (PX4: the loss-of-command orbit's centre, on the ground).
    pub fn roi(&self, target: Target, (lat_deg, lon_deg): (f64, f64), alt_msl: f64) {
        self.command_int(
            target,
            mav::MavCmd::MAV_CMD_DO_SET_ROI_LOCATION,
            mav::MavFrame::MAV_FRAME_GLOBAL,
            [0.0; 4],
            latlon_e7(Orbit {
                lat_deg,
                lon_deg,
                alt_m: alt_msl,
                radius_m: 0.0,
                clockwise: true,
            }),
        );
    }

    /// MAV_CMD_DO_REPOSITION (COMMAND_INT, MAV_FRAME_GLOBAL_RELATIVE_ALT):
    /// param2 CHANGE_MODE, param3 the loiter radius, param4 0 clockwise or 1
    /// counter-clockwise (ArduPlane GCS_Mavlink.cpp,
    /// handle_command_int_do_reposition: GUIDED, loiter at the point).
    pub fn reposition(&self, target: Target, o: Orbit) {
        self.command_int(
            target,
            mav::MavCmd::MAV_CMD_DO_REPOSITION,
            mav::MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT,
            [-1.0, 1.0, o.radius_m as f32, if o.clockwise { 0.0 } else { 1.0 }],
            latlon_e7(o),
        );
    }

    /// MAV_CMD_GUIDED_CHANGE_SPEED: airspeed (SPEED_TYPE_AIRSPEED) `v` m/s,
    /// largest acceleration (0).
    pub fn guided_change_speed(&self, target: Target, v: f64) {
        self.command_int(
            target,
            mav::MavCmd::MAV_CMD_GUIDED_CHANGE_SPEED,
            mav::MavFrame::MAV_FRAME_GLOBAL,
            [0.0, v as f32, 0.0, 0.0],
            (0, 0, 0.0),
        );
    }

    /// MAV_CMD_GUIDED_CHANGE_ALTITUDE: `alt_above_home` m
    /// (MAV_FRAME_GLOBAL_RELATIVE_ALT), largest rate (0).
    pub fn guided_change_altitude(&self, target: Target, alt_above_home: f64) {
        self.command_int(
            target,
            mav::MavCmd::MAV_CMD_GUIDED_CHANGE_ALTITUDE,
            mav::MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT,
            [0.0, 0.0, 0.0, 0.0],
            (0, 0, alt_above_home as f32),
        );
    }

    /// Whether an ACK addressed to `to` answers this link's own command
    /// (or says nothing of whom it answers).
    pub fn ack_is_ours(&self, to: (u8, u8)) -> bool {
        ack_is_for(
            to,
            (
                u8::try_from(self.header.system_id).unwrap_or(0),
                self.header.component_id,
            ),
        )
    }

    /// SET_ATTITUDE_TARGET: the attitude `sp` (roll and pitch; yaw set to the
    /// current NED heading `yaw_ned`, rad) with thrust, the fields used as
    /// `use_`; body rates ignored.
    pub fn attitude_setpoint(&self, target: Target, sp: AttitudeSetpoint, yaw_ned: f64, use_: AttitudeUse) {
        let q = super::frames::quaternion_from_euler(sp.roll, sp.pitch, yaw_ned);
        type M = mav::AttitudeTargetTypemask;
        let type_mask = match use_ {
            AttitudeUse::Full => {
                M::ATTITUDE_TARGET_TYPEMASK_BODY_ROLL_RATE_IGNORE
                    | M::ATTITUDE_TARGET_TYPEMASK_BODY_PITCH_RATE_IGNORE
                    | M::ATTITUDE_TARGET_TYPEMASK_BODY_YAW_RATE_IGNORE
            }
            AttitudeUse::RollOnly => {
                M::ATTITUDE_TARGET_TYPEMASK_ATTITUDE_IGNORE
                    | M::ATTITUDE_TARGET_TYPEMASK_BODY_PITCH_RATE_IGNORE
                    | M::ATTITUDE_TARGET_TYPEMASK_BODY_YAW_RATE_IGNORE
                    | M::ATTITUDE_TARGET_TYPEMASK_THROTTLE_IGNORE
            }
        };
        self.send(&MavMessage::SET_ATTITUDE_TARGET(mav::SET_ATTITUDE_TARGET_DATA {
            time_boot_ms: self.time_boot_ms(),
            q: q.map(|c| c as f32),
            body_roll_rate: 0.0,
            body_pitch_rate: 0.0,
            body_yaw_rate: 0.0,
            thrust: sp.thrust as f32,
            target_system: target.system,
            target_component: target.component,
            type_mask,
            ..Default::default()
        }));
    }

    /// SET_POSITION_TARGET_GLOBAL_INT (MAV_FRAME_GLOBAL_INT, MSL altitude)
    /// of `sp`: position, and velocity and acceleration where given (the
    /// others' type_mask bits set); yaw and yaw rate ignored.
    // MAV_FRAME_GLOBAL_INT (5) is deprecated for MAV_FRAME_GLOBAL (0), but 5
    // is the frame PX4 1.15 was measured to fly (SITL-FINDINGS 6).
    #[allow(deprecated)]
    pub fn position_target(&self, target: Target, sp: &PathSetpoint) {
        type M = mav::PositionTargetTypemask;
        let mut type_mask = M::POSITION_TARGET_TYPEMASK_YAW_IGNORE | M::POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE;
        let [vx, vy] = sp.velocity.unwrap_or_else(|| {
            type_mask |= M::POSITION_TARGET_TYPEMASK_VX_IGNORE
                | M::POSITION_TARGET_TYPEMASK_VY_IGNORE
                | M::POSITION_TARGET_TYPEMASK_VZ_IGNORE;
            [0.0; 2]
        });
        let [afx, afy] = sp.acceleration.unwrap_or_else(|| {
            type_mask |= M::POSITION_TARGET_TYPEMASK_AX_IGNORE
                | M::POSITION_TARGET_TYPEMASK_AY_IGNORE
                | M::POSITION_TARGET_TYPEMASK_AZ_IGNORE;
            [0.0; 2]
        });
        let (lat_int, lon_int, alt) = latlon_e7(Orbit {
            lat_deg: sp.lat_deg,
            lon_deg: sp.lon_deg,
            alt_m: sp.alt_msl_m,
            radius_m: 0.0,
            clockwise: true,
        });
        self.send(&MavMessage::SET_POSITION_TARGET_GLOBAL_INT(
            mav::SET_POSITION_TARGET_GLOBAL_INT_DATA {
                time_boot_ms: self.time_boot_ms(),
                lat_int,
                lon_int,
                alt,
                vx: vx as f32,
                vy: vy as f32,
                vz: sp.vz as f32,
                afx: afx as f32,
                afy: afy as f32,
                afz: 0.0,
                yaw: 0.0,
                yaw_rate: 0.0,
                type_mask,
                target_system: target.system,
                target_component: target.component,
                coordinate_frame: mav::MavFrame::MAV_FRAME_GLOBAL_INT,
            },
        ));
    }

    /// The gimbal rates `g` (rad/s), yaw relative to the vehicle, to gimbal
    /// `device_id` of the manager, as `kind`: GIMBAL_MANAGER_SET_ATTITUDE
    /// (NaN quaternion, NaN roll rate) or GIMBAL_MANAGER_SET_PITCHYAW (NaN
    /// angles).
    pub fn gimbal_rates(&self, target: Target, g: GimbalRates, kind: GimbalSetpoint, device_id: u8) {
        let flags = mav::GimbalManagerFlags::GIMBAL_MANAGER_FLAGS_YAW_IN_VEHICLE_FRAME;
        if kind == GimbalSetpoint::SetAttitude {
            self.send(&MavMessage::GIMBAL_MANAGER_SET_ATTITUDE(
                mav::GIMBAL_MANAGER_SET_ATTITUDE_DATA {
                    flags,
                    q: [f32::NAN; 4],
                    angular_velocity_x: f32::NAN,
                    angular_velocity_y: g.pitch_rate as f32,
                    angular_velocity_z: g.yaw_rate as f32,
                    target_system: target.system,
                    target_component: target.component,
                    gimbal_device_id: device_id,
                },
            ));
        } else {
            self.send(&MavMessage::GIMBAL_MANAGER_SET_PITCHYAW(
                mav::GIMBAL_MANAGER_SET_PITCHYAW_DATA {
                    flags,
                    pitch: f32::NAN,
                    yaw: f32::NAN,
                    pitch_rate: g.pitch_rate as f32,
                    yaw_rate: g.yaw_rate as f32,
                    target_system: target.system,
                    target_component: target.component,
                    gimbal_device_id: device_id,
                },
            ));
        }
    }

    /// MAV_CMD_DO_SET_MODE with `(base mode flags, custom mode, custom sub-mode)`.
    pub fn set_mode(&self, target: Target, (p1, p2, p3): (f32, f32, f32)) {
        self.command_long(
            target,
            mav::MavCmd::MAV_CMD_DO_SET_MODE,
            [p1, p2, p3, 0.0, 0.0, 0.0, 0.0],
        );
    }
}

fn latlon_e7(o: Orbit) -> (i32, i32, f32) {
    let e7 = |deg: f64| (deg * 1e7).round().clamp(f64::from(i32::MIN), f64::from(i32::MAX)) as i32;
    (e7(o.lat_deg), e7(o.lon_deg), o.alt_m as f32)
}

/// Whether an ACK addressed to `to` answers `us`: its target is ours, or
/// (0, 0), an autopilot that does not fill the extension.
fn ack_is_for(to: (u8, u8), us: (u8, u8)) -> bool {
    to == (0, 0) || to == us
}

/// The receiving loop: runs until the bridge drops the channel (checked on
/// every message) or the process ends; read errors are logged once, and
/// I/O errors retried after 10 ms.
fn receive(conn: &mavlink::Connection<MavMessage>, tx: &mpsc::Sender<Received>) {
    let mut logged = false;
    while !tx.is_closed() {
        match conn.recv() {
            Ok((header, msg)) => {
                let from = (u8::try_from(header.system_id).unwrap_or(0), header.component_id);
                if let Some(telemetry) = decode(&header, &msg) {
                    let item = Received {
                        telemetry,
                        at: Instant::now(),
                        from,
                    };
                    if let Err(mpsc::error::TrySendError::Closed(_)) = tx.try_send(item) {
                        return;
                    }
                }
            }
            Err(e) => {
                if !logged {
                    logged = true;
                    tracing::warn!("MAVLink read error (retrying): {e}");
                }
                // A bad frame is skipped; an I/O error (a serial port gone)
                // is retried without spinning.
                if matches!(e, mavlink::error::MessageReadError::Io(_)) {
                    std::thread::sleep(std::time::Duration::from_millis(10));
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn header() -> MavHeader {
        MavHeader {
            system_id: 1,
            component_id: 1,
            sequence: 0,
        }
    }

    #[test]
    fn acknowledgements_say_whom_they_answer() {
        // MAVLink 2's extension fields (mav2-message-extensions): an ACK
        // the autopilot sends a GCS through a router is not the bridge's.
        let ack = MavMessage::COMMAND_ACK(mav::COMMAND_ACK_DATA {
            command: mav::MavCmd::MAV_CMD_GUIDED_CHANGE_SPEED,
            result: mav::MavResult::MAV_RESULT_DENIED,
            target_system: 255,
            target_component: 190,
            ..Default::default()
        });
        let Some(Telemetry::Ack {
            command,
            accepted,
            result,
            to,
        }) = decode(&header(), &ack)
        else {
            panic!("not an ack");
        };
        assert_eq!((command, accepted, result, to), (43000, false, 2, (255, 190)));
        assert!(!ack_is_for(to, (1, 191)));
        assert!(ack_is_for((1, 191), (1, 191)) && ack_is_for((0, 0), (1, 191)));
        // A TIMESYNC answer carries its target too, and still decodes.
        let ts = MavMessage::TIMESYNC(mav::TIMESYNC_DATA {
            tc1: 2_000_000_000,
            ts1: 1_000_000_000,
            target_system: 1,
            target_component: 191,
        });
        let Some(Telemetry::Timesync { autopilot_s, request_s }) = decode(&header(), &ts) else {
            panic!("not a timesync answer");
        };
        assert!((autopilot_s - 2.0).abs() < 1e-12 && (request_s - 1.0).abs() < 1e-12);
    }
}
