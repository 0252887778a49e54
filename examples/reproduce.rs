//! Prints the tables of `docs/REPRODUCTION.md` as Markdown: the claims at
//! the default parameters, every method's metrics per experiment, the two
//! readings of the switching rule (Eq. 40), the sensitivity of each claim to
//! R_d, N_p, a_max and the target's speed, the claims over seeds, and
//! `proposed+est` against the paper's method.
//!
//! `cargo run --features nlopt --example reproduce [-- PART...]`, where PART
//! is `claims`, `metrics`, `readings`, `sensitivity`, `seeds` or `est`
//! (default: all).

use keepsight::config::SwitchReading;
use keepsight::sim::claims::{Claim, Outcome, Variant, evaluate};

fn mark(o: &Outcome) -> &'static str {
    if o.untested {
        "n/a"
    } else if o.holds {
        "holds"
    } else {
        "FAILS"
    }
}

fn claims() {
    println!("## Claims at the defaults (seed 1)\n");
    println!("| claim | verdict | figures |\n|---|---|---|");
    for c in Claim::ALL {
        match evaluate(c, &Variant::default(), 1) {
            Ok(o) => println!("| {} | {} | {} |", c.label(), mark(&o), o.detail),
            Err(e) => println!("| {} | error | {e} |", c.label()),
        }
    }
    println!();
}

fn metrics() {
    println!("## Metrics per experiment (seed 1)\n");
    println!(
        "| scenario | method | max R [m] | RMSE s2 truth [px] | RMSE s2 meas. [px] | frac outside | excursions | longest [s] | mean [s] | in image | solve p50/p99/max [us] |"
    );
    println!("|---|---|---|---|---|---|---|---|---|---|---|");
    for c in Claim::ALL {
        let Ok(o) = evaluate(c, &Variant::default(), 1) else {
            continue;
        };
        for s in &o.summaries {
            println!(
                "| {} | {} | {:.1} | {:.1} | {:.1} | {:.3} | {} | {:.2} | {:.2} | {:.3} | {:.0}/{:.0}/{:.0} |",
                s.scenario,
                s.method,
                s.max_range_m,
                s.rmse_s2_px,
                s.rmse_s2_measured_px,
                s.frac_outside,
                s.excursions,
                s.longest_excursion_s,
                s.mean_excursion_s,
                s.frac_target_in_image,
                s.solve_us_p50,
                s.solve_us_p99,
                s.solve_us_max
            );
        }
    }
    println!();
}

fn readings() {
    println!("## The two readings of Eq. 40 (proposed method, seed 1)\n");
    println!(
        "| scenario | reading | max R [m] | excursions | longest [s] | mean [s] | frac outside | RMSE s2 [px] | J1/J2/Jg share |"
    );
    println!("|---|---|---|---|---|---|---|---|---|");
    for c in [Claim::S42, Claim::S43] {
        for (name, r) in [("default", SwitchReading::Default), ("literal", SwitchReading::Literal)] {
            let v = Variant {
                switching: Some(r),
                ..Variant::default()
            };
            let Ok(o) = evaluate(c, &v, 1) else {
                continue;
            };
            let Some(s) = o.summaries.first() else {
                continue;
            };
            let share = |k: &str| s.mode_fractions.get(k).copied().unwrap_or(0.0);
            println!(
                "| {} | {name} | {:.1} | {} | {:.2} | {:.2} | {:.3} | {:.1} | {:.2}/{:.2}/{:.2} |",
                s.scenario,
                s.max_range_m,
                s.excursions,
                s.longest_excursion_s,
                s.mean_excursion_s,
                s.frac_outside,
                s.rmse_s2_px,
                share("J1"),
                share("J2"),
                share("Jg")
            );
        }
    }
    println!();
}

fn sensitivity() {
    println!("## Sensitivity (one parameter at a time, seed 1)\n");
    let mut variants: Vec<(String, Variant)> = vec![("defaults".to_owned(), Variant::default())];
    for r in [55.0, 60.0, 80.0, 90.0] {
        variants.push((
            format!("R_d = {r} m"),
            Variant {
                desired_radius_m: Some(r),
                ..Variant::default()
            },
        ));
    }
    for n in [10, 15, 30] {
        variants.push((
            format!("N_p = {n}"),
            Variant {
                horizon: Some(n),
                ..Variant::default()
            },
        ));
    }
    for a in [0.025, 0.1] {
        variants.push((
            format!("a_max = {a} rad/s/step"),
            Variant {
                yaw_rate_step_max: Some(a),
                ..Variant::default()
            },
        ));
    }
    for k in [0.8, 1.2] {
        variants.push((
            format!("target speed x{k}"),
            Variant {
                speed_factor: Some(k),
                ..Variant::default()
            },
        ));
    }
    print!("| variant |");
    for c in Claim::ALL {
        print!(" {} |", c.label());
    }
    println!();
    print!("|---|");
    for _ in Claim::ALL {
        print!("---|");
    }
    println!();
    for (name, v) in &variants {
        print!("| {name} |");
        for c in Claim::ALL {
            match evaluate(c, v, 1) {
                Ok(o) => print!(" {}: {} |", mark(&o), o.detail),
                Err(e) => print!(" invalid: {e} |"),
            }
        }
        println!();
    }
    println!();
}

fn seeds() {
    println!("## Claims over seeds 1-5 (defaults)\n");
    println!("| claim | holds for seeds |\n|---|---|");
    for c in Claim::ALL {
        let ok: Vec<String> = (1..=5)
            .filter(|s| evaluate(c, &Variant::default(), *s).is_ok_and(|o| o.holds))
            .map(|s| s.to_string())
            .collect();
        println!("| {} | {} of 5 ({}) |", c.label(), ok.len(), ok.join(", "));
    }
    println!();
}

/// `proposed+est` beside `proposed`: per scenario and seed, the range, the
/// excursions, RMSE(s2) and its change, and the estimator's velocity error.
fn est() {
    use keepsight::controller::Method;
    use keepsight::sim::{Scenario, metrics::summarize, run};
    println!("## proposed+est against the paper's method (seeds 1-3)\n");
    println!(
        "| scenario | seed | method | max R [m] | excursions | longest [s] | RMSE s2 [px] | RMSE change | velocity error RMS, t > 10 s [m/s] |"
    );
    println!("|---|---|---|---|---|---|---|---|---|");
    let names = [
        "paper-4.1",
        "paper-4.2",
        "paper-4.3",
        "fast-11",
        "fast-mixed",
        "paper-5.4-circle",
        "paper-5.4-sharp-turn",
        "static",
    ];
    for name in names {
        let Ok(sc) = Scenario::load(name) else {
            continue;
        };
        for seed in 1..=3 {
            let base = summarize(&run(&sc, Method::Proposed, seed));
            let est = summarize(&run(&sc, Method::ProposedEst, seed));
            for s in [&base, &est] {
                let change = if s.method == base.method {
                    "-".to_owned()
                } else {
                    format!("{:+.1} %", 100.0 * (s.rmse_s2_px / base.rmse_s2_px - 1.0))
                };
                let vel = s
                    .velocity_rms_error_settled_mps
                    .map_or_else(|| "-".to_owned(), |v| format!("{v:.2}"));
                println!(
                    "| {name} | {seed} | {} | {:.1} | {} | {:.2} | {:.1} | {change} | {vel} |",
                    s.method, s.max_range_m, s.excursions, s.longest_excursion_s, s.rmse_s2_px
                );
            }
        }
    }
    println!();
}

fn main() {
    let parts: Vec<String> = std::env::args().skip(1).collect();
    let want = |p: &str| parts.is_empty() || parts.iter().any(|x| x == p);
    if want("claims") {
        claims();
    }
    if want("metrics") {
        metrics();
    }
    if want("readings") {
        readings();
    }
    if want("sensitivity") {
        sensitivity();
    }
    if want("seeds") {
        seeds();
    }
    if want("est") {
        est();
    }
}
