//! The clock model against synthetic autopilots: fixed offsets, lockstep
//! simulators slower and faster than the wall clock, a rate that changes,
//! a pause, a reboot. The drift cases use only `observe`,
//! `observe_timesync` and `to_autopilot`, so they run unchanged against a
//! one-offset model (which fails them by 0.1-2 s).

use super::*;

/// A simulated link: ATTITUDE at 50 Hz with one-way delays of 0.5-8.5 ms
/// (a fixed pseudo-random sequence), TIMESYNC every second when `timesync`
/// (round trips of 1-9 ms, symmetric), for `secs` bridge seconds from 0.
/// `truth` is autopilot time at a bridge instant. After `warm` seconds,
/// every sample checks a capture 80 ms old against `truth`; returns the
/// worst error after `warm` and after `settled`, seconds.
fn fly(
    truth: impl Fn(f64) -> f64,
    gaps: &[(f64, f64)],
    secs: f64,
    timesync: bool,
    warm: f64,
    settled: f64,
) -> (AutopilotClock, f64, f64) {
    let mut c = AutopilotClock::default();
    let (mut worst, mut worst_settled) = (0.0_f64, 0.0_f64);
    let n = (secs / 0.02) as u32;
    for k in 0..n {
        let l = f64::from(k) * 0.02;
        if gaps.iter().any(|(a, b)| (*a..*b).contains(&l)) {
            continue; // nothing is sent while the simulator stands still
        }
        let delay = 0.0005 + 0.008 * f64::from((k * 7919) % 17) / 16.0;
        c.observe(truth(l), l + delay);
        if timesync && k % 50 == 25 {
            let rtt = 0.001 + 0.008 * f64::from((k * 104_729) % 13) / 12.0;
            c.observe_timesync(l, truth(l + rtt / 2.0), l + rtt);
        }
        let now = l + delay;
        if now >= warm {
            let err = (c.to_autopilot(now - 0.08).unwrap() - truth(now - 0.08)).abs();
            worst = worst.max(err);
            if now >= settled {
                worst_settled = worst_settled.max(err);
            }
        }
    }
    (c, worst, worst_settled)
}

#[test]
fn a_lagging_simulator_is_followed_where_one_offset_drifts() {
    // PX4's SIH at 0.9 of real time, TIMESYNC answered: one offset from
    // the fastest of the last 16 answers is up to 1.6 s off.
    let (c, worst, _) = fly(|l| 250.0 + 0.9 * l, &[], 60.0, true, 3.0, 3.0);
    assert!(worst < 0.004, "worst capture error {worst} s");
    assert!((c.rate() - 0.9).abs() < 1e-3, "rate {}", c.rate());
}

#[test]
fn a_simulator_at_speed_up_three_is_followed() {
    // SITL-FINDINGS 7: ArduPlane at speed-up 3, no TIMESYNC. The
    // least-delayed sample's delay counts three times in autopilot time.
    let (c, worst, _) = fly(|l| 40.0 + 3.0 * l, &[], 30.0, false, 3.0, 3.0);
    assert!(worst < 0.005, "worst capture error {worst} s");
    assert!((c.rate() - 3.0).abs() < 3e-3, "rate {}", c.rate());
}

#[test]
fn a_rate_that_changes_is_followed_within_the_window() {
    // Real time, then from 30 s a load slows the simulator to 0.85.
    let truth = |l: f64| if l < 30.0 { 10.0 + l } else { 40.0 + 0.85 * (l - 30.0) };
    let settle = 30.0 + WINDOW_S + TIMESYNC_KEEP_S + 1.0;
    let (c, worst, settled) = fly(truth, &[], 60.0, true, 3.0, settle);
    assert!(worst < 0.05, "worst capture error {worst} s");
    assert!(
        settled < 0.004,
        "capture error {settled} s once the window and the TIMESYNC answers are past the change"
    );
    assert!((c.rate() - 0.85).abs() < 1e-3, "rate {}", c.rate());
}

/// Real time; the simulator stands still from 20 to 23 s and goes on from
/// where it stopped.
fn paused(l: f64) -> f64 {
    if l < 20.0 {
        100.0 + l
    } else {
        120.0 + (l - 23.0).max(0.0)
    }
}

#[test]
fn a_paused_simulator_starts_the_fit_afresh() {
    let truth = paused;
    let (c, before, _) = fly(truth, &[(20.0, 23.0)], 20.0, true, 3.0, 3.0);
    assert!(before < 0.004, "worst capture error {before} s before the pause");
    assert_eq!(c.jumps(), 0);
    // Captures from the first 80 ms after it are of the pause itself.
    let (_, _, settled) = fly(truth, &[(20.0, 23.0)], 40.0, true, 3.0, 23.1);
    assert!(settled < 0.004, "worst capture error {settled} s after the pause");
}

#[test]
fn pauses_and_leaps_are_counted_and_the_rate_is_bounded() {
    let truth = paused;
    let (c, _, _) = fly(truth, &[(20.0, 23.0)], 40.0, false, 3.0, 3.0);
    assert_eq!((c.jumps(), c.resets()), (1, 0));
    // Autopilot time leaps 5 s ahead: a message cannot arrive early.
    let leap = |l: f64| if l < 20.0 { 100.0 + l } else { 105.0 + l };
    let (c, _, settled) = fly(leap, &[], 30.0, false, 3.0, 21.0);
    assert_eq!(c.jumps(), 1);
    assert!(settled < 0.004, "capture error {settled} s after the leap");
    // A clock all but stopped is believed at RATE_MIN only.
    let (c, _, _) = fly(|l| 100.0 + 0.01 * l, &[], 10.0, false, 1e9, 1e9);
    assert!((c.rate() - RATE_MIN).abs() < 1e-12, "rate {}", c.rate());
}

#[test]
fn the_least_delayed_message_sets_the_line() {
    let mut c = AutopilotClock::default();
    assert!(c.to_autopilot(1.0).is_none());
    // Autopilot time = local + 100, delays 2-10 ms, under a second: rate 1.
    for k in 0..50 {
        let ap = 100.0 + f64::from(k) * 0.02;
        let delay = 0.002 + 0.008 * f64::from(k % 5) / 4.0;
        c.observe(ap, ap - 100.0 + delay);
    }
    let t = c.to_autopilot(0.5).unwrap();
    assert!((t - 100.498).abs() < 1e-9, "{t}");
    assert!((c.rate() - 1.0).abs() < 1e-12);
    // A reboot: the autopilot restarts from 0.
    c.observe(0.0, 1.5);
    assert_eq!(c.resets(), 1);
    assert!((c.to_autopilot(1.6).unwrap() - 0.1).abs() < 1e-12);
    c.observe(f64::NAN, 1.7);
    assert!((c.to_autopilot(1.6).unwrap() - 0.1).abs() < 1e-12);
}

#[test]
fn timesync_removes_the_one_way_delay() {
    let mut c = AutopilotClock::default();
    // Autopilot time = local + 100; every ATTITUDE arrives 4 ms late.
    for k in 0..50 {
        let ap = 100.0 + f64::from(k) * 0.02;
        c.observe(ap, ap - 100.0 + 0.004);
    }
    assert!((c.to_autopilot(0.5).unwrap() - 100.496).abs() < 1e-9);
    // Round trips of 10 ms and 2 ms, symmetric: the 2 ms one wins and
    // gives the true time.
    c.observe_timesync(0.100, 100.105, 0.110);
    c.observe_timesync(0.200, 100.201, 0.202);
    assert!((c.to_autopilot(0.5).unwrap() - 100.5).abs() < 1e-9);
    assert!((c.timesync_delay().unwrap() - 0.004).abs() < 1e-9);
    // Garbage, slow and foreign answers change nothing.
    c.observe_timesync(0.3, f64::NAN, 0.301);
    c.observe_timesync(0.3, 100.8, 1.3);
    c.observe_timesync(0.4, 5.0, 0.401);
    assert!((c.to_autopilot(0.5).unwrap() - 100.5).abs() < 1e-9);
    // A reboot forgets the TIMESYNC answers too.
    c.observe(0.0, 5.0);
    assert!((c.to_autopilot(5.0).unwrap()).abs() < 1e-12);
    assert!(c.timesync_delay().is_none());
}

#[test]
fn unix_captures_map_onto_the_bridge_clock() {
    // Captured 80 ms before now.
    let l = local_from_unix(1_765_600_000.0, 1_765_600_000.08, 12.0);
    assert!((l - 11.92).abs() < 1e-6);
}

#[test]
fn the_control_clock_keeps_the_autopilots_pace_continuously() {
    let mut p = Pace::default();
    // A real autopilot: the clock model's noise around 1 changes nothing.
    for (l, r) in [(1.0, 1.004), (2.0, 0.97), (3.0, 1.049)] {
        p.follow(l, r);
        assert_eq!(p.rate(), 1.0);
        assert!((p.at(l) - l).abs() < 1e-12);
    }
    // A SITL at speed-up 3 from bridge second 10: continuous there, then 3x.
    p.follow(10.0, 3.006);
    assert!((p.at(10.0) - 10.0).abs() < 1e-12 && (p.at(11.0) - 13.006).abs() < 1e-9);
    // Small wobbles of the fitted rate keep the pace; a real change moves it.
    p.follow(11.0, 2.98);
    assert!((p.rate() - 3.006).abs() < 1e-12);
    p.follow(12.0, 1.5);
    let at12 = 10.0 + 2.0 * 3.006;
    assert!((p.at(12.0) - at12).abs() < 1e-9 && (p.at(14.0) - (at12 + 3.0)).abs() < 1e-9);
    assert!((p.local_of(p.at(13.7)) - 13.7).abs() < 1e-9);
    // Nonsense is ignored.
    for bad in [f64::NAN, f64::INFINITY, 0.0, -2.0] {
        p.follow(15.0, bad);
        assert_eq!(p.rate(), 1.5);
    }
    // Monotonic through every change.
    let mut q = Pace::default();
    let mut last = f64::NEG_INFINITY;
    for k in 0..400 {
        let l = f64::from(k) * 0.05;
        q.follow(l, 1.0 + f64::from(k % 7));
        assert!(q.at(l) > last);
        last = q.at(l);
    }
}
