//! The loop alone: no session, no clock, no task. Each test feeds messages
//! with chosen times and reads the effects.

use super::*;
use crate::wire::Cmd;
use crate::wire::ownership::{self, Roster};

const DT: f64 = 1.0 / 16.0;

fn state(t: f64) -> State {
    State {
        t,
        tilt: -0.6,
        x: Some(0.0),
        y: Some(0.0),
        ..State::default()
    }
}

fn pixels(t: f64, seq: u64) -> Pixels {
    Pixels {
        schema: wire::SCHEMA,
        t,
        seq,
        detected: true,
        u: Some(40.0),
        v: Some(-30.0),
        f: Params::default().camera.focal_px,
        width: Params::default().camera.width_px,
        height: Params::default().camera.height_px,
    }
}

fn new_loop(config: LoopConfig) -> VehicleLoop {
    let mut out = Vec::new();
    let lp = VehicleLoop::new("uav1", config, Params::default(), 0.0, &mut out);
    assert!(
        matches!(&out[..], [Effect::Record(Event::Vehicle(v))] if v.params.is_some() && v.loop_config.as_ref().is_some_and(|c| c.station == "ground")),
        "{out:?}"
    );
    lp
}

fn alone() -> Roster {
    Roster::of(["ground"])
}

/// One state and one frame at `t`; the effects.
fn frame(lp: &mut VehicleLoop, t: f64, seq: u64, stations: &Roster) -> (Option<Step>, Vec<Effect>) {
    let mut out = Vec::new();
    lp.on_state(t, state(t), &mut out);
    let members = Membership::new(stations, 5);
    let step = lp.on_pixels(t, pixels(t, seq), members, &mut out);
    (step, out)
}

fn commands(out: &[Effect]) -> Vec<&Cmd> {
    out.iter()
        .filter_map(|e| match e {
            Effect::Command(c) => Some(c),
            _ => None,
        })
        .collect()
}

fn rejections(out: &[Effect]) -> Vec<String> {
    out.iter()
        .filter_map(|e| match e {
            Effect::Fleet(FleetUpdate::Rejected { label, .. }) => Some(label.clone()),
            _ => None,
        })
        .collect()
}

#[test]
fn a_frame_in_order_is_answered_in_the_order_of_its_effects() {
    let mut lp = new_loop(LoopConfig::default());
    let (step, out) = frame(&mut lp, 1.0, 1, &alone());
    let step = step.expect("a valid frame makes a step");
    let kinds: Vec<&str> = out
        .iter()
        .map(|e| match e {
            Effect::Record(Event::State(_)) => "state",
            Effect::Record(Event::Pixels(_)) => "pixels",
            Effect::Record(Event::Owner(_)) => "owner",
            Effect::Command(_) => "cmd",
            Effect::Status(_) => "status",
            Effect::Sample { commanded: true, .. } => "sample",
            _ => "other",
        })
        .filter(|k| *k != "other")
        .collect();
    assert_eq!(kinds, ["state", "pixels", "owner", "cmd", "status", "sample"]);
    let c = commands(&out)[0];
    assert_eq!((c.t, c.seq, c.station.as_str(), c.term), (1.0, 1, "ground", 5));
    assert_eq!(c.yaw_rate, step.command.yaw_rate);
    assert_eq!(c.mode, step.mode);
}

#[test]
fn frames_out_of_order_are_refused_and_a_consistent_run_is_a_restart() {
    let mut lp = new_loop(LoopConfig::default());
    let s = alone();
    for k in 1..=5u64 {
        frame(&mut lp, 10.0 + k as f64 * DT, k, &s);
    }
    // Repeated and older frames: refused, no command.
    let (step, out) = frame(&mut lp, 10.0 + 5.0 * DT, 5, &s);
    assert!(step.is_none() && commands(&out).is_empty());
    assert!(rejections(&out).contains(&"pixels:order".to_owned()), "{out:?}");
    // The vehicle rebooted: its clock starts again near 0. Two refusals,
    // then the third consistent one is taken as a restart.
    let mut answered = Vec::new();
    for k in 1..=3u64 {
        let (step, out) = frame(&mut lp, k as f64 * DT, k, &s);
        answered.push(step.is_some());
        if k == 3 {
            assert!(
                // The state that comes with the frame restarts first, and
                // the reset takes the frame's stream with it.
                out.iter().any(|e| matches!(
                    e,
                    Effect::Record(Event::Restarted(r)) if r.stream == event::Stream::State
                )),
                "{out:?}"
            );
        }
    }
    assert_eq!(answered, [false, false, true]);
    assert!(lp.rejected() >= 3);
}

#[test]
fn a_frame_far_in_the_future_or_leaping_is_refused() {
    let mut lp = new_loop(LoopConfig::default());
    let s = alone();
    frame(&mut lp, 1.0, 1, &s);
    let mut out = Vec::new();
    let members = Membership::new(&s, 0);
    assert!(lp.on_pixels(1.1, pixels(20.0, 2), members, &mut out).is_none());
    assert!(lp.on_pixels(1.1, pixels(1.1, 5000), members, &mut out).is_none());
    assert_eq!(rejections(&out), ["pixels:future", "pixels:leap"]);
    // No state near the frame's time.
    assert!(lp.on_pixels(1.2, pixels(1.9, 3), members, &mut out).is_none());
    assert_eq!(rejections(&out).last().unwrap(), "pixels:nostate");
}

#[test]
fn pause_loiters_with_the_gimbal_held_and_commands_stay_within_limits() {
    let mut lp = new_loop(LoopConfig::default());
    let s = alone();
    let mut out = Vec::new();
    lp.configure(&wire::Change::pause(true), &mut out).unwrap();
    assert!(out.contains(&Effect::Fleet(FleetUpdate::Paused(true))));
    let p = Params::default();
    let mut previous = 0.0_f64;
    for k in 1..=40u64 {
        let (step, out) = frame(&mut lp, k as f64 * DT, k, &s);
        let step = step.unwrap();
        assert_eq!(step.mode, Mode::Paused);
        let c = commands(&out)[0];
        assert_eq!(c.mode, Mode::Paused);
        assert!(c.yaw_rate.abs() <= p.uav.yaw_rate_max + 1e-12);
        assert!(
            (c.yaw_rate - previous).abs() <= p.uav.yaw_rate_step_max + 1e-12,
            "{c:?}"
        );
        assert!(c.pan_rate.abs() <= p.gimbal.pan_rate_max && c.tilt_rate.abs() <= p.gimbal.tilt_rate_max);
        previous = c.yaw_rate;
    }
    // The safe orbit is clockwise: the yaw rate settled negative.
    assert!(previous < 0.0, "{previous}");
}

#[test]
fn the_link_turns_stale_without_data_and_no_command_goes_out_without_the_token() {
    let mut lp = new_loop(LoopConfig::default());
    let s = alone();
    frame(&mut lp, 1.0, 1, &s);
    let mut out = Vec::new();
    lp.tick(1.5, &mut out);
    assert_eq!(lp.link(), LinkState::Alive);
    lp.tick(2.1, &mut out);
    assert_eq!(lp.link(), LinkState::Stale);
    assert!(out.contains(&Effect::Fleet(FleetUpdate::Link(LinkState::Stale))));
    assert!(
        out.iter()
            .any(|e| matches!(e, Effect::Status(st) if st.mode == Mode::Stale))
    );
    // Fresh data revives it.
    let (_, out) = frame(&mut lp, 2.2, 2, &s);
    assert_eq!(lp.link(), LinkState::Alive);
    assert_eq!(commands(&out).len(), 1);
    // The token vanishes: stale at once, and frames are not answered.
    let mut out = Vec::new();
    lp.on_token(2.3, false, &mut out);
    assert_eq!(lp.link(), LinkState::Stale);
    let (step, out) = frame(&mut lp, 2.4, 3, &s);
    assert!(step.is_some() && commands(&out).is_empty(), "{out:?}");
    // Forgotten after forget_stale_s.
    let mut out = Vec::new();
    lp.tick(2.3 + 61.0, &mut out);
    assert_eq!(out.last(), Some(&Effect::Forget));
}

#[test]
fn a_vehicle_without_usable_frames_is_uncommanded_with_the_last_rejection() {
    let mut lp = new_loop(LoopConfig::default());
    let mut out = Vec::new();
    // States only, no frame: no command for longer than valid_ms.
    for k in 0..10 {
        lp.on_state(f64::from(k) * 0.1, state(f64::from(k) * 0.1), &mut out);
    }
    lp.reject(
        Rejection::new(Source::Pixels, RejectKind::Observation, "pixels: a reason"),
        &mut out,
    );
    out.clear();
    lp.tick(0.9, &mut out);
    let reason = out.iter().find_map(|e| match e {
        Effect::Fleet(FleetUpdate::Uncommanded(r)) => Some(r.clone()),
        _ => None,
    });
    let reason = reason.flatten().expect("uncommanded after valid_ms");
    assert!(
        reason.contains("valid_ms (500 ms)") && reason.contains("a reason"),
        "{reason}"
    );
}

#[test]
fn another_owner_means_standing_by_and_the_owner_claims_a_term_above_the_vehicle() {
    let id = "uav1";
    let mut both = Roster::of(["ground", "other"]);
    let owner = ownership::owner(id, both.alive()).unwrap().to_owned();
    // The owner announces its claim with its term.
    both.set_claim(id, &owner, 1_000, true);
    let config = LoopConfig {
        station: if owner == "ground" { "other" } else { "ground" }.to_owned(),
        ..LoopConfig::default()
    };
    let mut out = Vec::new();
    let mut lp = VehicleLoop::new(id, config.clone(), Params::default(), 0.0, &mut out);
    let mut out = Vec::new();
    lp.on_state(1.0, state(1.0), &mut out);
    let step = lp.on_pixels(1.0, pixels(1.0, 1), Membership::new(&both, 7), &mut out);
    assert!(
        step.is_some() && commands(&out).is_empty(),
        "the standby commands: {out:?}"
    );
    assert!(out.contains(&Effect::Fleet(FleetUpdate::Owner(Some(owner.clone())))));
    // The owner's station vanishes: this one takes over, above the term the
    // owner announced (which the vehicle reports).
    let alone = Roster::of([config.station.as_str()]);
    let mut out = Vec::new();
    let reported = State {
        cmd_station: Some(owner),
        cmd_term: Some(1_000),
        ..state(1.1)
    };
    lp.on_state(1.1, reported, &mut out);
    lp.on_pixels(1.1, pixels(1.1, 2), Membership::new(&alone, 7), &mut out);
    let c = commands(&out);
    assert_eq!(c.len(), 1);
    assert!(c[0].term > 1_000, "{c:?}");
}

/// Through the loop: a change is recorded as received, then what it brings
/// about; a bad one is recorded refused, naming the field, and changes
/// nothing; a read records nothing.
#[test]
fn changes_are_recorded_typed_and_validated() {
    let ok = wire::decode_change(br#"{"perception":{"desired_radius_m":60.0},"paused":true}"#).unwrap();
    let bad = wire::decode_change(br#"{"perception":{"desired_radius_m":5.0}}"#).unwrap();
    let mut lp = new_loop(LoopConfig::default());
    let mut out = Vec::new();
    let reply = lp.configure(&ok, &mut out).unwrap();
    assert_eq!(reply.params.perception.desired_radius_m, 60.0);
    let recorded: Vec<&Event> = out
        .iter()
        .filter_map(|e| match e {
            Effect::Record(ev) => Some(ev),
            _ => None,
        })
        .collect();
    assert!(
        matches!(&recorded[..], [Event::Change(c), Event::Params(_), Event::Paused(p)]
            if c.change == ok && c.refused.is_none() && p.paused),
        "{recorded:?}"
    );
    out.clear();
    let err = lp.configure(&bad, &mut out).unwrap_err();
    assert!(err.contains("perception.desired_radius_m"), "{err}");
    assert!(
        matches!(&out[..], [Effect::Record(Event::Change(c))] if c.refused.as_deref() == Some(err.as_str())),
        "{out:?}"
    );
    assert_eq!(lp.params().perception.desired_radius_m, 60.0);
    out.clear();
    lp.configure(&wire::Change::default(), &mut out).unwrap();
    assert!(out.is_empty(), "{out:?}");
    // Valid field by field, but no orbit fits inside R_M - dR = 30 m (the
    // turn radius is 32 m): refused by name, and recorded as refused.
    let unflyable = wire::decode_change(br#"{"perception":{"range_margin_m":70.0,"desired_radius_m":40.0}}"#).unwrap();
    let err = lp.configure(&unflyable, &mut out).unwrap_err();
    assert!(err.starts_with("perception.range_limit_m: R_M - dR = 30.0 m"), "{err}");
    assert!(
        matches!(&out[..], [Effect::Record(Event::Change(c))] if c.refused.as_deref() == Some(err.as_str())),
        "{out:?}"
    );
    assert_eq!(lp.params().perception.range_margin_m, 12.0);
}

#[test]
fn the_vehicles_camera_is_taken_when_it_differs() {
    let mut lp = new_loop(LoopConfig::default());
    let s = alone();
    let mut out = Vec::new();
    lp.on_state(1.0, state(1.0), &mut out);
    let other = Pixels {
        f: 900.0,
        width: 1920,
        height: 1080,
        ..pixels(1.0, 1)
    };
    let members = Membership::new(&s, 0);
    assert!(lp.on_pixels(1.0, other, members, &mut out).is_some());
    let cam = &lp.params().camera;
    assert_eq!((cam.focal_px, cam.width_px, cam.height_px), (900.0, 1920, 1080));
}

#[test]
fn a_standby_takes_over_from_a_silent_owner_and_hands_back_when_it_returns() {
    let id = "uav1";
    let mut both = Roster::of(["ground", "other"]);
    let owner = ownership::owner(id, both.alive()).unwrap().to_owned();
    let me = if owner == "ground" { "other" } else { "ground" };
    both.set_claim(id, &owner, 5, true);
    let config = LoopConfig {
        station: me.to_owned(),
        ..LoopConfig::default()
    };
    let mut out = Vec::new();
    let mut lp = VehicleLoop::new(id, config, Params::default(), 0.0, &mut out);
    // The vehicle applies the owner's command of each frame (term 5).
    let applied = |t: f64, seq: u64, station: &str, term: u64| State {
        cmd_seq: Some(seq),
        cmd_station: Some(station.to_owned()),
        cmd_term: Some(term),
        ..state(t)
    };
    let mut sent = Vec::new();
    let stepped = std::cell::RefCell::new(Vec::new());
    let mut k = 0u64;
    let mut step = |lp: &mut VehicleLoop, s: State, roster: &Roster| {
        k += 1;
        let t = s.t;
        let mut out = Vec::new();
        lp.on_state(t, s, &mut out);
        if lp
            .on_pixels(t, pixels(t, k), Membership::new(roster, 10), &mut out)
            .is_some()
        {
            stepped.borrow_mut().push(k);
        }
        commands(&out).into_iter().cloned().collect::<Vec<_>>()
    };
    // 24 frames of the owner's answers: a rhythm (16 gaps and more).
    const R: u64 = 24;
    for i in 1..=R {
        let t = i as f64 * DT;
        sent.extend(step(&mut lp, applied(t, i.saturating_sub(1), &owner, 5), &both));
    }
    assert!(
        sent.is_empty(),
        "the standby commanded while the owner answered: {sent:?}"
    );
    // The owner freezes: the vehicle's last applied command stays at seq R - 1.
    let mut first_taken = None;
    for i in R + 1..=R + 24 {
        let t = i as f64 * DT;
        let c = step(&mut lp, applied(t, R - 1, &owner, 5), &both);
        if first_taken.is_none() && !c.is_empty() {
            first_taken = Some(t);
        }
        sent.extend(c);
    }
    let taken = first_taken.expect("the standby never took over");
    // Silent for more than valid_ms / 2 after the last applied command
    // (seen at t = R DT), and long before the vehicle's failsafe.
    let silent_for = taken - R as f64 * DT;
    assert!(
        silent_for > 0.25 && silent_for <= 0.25 + 2.0 * DT,
        "took over at {taken}"
    );
    // While the owner answered, the standby stepped on one frame in four
    // (the frames its first state arrived with aside); from the owner's
    // first late frame (valid_ms / 4 after the last applied command) it
    // steps on every frame, so the frame it takes over on follows steps.
    let taken_k = (taken / DT).round() as u64;
    let stepped = stepped.borrow().clone();
    let rhythm = stepped.iter().filter(|k| (2..=R).contains(k)).count() as u64;
    assert!(
        rhythm.abs_diff((R - 1) / u64::from(super::ownership::STANDBY_STEP_EVERY)) <= 1,
        "the standby stepped on {rhythm} of {} frames: {stepped:?}",
        R - 1
    );
    let late_from = R + 3;
    assert!(
        (late_from..=taken_k).all(|k| stepped.contains(&k)),
        "the standby rested on a late frame: {stepped:?} (took over at frame {taken_k})"
    );
    assert!(sent.iter().all(|c| c.station == me && c.term > 5), "{sent:?}");
    // The vehicle follows the standby now (which claims it as a stand-in).
    let term = sent[0].term;
    both.set_claim(id, me, term, true);
    for i in R + 25..=R + 28 {
        let t = i as f64 * DT;
        assert!(!step(&mut lp, applied(t, i - 1, me, term), &both).is_empty());
    }
    // A state saying the owner came back above, which the owner does not
    // announce, moves nothing: the standby keeps commanding.
    for i in R + 29..=R + 31 {
        let t = i as f64 * DT;
        assert!(
            !step(&mut lp, applied(t, i - 1, &owner, term + 1), &both).is_empty(),
            "the standby stood by on the vehicle's word alone"
        );
    }
    // The owner is back and claims above: the standby stands by again.
    both.set_claim(id, &owner, term + 1, true);
    for i in R + 32..=R + 37 {
        let t = i as f64 * DT;
        assert!(
            step(&mut lp, applied(t, i - 1, &owner, term + 1), &both).is_empty(),
            "the standby fought the returning owner"
        );
    }
}

/// Slots for one vehicle at most.
struct One(std::sync::Mutex<Option<String>>);

impl Slots for One {
    fn take(&self, id: &str) -> bool {
        let mut g = self.0.lock().unwrap();
        match g.as_deref() {
            Some(held) => held == id,
            None => {
                *g = Some(id.to_owned());
                true
            }
        }
    }
    fn room(&self, id: &str) -> bool {
        self.0.lock().unwrap().as_deref().is_none_or(|h| h == id)
    }
    fn release(&self, id: &str) {
        let mut g = self.0.lock().unwrap();
        if g.as_deref() == Some(id) {
            *g = None;
        }
    }
}

/// A vehicle id whose order over these stations is `want`.
fn vehicle_ordered(r: &Roster, want: &[&str]) -> String {
    (0..10_000)
        .map(|v| format!("uav{v}"))
        .find(|id| r.order(id) == want)
        .expect("no such vehicle id")
}

#[test]
fn a_third_station_is_passive_runs_no_controller_and_never_takes_over() {
    let mut three = Roster::of(["a", "b", "c"]);
    let id = vehicle_ordered(&three, &["a", "b", "c"]);
    three.set_claim(&id, "a", 5, true);
    for (me, heir) in [("b", true), ("c", false)] {
        let config = LoopConfig {
            station: me.to_owned(),
            ..LoopConfig::default()
        };
        let mut out = Vec::new();
        let mut lp = VehicleLoop::new(&id, config, Params::default(), 0.0, &mut out);
        let mut taken = false;
        let mut steps = 0;
        for i in 1..=32u64 {
            let t = i as f64 * DT;
            // The owner's command stops being applied after frame 4.
            let s = State {
                cmd_seq: Some(i.min(4)),
                cmd_station: Some("a".to_owned()),
                cmd_term: Some(5),
                ..state(t)
            };
            let mut out = Vec::new();
            lp.on_state(t, s, &mut out);
            let step = lp.on_pixels(t, pixels(t, i), Membership::new(&three, 9), &mut out);
            assert!(heir || step.is_none(), "{me}: a step only for the heir");
            steps += usize::from(step.is_some());
            taken |= !commands(&out).is_empty();
        }
        // The owner is late from frame 7 on: the heir steps on every frame
        // from then.
        assert!(!heir || steps >= 26, "{me} stepped on {steps} of 32 frames");
        assert_eq!(lp.passive(), !heir);
        assert_eq!(lp.owner(), Some("a"));
        assert_eq!(taken, heir, "{me} takes over the silent owner only as the heir");
    }
}

#[test]
fn a_station_without_a_slot_passes_the_vehicle_to_the_next_and_says_when_none_takes_it() {
    let two = Roster::of(["a", "b"]);
    let first = vehicle_ordered(&two, &["a", "b"]);
    let second = (0..10_000)
        .map(|v| format!("uav{v}"))
        .find(|id| *id != first && two.order(id) == ["a", "b"])
        .unwrap();
    let slots = One(std::sync::Mutex::new(None));
    let config = LoopConfig {
        station: "a".to_owned(),
        ..LoopConfig::default()
    };
    let members = Membership {
        stations: &two,
        unix_ms: 9,
        slots: &slots,
    };
    let run = |id: &str| {
        let mut out = Vec::new();
        let mut lp = VehicleLoop::new(id, config.clone(), Params::default(), 0.0, &mut out);
        let mut out = Vec::new();
        lp.on_state(1.0, state(1.0), &mut out);
        lp.on_pixels(1.0, pixels(1.0, 1), members, &mut out);
        (lp, out)
    };
    let (lp1, out1) = run(&first);
    assert_eq!(lp1.owner(), Some("a"));
    let claimed = |out: &[Effect]| out.iter().any(|e| matches!(e, Effect::Claim(Some(_))));
    assert!(claimed(&out1) && commands(&out1).len() == 1);
    // The one slot is taken: the next vehicle goes to b, a stands by.
    let (lp2, out2) = run(&second);
    assert_eq!(lp2.owner(), Some("b"));
    assert!(!claimed(&out2) && commands(&out2).is_empty());
    // Without room it is not b's heir either: passive.
    assert!(lp2.passive());
    // b full too and claiming neither: nobody takes it.
    let mut full = two.clone();
    full.set_full("b", true);
    let mut out = Vec::new();
    let mut lp3 = lp2;
    lp3.on_state(1.1, state(1.1), &mut out);
    lp3.on_pixels(
        1.1,
        pixels(1.1, 2),
        Membership {
            stations: &full,
            ..members
        },
        &mut out,
    );
    assert_eq!(lp3.owner(), None);
    lp3.tick(1.1 + 0.6, &mut out);
    assert!(
        out.iter().any(
            |e| matches!(e, Effect::Fleet(FleetUpdate::Uncommanded(Some(r))) if r.contains("every station is full"))
        ),
        "{out:?}"
    );
}

#[test]
fn a_displaced_owner_waits_before_it_takes_back_and_a_standby_does_not_flap() {
    let two = Roster::of(["a", "b"]);
    let id = vehicle_ordered(&two, &["a", "b"]);
    let mk = |me: &str| {
        let config = LoopConfig {
            station: me.to_owned(),
            ..LoopConfig::default()
        };
        let mut out = Vec::new();
        VehicleLoop::new(&id, config, Params::default(), 0.0, &mut out)
    };
    // The stations' claims as each one announces them.
    let claiming = |station: &str, term: u64| {
        let mut r = two.clone();
        r.set_claim(&id, station, term, true);
        r
    };
    let applied = |t: f64, seq: u64, station: &str, term: u64| State {
        cmd_seq: Some(seq),
        cmd_station: Some(station.to_owned()),
        cmd_term: Some(term),
        ..state(t)
    };
    let step = |lp: &mut VehicleLoop, s: State, k: u64, roster: &Roster| {
        let t = s.t;
        let mut out = Vec::new();
        lp.on_state(t, s, &mut out);
        lp.on_pixels(t, pixels(t, k), Membership::new(roster, 9), &mut out);
        commands(&out).into_iter().cloned().collect::<Vec<_>>()
    };
    // The owner commands, then the vehicle follows b (which took over and
    // claims it).
    let mut a = mk("a");
    let c = step(&mut a, state(DT), 1, &two);
    let term = c[0].term;
    let b_claims = claiming("b", term + 1);
    let mut back = None;
    for k in 2..=80u64 {
        let t = k as f64 * DT;
        if !step(&mut a, applied(t, k - 1, "b", term + 1), k, &b_claims).is_empty() && back.is_none() {
            back = Some(t);
        }
    }
    let back = back.expect("the owner never took its vehicle back");
    assert!(
        (2.0 * DT + REHOME_HOLD_S - DT..=2.0 * DT + REHOME_HOLD_S + 2.0 * DT).contains(&back),
        "took back at {back} s"
    );
    // The heir hands back, and does not take over again within a second
    // even though the owner's answers then stop.
    let mut b = mk("b");
    let a5 = claiming("a", 5);
    for k in 1..=8u64 {
        let t = k as f64 * DT;
        assert!(step(&mut b, applied(t, k - 1, "a", 5), k, &a5).is_empty());
    }
    let mut taken_at = None;
    for k in 9..=20u64 {
        let t = k as f64 * DT;
        if !step(&mut b, applied(t, 7, "a", 5), k, &a5).is_empty() {
            taken_at = Some(t);
            break;
        }
    }
    let taken_at = taken_at.expect("the heir never took over");
    // a takes it back (it claims above b's term): b hands back at once ...
    let a_max = claiming("a", u64::MAX - 1);
    let k0 = (taken_at / DT).round() as u64 + 1;
    let t = k0 as f64 * DT;
    assert!(step(&mut b, applied(t, k0 - 1, "a", u64::MAX - 1), k0, &a_max).is_empty());
    // ... and, though a falls silent at once, waits a second before it
    // takes over again.
    let mut again = None;
    for k in k0 + 1..=k0 + 40 {
        let t = k as f64 * DT;
        if !step(&mut b, applied(t, k0 - 1, "a", u64::MAX - 1), k, &a_max).is_empty() {
            again = Some(t);
            break;
        }
    }
    let again = again.expect("the heir never took over again");
    assert!(
        again - t >= FLAP_GUARD_S - 1e-9,
        "took over again {} s after handing back",
        again - t
    );
}

/// Ticking only at `next_deadline` does every piece of work ticking
/// blindly does: the uncommanded rule, the stale link, forgetting.
#[test]
fn next_deadline_says_when_a_tick_has_work_and_ticking_there_does_it() {
    let config = LoopConfig::default();
    let valid = f64::from(config.valid_ms) / 1000.0;
    let mut lp = new_loop(config.clone());
    // Born at 0 with nothing sent: the uncommanded rule is due at valid_ms.
    assert!((lp.next_deadline() - valid).abs() < 1e-12, "{}", lp.next_deadline());
    let (_, out) = frame(&mut lp, 0.2, 1, &alone());
    assert_eq!(commands(&out).len(), 1);
    lp.command_sent(0.2);
    // An accepted message asks for a re-check within RECHECK_S of the
    // last tick (here at once: the loop has not ticked since its birth).
    assert!((lp.next_deadline() - RECHECK_S).abs() < 1e-12, "{}", lp.next_deadline());
    let mut out = Vec::new();
    lp.tick(0.2, &mut out);
    assert!(out.is_empty(), "{out:?}");
    // Then the command's validity runs out first (0.2 + valid_ms).
    let due = lp.next_deadline();
    assert!((due - (0.2 + valid)).abs() < 1e-12, "{due}");
    lp.tick(due - 1e-3, &mut out);
    assert!(out.is_empty(), "nothing is due before the deadline: {out:?}");
    lp.tick(due, &mut out);
    assert!(
        out.iter()
            .any(|e| matches!(e, Effect::Fleet(FleetUpdate::Uncommanded(Some(r))) if r.contains("valid_ms"))),
        "{out:?}"
    );
    // Next the data timeout: the frame's data at 0.2 plus data_timeout_s.
    let due = lp.next_deadline();
    assert!((due - (0.2 + config.data_timeout_s())).abs() < 1e-12, "{due}");
    let mut out = Vec::new();
    lp.tick(due, &mut out);
    assert_eq!(lp.link(), LinkState::Stale);
    // Stale: only forgetting is left, forget_stale_s later.
    let due2 = lp.next_deadline();
    assert!((due2 - (due + config.forget_stale_s)).abs() < 1e-9, "{due2}");
    let mut out = Vec::new();
    lp.tick(due2, &mut out);
    assert!(out.iter().any(|e| matches!(e, Effect::Forget)), "{out:?}");
}

/// A rejection is flushed to the recording at most a second after the
/// previous flush, so the deadline includes it while any is counted.
#[test]
fn next_deadline_includes_the_rejections_flush() {
    let mut lp = new_loop(LoopConfig::default());
    let mut out = Vec::new();
    lp.on_state_bytes(0.1, b"not json", &mut out);
    assert!(lp.next_deadline() <= 1.0 + 1e-12, "{}", lp.next_deadline());
    let mut out = Vec::new();
    lp.tick(1.0, &mut out);
    assert!(
        out.iter().any(|e| matches!(e, Effect::Record(Event::Rejected(_)))),
        "{out:?}"
    );
}

/// One vocabulary: the loop's settings carry the station file's names and
/// units, and a recording written when they were in seconds still reads.
#[test]
fn a_loop_config_recorded_in_seconds_still_reads() {
    let mut old = serde_json::to_value(LoopConfig::default()).unwrap();
    let map = old.as_object_mut().unwrap();
    assert!(map.remove("data_timeout_ms").is_some() && map.remove("max_state_lead_ms").is_some());
    map.insert("data_timeout_s".into(), serde_json::json!(1.5));
    map.insert("max_state_lead_s".into(), serde_json::json!(0.2));
    let c: LoopConfig = serde_json::from_value(old).unwrap();
    assert_eq!((c.data_timeout_ms, c.max_state_lead_ms), (1500, 200));
    assert!((c.data_timeout_s() - 1.5).abs() < 1e-12);
    let again: LoopConfig = serde_json::from_value(serde_json::to_value(&c).unwrap()).unwrap();
    assert_eq!(again, c);
}

/// Issue 25: the autopilot's refusals a vehicle reports reach the fleet
/// view once per change, never on every `state`, and a vehicle that
/// reports none (today's contract) changes nothing.
#[test]
fn the_autopilot_refusals_a_state_reports_reach_the_fleet_view_once_per_change() {
    let mut lp = new_loop(LoopConfig::default());
    let refusals = |out: &[Effect]| -> Vec<(u64, Option<String>)> {
        out.iter()
            .filter_map(|e| match e {
                Effect::Fleet(FleetUpdate::AutopilotRefused { count, last }) => {
                    Some((*count, last.as_ref().map(|l| l.answer.clone())))
                }
                _ => None,
            })
            .collect()
    };
    let mut out = Vec::new();
    lp.on_state(0.1, state(0.1), &mut out);
    assert!(refusals(&out).is_empty(), "{out:?}");
    let refused = wire::AutopilotRefusal::new("SET_MESSAGE_INTERVAL 30 at 50 Hz", 511, 2, "asked again at 40 Hz");
    let with = |t: f64, count: u64, last: &wire::AutopilotRefusal| State {
        autopilot_refused: Some(count),
        autopilot_refusal: Some(last.clone()),
        ..state(t)
    };
    let mut seen = Vec::new();
    for (k, (count, last)) in [
        (1, refused.clone()),
        (1, refused.clone()),
        (1, refused.clone().answered("asked again at 40 Hz, granted")),
        (1, refused.clone().answered("asked again at 40 Hz, granted")),
        (2, refused.clone()),
    ]
    .iter()
    .enumerate()
    {
        let mut out = Vec::new();
        lp.on_state(
            0.2 + 0.05 * k as f64,
            with(0.2 + 0.05 * k as f64, *count, last),
            &mut out,
        );
        seen.extend(refusals(&out));
    }
    let answer = |a: &str| Some(a.to_owned());
    assert_eq!(
        seen,
        [
            (1, answer("asked again at 40 Hz")),
            (1, answer("asked again at 40 Hz, granted")),
            (2, answer("asked again at 40 Hz")),
        ]
    );
}
