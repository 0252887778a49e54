//! keepsight on a real PX4 (issue 26): PX4 1.15's SITL with its SIH
//! airplane (`../shared/sitl/px4/`: commander and its offboard checks,
//! TECS, NPFG, the navigator, the gimbal manager with a virtual gimbal),
//! `keepsight serve` on `config/px4-sih.toml` and `keepsight onboard` on
//! `config/onboard-px4-sih.toml` (the binaries), and the camera stand-in
//! `tests/py/sitl_camera.py`, which takes off, leaves the aircraft orbiting
//! the target in AUTO.LOITER, projects the target through the SIH truth
//! (HIL_STATE_QUATERNION) and the gimbal's reported angles, and taps the
//! bridge's MAVLink link.
//!
//! What a double could not check: PX4's own rules for entering and leaving
//! OFFBOARD, whether its TECS holds height and airspeed under the bridge's
//! setpoints, its gimbal manager's frames and timeouts, and its orbit.
//!
//! The flight runs in the suite where a PX4 SITL is found
//! (`$KEEPSIGHT_PX4` or `../shared/sitl/px4/`, else a loud skip,
//! `util::sitl`): one boot, one pre-flight and both targets, about 4
//! minutes at speed-up 1. The SIH is lockstep and on a loaded machine runs
//! at 0.4-1.0 of real time: the bridge's clock model (`onboard::clock`)
//! and the stand-in's follow it, and every wait is bounded for a SIH down
//! to a quarter of real time.

use crate::util::flight::{Airframe, Checks, fly, num};
use crate::util::sitl::Autopilot;

/// The SIH airplane: config/px4-sih.toml's R_d and R_M, the tracking
/// altitude, the target 250 m ahead of the takeoff.
const SIH: Airframe = Airframe {
    autopilot: Autopilot::Px4,
    station_params: "config/px4-sih.toml",
    onboard: "config/onboard-px4-sih.toml",
    altitude: 60.0,
    r_d: 70.0,
    r_m: 100.0,
    target_north_m: 250.0,
};
/// PX4's FW_AIRSPD_MIN / FW_AIRSPD_MAX defaults (the SIH airframe keeps them).
const AIRSPEED_MIN: f64 = 10.0;
const AIRSPEED_MAX: f64 = 20.0;

fn offboard(mode: f64) -> bool {
    // custom_mode: main mode in bits 16-23 (OFFBOARD = 6).
    (mode as u64 >> 16) & 0xff == 6
}

/// The phases after the hand-over, autopilot seconds: the target stands
/// still (`static`, the first 30 s not scored: the turn-in from the
/// pre-flight's loiter), then drives north at 5 m/s (`track`, its first
/// 10 s not scored), then the station is killed (`loiter`: the circle is
/// measured after 15 s) and started again (`return`: OFFBOARD is due
/// within 2 s of its first command).
const PHASES: &str = "static:60,track:40:10,loiter:30,return:10";
/// When the target starts to move, s after the hand-over.
const TARGET_STARTS_S: f64 = 60.0;

/// One flight: the bridge takes control from AUTO.LOITER by itself
/// (OFFBOARD within 10 s of the hand-over; the stand-in never switches
/// modes after its pre-flight); through both tracking phases, banked, the
/// height stays within 10 m of the commanded one and the airspeed within
/// FW_AIRSPD_MIN..MAX; after the handshake the gimbal follows the
/// station's pan rates (correlation 0.8 or more off the body's down axis,
/// `Checks::gimbal_follows`) and, once the station is
/// killed, stops (pan within 5 degrees); the aircraft then orbits the
/// target estimate (DO_ORBIT centred within 25 m, the flown circle's
/// centre within 25 m and its radius within 20 % of R_d); when the station
/// is back the bridge is in OFFBOARD again within 2 s of its first
/// command. And the goals, for the static target and for the 5 m/s one.
#[test]
fn px4_sih_taken_over_from_loiter_tracks_a_target_that_stops_and_goes_and_orbits_on_loss() {
    let test = "px4::px4_sih_taken_over_from_loiter_tracks_a_target_that_stops_and_goes_and_orbits_on_loss";
    let Some(sitl) = SIH.ready(test) else {
        return;
    };
    let mut flight = SIH.flight("straight", 5.0, PHASES, Vec::new());
    flight.camera.target_start_s = TARGET_STARTS_S;
    let flown = fly(test, &sitl, &flight);
    let s = &flown.summary;
    let mut c = Checks::default();
    let modes = s["static"]["modes"].as_array().cloned().unwrap_or_default();
    let taken = modes
        .iter()
        .find(|m| m[1].as_f64().is_some_and(offboard))
        .and_then(|m| m[0].as_f64());
    c.check(
        taken.is_some_and(|t| t <= 10.0),
        format!("OFFBOARD entered at {taken:?} s after the hand-over (10 allowed); modes {modes:?}"),
    );
    for phase in ["static", "track"] {
        let height = num(s, &[phase, "max_height_error_m"]);
        c.check(
            height <= 10.0,
            format!(
                "{phase}: height {height:.1} m off the commanded {} m (10 allowed)",
                SIH.altitude
            ),
        );
        let (vmin, vmax) = (num(s, &[phase, "min_airspeed"]), num(s, &[phase, "max_airspeed"]));
        c.check(
            (AIRSPEED_MIN..=AIRSPEED_MAX).contains(&vmin) && vmax <= AIRSPEED_MAX,
            format!("{phase}: airspeed {vmin:.1}..{vmax:.1} m/s (FW_AIRSPD_MIN..MAX {AIRSPEED_MIN}..{AIRSPEED_MAX})"),
        );
        let roll = num(s, &[phase, "max_abs_roll_deg"]);
        c.check(
            roll >= 10.0,
            format!("{phase}: never banked more than {roll:.0} deg: no turns were flown"),
        );
        c.in_range_and_image_in(s, phase);
    }
    c.gimbal_follows_in(s, "static");
    c.loiter_on_target(s, 34, SIH.r_d);
    let back = s["return"]["in_command_mode_after_cmd_s"].as_f64();
    c.check(
        back.is_some_and(|t| t <= 2.0),
        format!(
            "back in OFFBOARD {back:?} s after the station's first command (2 allowed); modes {}",
            s["return"]["modes"]
        ),
    );
    c.done(test, &flown);
}
