//! The autopilot firmwares the bridge speaks to and their MAVLink facts:
//! the HEARTBEAT `custom_mode` numbers of their modes by name and the
//! DO_SET_MODE parameters that ask for a mode (a loiter, PX4's OFFBOARD). Pure tables: no I/O. The config
//! names an [`AutopilotKind`]; the safety rules and the bridge's loop ask
//! these functions for its numbers.

use serde::{Deserialize, Serialize};

/// Which autopilot firmware flies the aircraft: it decides the mode numbers
/// and the loiter request (`docs/ONBOARD.md`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum AutopilotKind {
    /// PX4 (fixed wing): commands in OFFBOARD, loiter is AUTO.LOITER (Hold).
    Px4,
    /// ArduPilot Plane: commands in GUIDED, loiter is LOITER.
    Ardupilot,
}

/// PX4 main modes (`custom_mode` bits 16-23) and AUTO sub-modes (bits
/// 24-31) by name.
const PX4_MODES: &[(&str, u32, u32)] = &[
    ("MANUAL", 1, 0),
    ("ALTCTL", 2, 0),
    ("POSCTL", 3, 0),
    ("AUTO.TAKEOFF", 4, 2),
    ("AUTO.LOITER", 4, 3),
    ("AUTO.MISSION", 4, 4),
    ("AUTO.RTL", 4, 5),
    ("AUTO.LAND", 4, 6),
    ("ACRO", 5, 0),
    ("OFFBOARD", 6, 0),
    ("STABILIZED", 7, 0),
];

/// ArduPilot Plane modes (`custom_mode`) by name.
const PLANE_MODES: &[(&str, u32)] = &[
    ("MANUAL", 0),
    ("CIRCLE", 1),
    ("STABILIZE", 2),
    ("TRAINING", 3),
    ("ACRO", 4),
    ("FBWA", 5),
    ("FBWB", 6),
    ("CRUISE", 7),
    ("AUTOTUNE", 8),
    ("AUTO", 10),
    ("RTL", 11),
    ("LOITER", 12),
    ("TAKEOFF", 13),
    ("GUIDED", 15),
];

/// The HEARTBEAT `custom_mode` of mode `name` (case-insensitive) for this
/// autopilot, or `None` if the name is unknown.
pub fn custom_mode(kind: AutopilotKind, name: &str) -> Option<u32> {
    let name = name.to_ascii_uppercase();
    match kind {
        AutopilotKind::Px4 => PX4_MODES
            .iter()
            .find(|(n, _, _)| *n == name)
            .map(|(_, main, sub)| (main << 16) | (sub << 24)),
        AutopilotKind::Ardupilot => PLANE_MODES.iter().find(|(n, _)| *n == name).map(|(_, m)| *m),
    }
}

/// Whether a HEARTBEAT's `custom_mode` is the wanted one (PX4: the main
/// mode, and the sub-mode for AUTO; ArduPlane: the number).
pub fn mode_matches(kind: AutopilotKind, heartbeat_custom_mode: u32, wanted: u32) -> bool {
    match kind {
        AutopilotKind::Px4 => {
            let main = |m: u32| (m >> 16) & 0xff;
            let sub = |m: u32| (m >> 24) & 0xff;
            main(heartbeat_custom_mode) == main(wanted)
                && (main(wanted) != 4 || sub(heartbeat_custom_mode) == sub(wanted))
        }
        AutopilotKind::Ardupilot => heartbeat_custom_mode == wanted,
    }
}

/// The parameters of MAV_CMD_DO_SET_MODE that ask for a loiter: `(param1,
/// param2, param3)` = (MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, custom mode,
/// custom sub-mode). PX4: AUTO.LOITER (Hold); ArduPlane: LOITER.
pub fn loiter_request(kind: AutopilotKind) -> (f32, f32, f32) {
    match kind {
        AutopilotKind::Px4 => (1.0, 4.0, 3.0),
        AutopilotKind::Ardupilot => (1.0, 12.0, 0.0),
    }
}

/// The parameters of MAV_CMD_DO_SET_MODE that ask for the mode whose
/// HEARTBEAT `custom_mode` is `custom` (from [`custom_mode`]): PX4 (1,
/// main mode, sub-mode), e.g. OFFBOARD (1, 6, 0); ArduPlane (1, mode, 0).
pub fn mode_request(kind: AutopilotKind, custom: u32) -> (f32, f32, f32) {
    match kind {
        AutopilotKind::Px4 => (1.0, ((custom >> 16) & 0xff) as f32, ((custom >> 24) & 0xff) as f32),
        AutopilotKind::Ardupilot => (1.0, custom as f32, 0.0),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn mode_numbers_follow_each_autopilot() {
        assert_eq!(custom_mode(AutopilotKind::Px4, "offboard"), Some(6 << 16));
        assert_eq!(
            custom_mode(AutopilotKind::Px4, "AUTO.LOITER"),
            Some((4 << 16) | (3 << 24))
        );
        assert_eq!(custom_mode(AutopilotKind::Ardupilot, "GUIDED"), Some(15));
        assert_eq!(custom_mode(AutopilotKind::Ardupilot, "OFFBOARD"), None);
        let off = 6 << 16;
        assert!(mode_matches(AutopilotKind::Px4, off, off));
        assert!(!mode_matches(AutopilotKind::Px4, (4 << 16) | (3 << 24), off));
        let loiter = (4 << 16) | (3 << 24);
        assert!(!mode_matches(AutopilotKind::Px4, (4 << 16) | (4 << 24), loiter));
        assert!(mode_matches(AutopilotKind::Ardupilot, 15, 15));
        assert!(!mode_matches(AutopilotKind::Ardupilot, 12, 15));
        // DO_SET_MODE asks for what the heartbeat then shows.
        assert_eq!(mode_request(AutopilotKind::Px4, off), (1.0, 6.0, 0.0));
        assert_eq!(
            mode_request(AutopilotKind::Px4, loiter),
            loiter_request(AutopilotKind::Px4)
        );
        assert_eq!(
            mode_request(AutopilotKind::Ardupilot, 12),
            loiter_request(AutopilotKind::Ardupilot)
        );
    }
}
