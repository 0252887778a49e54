//! The paper's claims as checks on closed-loop runs, shared by the
//! integration tests and `examples/reproduce.rs`,
//! which prints the tables of `docs/REPRODUCTION.md`.
//!
//! A [`Variant`] moves one or more parameters away from the defaults (R_d,
//! N_p, a_max, the target's speed, the reading of Eq. 40), so the same
//! checks give the sensitivity table. Pure core: runs in threads, no I/O.

use crate::config::SwitchReading;
use crate::controller::Method;
use crate::sim::metrics::{Summary, summarize};
use crate::sim::runner::run;
use crate::sim::scenario::{Scenario, ScenarioError};

/// One claim of the paper.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Claim {
    /// 4.1: the proposed max R <= R_M while LSM's > R_M; RMSE(s2) proposed < LSM.
    S41,
    /// 4.2: the proposed longest excursion beyond R_M is shorter than
    /// `P_1,soft`'s (the paper's `P_1,soft` leaves the range every time for
    /// more than 9 s). Runs in which neither leaves the range do not test
    /// the claim: it is untested ([`Outcome::untested`]), not held.
    S42,
    /// 4.3: the proposed max R is below LSM's and at most 105 m.
    S43,
    /// 5.4 circle: R never exceeds R_M.
    S54Circle,
    /// 5.4 sharp turn: after the turn, the target is back inside within 6 s.
    S54Sharp,
}

impl Claim {
    /// Every claim, in the paper's order.
    pub const ALL: [Claim; 5] = [Claim::S41, Claim::S42, Claim::S43, Claim::S54Circle, Claim::S54Sharp];

    /// The shipped scenario it runs.
    pub fn scenario(self) -> &'static str {
        match self {
            Claim::S41 => "paper-4.1",
            Claim::S42 => "paper-4.2",
            Claim::S43 => "paper-4.3",
            Claim::S54Circle => "paper-5.4-circle",
            Claim::S54Sharp => "paper-5.4-sharp-turn",
        }
    }

    /// The methods it compares, the proposed method first.
    pub fn methods(self) -> Vec<Method> {
        match self {
            Claim::S41 => vec![Method::Proposed, Method::Lsm],
            Claim::S42 => vec![Method::Proposed, Method::P1soft],
            Claim::S43 => vec![Method::Proposed, Method::Lsm, Method::Pbvs],
            Claim::S54Circle | Claim::S54Sharp => vec![Method::Proposed],
        }
    }

    /// A short label for tables.
    pub fn label(self) -> &'static str {
        match self {
            Claim::S41 => "4.1 max R<=R_M<LSM, RMSE<LSM",
            Claim::S42 => "4.2 longest exc. < P1soft",
            Claim::S43 => "4.3 max R < LSM, <=105 m",
            Claim::S54Circle => "5.4 circle R<=R_M",
            Claim::S54Sharp => "5.4 sharp turn back <=6 s",
        }
    }
}

/// Departures from a scenario's parameters; `None` keeps the scenario's.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Variant {
    /// `R_d`, metres.
    pub desired_radius_m: Option<f64>,
    /// `N_p`, steps.
    pub horizon: Option<usize>,
    /// `a_max`, rad/s per step.
    pub yaw_rate_step_max: Option<f64>,
    /// Factor on every target speed (1 keeps them).
    pub speed_factor: Option<f64>,
    /// The reading of Eq. 40.
    pub switching: Option<SwitchReading>,
}

impl Variant {
    /// The scenario with this variant applied, validated.
    ///
    /// # Errors
    /// The scenario does not load, or the variant makes it invalid (e.g. an
    /// `R_d` outside Eqs. 17-18).
    pub fn apply(&self, name: &str) -> Result<Scenario, ScenarioError> {
        let mut spec = Scenario::load(name)?.spec().clone();
        let p = &mut spec.params;
        if let Some(r) = self.desired_radius_m {
            p.perception.desired_radius_m = r;
        }
        if let Some(n) = self.horizon {
            p.mpc.horizon = n;
        }
        if let Some(a) = self.yaw_rate_step_max {
            p.uav.yaw_rate_step_max = a;
        }
        if let Some(s) = self.switching {
            p.mpc.switching = s;
        }
        if let Some(k) = self.speed_factor {
            spec.target.scale_speed(k);
        }
        Scenario::from_spec(spec)
    }
}

/// The verdict on one claim.
#[derive(Debug, Clone, PartialEq)]
pub struct Outcome {
    /// The claim.
    pub claim: Claim,
    /// Whether it holds (never when it is untested).
    pub holds: bool,
    /// Whether the runs did not exercise the claim (4.2 when neither
    /// method leaves the range: there is no excursion to compare).
    pub untested: bool,
    /// The figures behind the verdict, one line.
    pub detail: String,
    /// One summary per method, in [`Claim::methods`] order.
    pub summaries: Vec<Summary>,
}

/// Start of the sharp turn in `paper-5.4-sharp-turn`: the end of its first
/// segment, seconds.
fn turn_start(s: &Scenario) -> f64 {
    s.spec().target.segments.first().map(|x| x.duration_s).unwrap_or(0.0)
}

/// Run the claim's methods (in parallel threads) on its scenario with the
/// variant applied, and judge it.
///
/// # Errors
/// As [`Variant::apply`].
pub fn evaluate(claim: Claim, variant: &Variant, seed: u64) -> Result<Outcome, ScenarioError> {
    let scenario = variant.apply(claim.scenario())?;
    let methods = claim.methods();
    let summaries: Vec<Summary> = std::thread::scope(|scope| {
        let handles: Vec<_> = methods
            .iter()
            .map(|m| {
                let s = &scenario;
                scope.spawn(move || summarize(&run(s, *m, seed)))
            })
            .collect();
        handles.into_iter().filter_map(|h| h.join().ok()).collect()
    });
    let get = |i: usize| summaries.get(i);
    let untested =
        matches!((claim, get(0), get(1)), (Claim::S42, Some(p), Some(q)) if p.excursions == 0 && q.excursions == 0);
    let (holds, detail) = match (claim, get(0), get(1)) {
        (Claim::S41, Some(p), Some(l)) => (
            p.max_range_m <= p.range_limit_m && l.max_range_m > l.range_limit_m && p.rmse_s2_px < l.rmse_s2_px,
            format!(
                "max R {:.1} vs LSM {:.1} m; RMSE(s2) {:.1} vs {:.1} px",
                p.max_range_m, l.max_range_m, p.rmse_s2_px, l.rmse_s2_px
            ),
        ),
        (Claim::S42, Some(p), Some(q)) if untested => (
            false,
            format!(
                "untested: neither leaves the range; RMSE(s2) {:.1} vs {:.1} px",
                p.rmse_s2_px, q.rmse_s2_px
            ),
        ),
        (Claim::S42, Some(p), Some(q)) => (
            p.longest_excursion_s < q.longest_excursion_s,
            format!(
                "longest excursion {:.2} vs P1soft {:.2} s; RMSE(s2) {:.1} vs {:.1} px",
                p.longest_excursion_s, q.longest_excursion_s, p.rmse_s2_px, q.rmse_s2_px
            ),
        ),
        (Claim::S43, Some(p), Some(l)) => {
            let pbvs = get(2).map(|x| x.max_range_m).unwrap_or(f64::NAN);
            (
                p.max_range_m < l.max_range_m && p.max_range_m <= 105.0,
                format!(
                    "max R {:.1} vs LSM {:.1} (PBVS {:.1}) m",
                    p.max_range_m, l.max_range_m, pbvs
                ),
            )
        }
        (Claim::S54Circle, Some(p), _) => (
            p.max_range_m <= p.range_limit_m,
            format!("max R {:.1} m", p.max_range_m),
        ),
        (Claim::S54Sharp, Some(p), _) => {
            let t0 = turn_start(&scenario);
            let worst = p
                .excursion_list
                .iter()
                .filter(|e| e.start_s >= t0)
                .map(|e| e.duration_s)
                .fold(0.0, f64::max);
            (
                worst <= 6.0,
                format!(
                    "longest excursion after the turn {worst:.2} s (max R {:.1} m)",
                    p.max_range_m
                ),
            )
        }
        _ => (false, "a run failed".to_owned()),
    };
    Ok(Outcome {
        claim,
        holds,
        untested,
        detail,
        summaries,
    })
}
