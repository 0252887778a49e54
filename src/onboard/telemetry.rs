//! What the bridge reads from the autopilot ([`Telemetry`]) and how one
//! MAVLink message becomes it ([`decode`]): MAVLink's conventions (NED,
//! FRD, gimbal yaw positive right), every number finite or the message
//! dropped. Pure: no connection, no I/O ([`super::link`] receives).

use super::mount::JointLimits;
use mavlink::MavHeader;
use mavlink::dialects::ardupilotmega::{self as mav, MavMessage};

/// What the bridge reads from the autopilot, in MAVLink's conventions.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Telemetry {
    /// HEARTBEAT of an autopilot (not of a GCS or another onboard computer).
    Heartbeat {
        /// Its system id.
        system: u8,
        /// Its component id.
        component: u8,
        /// MAV_MODE_FLAG_SAFETY_ARMED.
        armed: bool,
        /// The firmware's `custom_mode`.
        custom_mode: u32,
        /// `system_status` MAV_STATE_CRITICAL: PX4 sets it while armed in a
        /// failsafe (`vehicle_status.failsafe`, HEARTBEAT.hpp).
        critical: bool,
    },
    /// ATTITUDE: NED/FRD Euler angles, rad; time since boot, s.
    Attitude {
        /// `time_boot_ms` / 1000, s.
        time_boot_s: f64,
        /// Roll, positive right wing down, rad.
        roll: f64,
        /// Pitch, positive nose up, rad.
        pitch: f64,
        /// Yaw from north, clockwise, rad.
        yaw: f64,
        /// Body rates `(p, q, r)` about the FRD axes (`rollspeed`,
        /// `pitchspeed`, `yawspeed`), rad/s; `None` if any is not finite.
        rates: Option<(f64, f64, f64)>,
    },
    /// VFR_HUD airspeed, m/s.
    Airspeed(f64),
    /// GLOBAL_POSITION_INT: degrees, metres, ground velocity NED.
    GlobalPosition {
        /// Latitude, degrees.
        lat_deg: f64,
        /// Longitude, degrees.
        lon_deg: f64,
        /// Altitude above mean sea level, m.
        alt_msl_m: f64,
        /// Altitude above home, m.
        relative_alt_m: f64,
        /// Ground velocity north, m/s.
        v_north: f64,
        /// Ground velocity east, m/s.
        v_east: f64,
    },
    /// LOCAL_POSITION_NED, metres.
    LocalPosition {
        /// North, m.
        north: f64,
        /// East, m.
        east: f64,
        /// Down, m.
        down: f64,
    },
    /// GIMBAL_DEVICE_ATTITUDE_STATUS as reported: what its quaternion
    /// means depends on the mount ([`super::mount`]).
    Gimbal {
        /// The quaternion (w, x, y, z), finite and not zero.
        q: [f64; 4],
        /// GIMBAL_DEVICE_FLAGS.
        flags: u16,
        /// The report's `time_boot_ms`, s (autopilot boot time); `None`
        /// when it is 0 (not sent).
        time_boot_s: Option<f64>,
    },
    /// GIMBAL_MANAGER_STATUS: who holds primary control of the gimbal.
    GimbalManager {
        /// Primary control, system id (0: nobody).
        primary_system: u8,
        /// Primary control, component id (0: nobody).
        primary_component: u8,
    },
    /// GIMBAL_MANAGER_INFORMATION: a mount's joint limits.
    GimbalLimits {
        /// Its `gimbal_device_id` (ArduPilot: the mount's instance + 1).
        device: u8,
        /// Roll, pitch and yaw, min and max, rad.
        limits: JointLimits,
    },
    /// The autopilot's wind estimate: the air mass's velocity (towards),
    /// NED, m/s (PX4 WIND_COV; ArduPilot WIND converted from its
    /// from-direction).
    Wind {
        /// North, m/s.
        north: f64,
        /// East, m/s.
        east: f64,
    },
    /// COMMAND_ACK of a command the bridge sent.
    Ack {
        /// The MAV_CMD number.
        command: u32,
        /// MAV_RESULT_ACCEPTED (or IN_PROGRESS).
        accepted: bool,
        /// The MAV_RESULT number.
        result: u8,
        /// Whom it answers (system, component): the MAVLink 2 extension
        /// fields; (0, 0) when the sender leaves them out.
        to: (u8, u8),
    },
    /// TIMESYNC answer (`tc1 != 0`): the autopilot's time and our request's stamp.
    Timesync {
        /// The autopilot's time when it answered, s.
        autopilot_s: f64,
        /// Our request's `ts1`, s on the bridge clock.
        request_s: f64,
    },
    /// TIMESYNC request from the autopilot (`tc1 == 0`), to be answered.
    TimesyncRequest {
        /// Its `ts1`, ns.
        ts1: i64,
    },
    /// CAMERA_TRACKING_IMAGE_STATUS of the tracking camera.
    CameraTracking {
        /// The camera's component id.
        component: u8,
        /// CAMERA_TRACKING_STATUS_FLAGS_ACTIVE.
        active: bool,
        /// The tracked point or rectangle centre, normalised (0..1 from the
        /// image's top-left), if given.
        point: Option<(f64, f64)>,
    },
}

/// The telemetry in one message, if the bridge reads it.
pub fn decode(header: &MavHeader, msg: &MavMessage) -> Option<Telemetry> {
    let finite = |x: f32| x.is_finite().then_some(f64::from(x));
    match msg {
        MavMessage::HEARTBEAT(h) => {
            if h.autopilot == mav::MavAutopilot::MAV_AUTOPILOT_INVALID {
                return None; // a GCS, a camera or another companion
            }
            Some(Telemetry::Heartbeat {
                system: u8::try_from(header.system_id).ok()?,
                component: header.component_id,
                armed: h.base_mode.contains(mav::MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED),
                custom_mode: h.custom_mode,
                critical: h.system_status == mav::MavState::MAV_STATE_CRITICAL,
            })
        }
        MavMessage::ATTITUDE(a) => Some(Telemetry::Attitude {
            time_boot_s: f64::from(a.time_boot_ms) / 1000.0,
            roll: finite(a.roll)?,
            pitch: finite(a.pitch)?,
            yaw: finite(a.yaw)?,
            rates: finite(a.rollspeed)
                .zip(finite(a.pitchspeed))
                .zip(finite(a.yawspeed))
                .map(|((p, q), r)| (p, q, r)),
        }),
        MavMessage::VFR_HUD(v) => Some(Telemetry::Airspeed(finite(v.airspeed)?)),
        MavMessage::GLOBAL_POSITION_INT(g) => Some(Telemetry::GlobalPosition {
            lat_deg: f64::from(g.lat) * 1e-7,
            lon_deg: f64::from(g.lon) * 1e-7,
            alt_msl_m: f64::from(g.alt) / 1000.0,
            relative_alt_m: f64::from(g.relative_alt) / 1000.0,
            v_north: f64::from(g.vx) / 100.0,
            v_east: f64::from(g.vy) / 100.0,
        }),
        MavMessage::GIMBAL_MANAGER_STATUS(g) => Some(Telemetry::GimbalManager {
            primary_system: g.primary_control_sysid,
            primary_component: g.primary_control_compid,
        }),
        MavMessage::GIMBAL_MANAGER_INFORMATION(g) => Some(Telemetry::GimbalLimits {
            device: g.gimbal_device_id,
            limits: JointLimits::new(
                (f64::from(g.roll_min), f64::from(g.roll_max)),
                (f64::from(g.pitch_min), f64::from(g.pitch_max)),
                (f64::from(g.yaw_min), f64::from(g.yaw_max)),
            )?,
        }),
        MavMessage::WIND_COV(w) => Some(Telemetry::Wind {
            north: finite(w.wind_x)?,
            east: finite(w.wind_y)?,
        }),
        MavMessage::WIND(w) => {
            let [north, east] = super::frames::wind_ned_from_direction(finite(w.direction)?, finite(w.speed)?);
            Some(Telemetry::Wind { north, east })
        }
        MavMessage::COMMAND_ACK(a) => Some(Telemetry::Ack {
            command: a.command as u32,
            accepted: matches!(
                a.result,
                mav::MavResult::MAV_RESULT_ACCEPTED | mav::MavResult::MAV_RESULT_IN_PROGRESS
            ),
            result: a.result as u8,
            to: (a.target_system, a.target_component),
        }),
        MavMessage::TIMESYNC(t) if t.tc1 == 0 => Some(Telemetry::TimesyncRequest { ts1: t.ts1 }),
        MavMessage::TIMESYNC(t) => Some(Telemetry::Timesync {
            autopilot_s: t.tc1 as f64 * 1e-9,
            request_s: t.ts1 as f64 * 1e-9,
        }),
        MavMessage::CAMERA_TRACKING_IMAGE_STATUS(c) => {
            let active = c
                .tracking_status
                .contains(mav::CameraTrackingStatusFlags::CAMERA_TRACKING_STATUS_FLAGS_ACTIVE);
            let point = match c.tracking_mode {
                mav::CameraTrackingMode::CAMERA_TRACKING_MODE_RECTANGLE => finite(c.rec_top_x)
                    .zip(finite(c.rec_bottom_x))
                    .zip(finite(c.rec_top_y).zip(finite(c.rec_bottom_y)))
                    .map(|((x0, x1), (y0, y1))| ((x0 + x1) / 2.0, (y0 + y1) / 2.0)),
                _ => finite(c.point_x).zip(finite(c.point_y)),
            };
            Some(Telemetry::CameraTracking {
                component: header.component_id,
                active,
                point,
            })
        }
        MavMessage::LOCAL_POSITION_NED(l) => Some(Telemetry::LocalPosition {
            north: finite(l.x)?,
            east: finite(l.y)?,
            down: finite(l.z)?,
        }),
        MavMessage::GIMBAL_DEVICE_ATTITUDE_STATUS(g) => {
            let q = [g.q[0], g.q[1], g.q[2], g.q[3]].map(f64::from);
            super::frames::euler_from_quaternion(q)?;
            Some(Telemetry::Gimbal {
                q,
                flags: g.flags.bits(),
                time_boot_s: (g.time_boot_ms != 0).then(|| f64::from(g.time_boot_ms) / 1000.0),
            })
        }
        _ => None,
    }
}
