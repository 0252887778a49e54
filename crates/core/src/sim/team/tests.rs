//! Teams in the closed loop, on paper-4.1 (target east at 7 m/s) from the
//! bunched start: the truth (each member's world) is the judge of the
//! phases, the ranges and the estimates; the commands are those the members'
//! controllers sent.

use super::*;

/// paper-4.1 cut to `secs` seconds.
fn scenario(secs: f64) -> Scenario {
    let s = Scenario::load("paper-4.1").unwrap();
    let mut spec = s.spec().clone();
    spec.duration_s = secs;
    Scenario::from_spec(spec).unwrap()
}

/// The spacing error by the clock (degrees) from `from` seconds.
fn spacing_after(run: &TeamRun, from: f64) -> f64 {
    summary::lap_spacing_rms(run, from).unwrap().to_degrees()
}

/// Every command within Eqs. 12-13.
fn within_limits(s: &TeamSummary, p: &Params) {
    assert!(s.max_yaw_rate <= p.uav.yaw_rate_max + 1e-9, "{}", s.max_yaw_rate);
    assert!(s.max_yaw_step <= p.uav.yaw_rate_step_max + 1e-9, "{}", s.max_yaw_step);
}

/// Two and three members, 15 m apart at the start, spread to even phases:
/// the spacing error by the clock (`summary::lap_spacing_rms`) from 130 s
/// on is below 15 degrees RMS as a team, while the same members alone stay
/// bunched (above 60 degrees, the test's contrast). The fused estimate is alive in every frame after the
/// turn-in, within 3 m and 0.6 m/s RMS of the truth, and better than the
/// best member's own estimate (position as the members see it, and
/// velocity, at most 0.8 of it: the members' GPS drift of 1.5 m bounds the
/// first); the target is in some
/// member's image in 99.9 % of the frames; every command is within the
/// limits.
#[test]
fn bunched_teams_spread_to_even_phases_with_one_fused_estimate() {
    let s = scenario(200.0);
    for n in [2, 3] {
        let team = run(&s, &TeamSpec::new(n, true), 3).unwrap();
        let alone = run(&s, &TeamSpec::new(n, false), 3).unwrap();
        let (ts, als) = (summarize(&team), summarize(&alone));
        let (spread, bunched) = (spacing_after(&team, 130.0), spacing_after(&alone, 130.0));
        assert!(spread < 15.0, "n = {n}: team spacing RMS {spread:.1} deg");
        assert!(bunched > 60.0, "n = {n}: alone spacing RMS {bunched:.1} deg");
        assert!((ts.fused_share - 1.0).abs() < 1e-12, "{ts:?}");
        let (fp, fv) = (ts.fused_position_rms_m.unwrap(), ts.fused_velocity_rms_mps.unwrap());
        assert!(fp < 3.0 && fv < 0.6, "n = {n}: fused {fp:.2} m, {fv:.2} m/s");
        let (fr, single) = (ts.fused_relative_rms_m.unwrap(), ts.single_position_rms_m.unwrap());
        assert!(
            fr <= 0.8 * single,
            "n = {n}: fused {fr:.2} m, best single {single:.2} m"
        );
        let single_v = ts.single_velocity_rms_mps.unwrap();
        assert!(
            fv <= 0.8 * single_v,
            "n = {n}: fused {fv:.2} m/s, best single {single_v:.2} m/s"
        );
        assert!(ts.in_image_any >= 0.999, "{ts:?}");
        within_limits(&ts, &team.params);
        within_limits(&als, &alone.params);
    }
}

/// Member 0 of three is lost at 60 s (its frames stop): the fused estimate
/// stays alive in every frame and within 3 m RMS, the two left close ranks
/// to half a turn apart (below 15 degrees RMS by the clock from 150 s),
/// and they keep
/// the target in an image and a member within R_M in 99.9 % of frames.
#[test]
fn a_lost_member_leaves_the_others_tracking_and_the_estimate_alive() {
    let s = scenario(220.0);
    let spec = TeamSpec {
        lose: Some((0, 60.0)),
        ..TeamSpec::new(3, true)
    };
    let team = run(&s, &spec, 4).unwrap();
    let ts = summarize(&team);
    assert!((ts.fused_share - 1.0).abs() < 1e-12, "{ts:?}");
    assert!(ts.fused_position_rms_m.unwrap() < 3.0, "{ts:?}");
    let after = spacing_after(&team, 150.0);
    assert!(after < 15.0, "two left: spacing RMS {after:.1} deg");
    let late: Vec<_> = team.frames.iter().filter(|f| f.t >= 60.0).collect();
    let seen = late
        .iter()
        .filter(|f| f.members[1..].iter().any(|m| m.in_image))
        .count();
    let near = late
        .iter()
        .filter(|f| f.members[1..].iter().any(|m| m.truth.range_m <= 100.0))
        .count();
    assert!(seen as f64 >= 0.999 * late.len() as f64, "{seen} of {}", late.len());
    assert!(near as f64 >= 0.999 * late.len() as f64, "{near} of {}", late.len());
    assert!(late.iter().all(|f| f.members[0].command.is_none()));
    within_limits(&ts, &team.params);
}

#[test]
fn a_team_out_of_range_is_refused() {
    let s = scenario(10.0);
    let e = run(&s, &TeamSpec::new(0, true), 1).unwrap_err();
    assert!(e.to_string().contains("1 to 8 members"), "{e}");
}

/// `proposed+est` (behind the guard, as `controller::build` makes it)
/// predicts with a shared estimate for the one step it is given, and with
/// its own again after: its estimate after the step is the shared one
/// (in this frame's heading), then its own.
#[test]
fn a_shared_estimate_stands_in_for_one_step() {
    let s = scenario(5.0);
    let mut world = World::new(&s, 2);
    world.advance(1.0);
    let frames = world.take_frames();
    let obs: Vec<_> = frames.iter().map(observation).collect();
    let mut c = controller::build(Method::ProposedEst, s.params());
    c.step(&obs[0]).unwrap();
    let own = c.target_estimate().unwrap();
    let shared = TargetEstimate {
        relative: [own.relative[0] + 40.0, own.relative[1] - 30.0],
        velocity: [3.0, -2.0],
        ..own
    };
    c.share_estimate(Some(shared));
    c.step(&obs[1]).unwrap();
    let e = c.target_estimate().unwrap();
    assert_eq!(e.relative, shared.relative);
    assert_eq!(e.velocity, shared.velocity);
    assert_eq!(e.yaw, obs[1].attitude.yaw);
    c.step(&obs[2]).unwrap();
    let back = c.target_estimate().unwrap();
    assert!((back.relative[0] - shared.relative[0]).abs() > 20.0, "{back:?}");
}
