//! Closed-loop simulation speed: one run of each paper experiment with each
//! method the paper compares there and `proposed+est`, in simulated seconds
//! per wall second.
//! `keepsight compare --all` is the sum of these runs (two or three methods
//! in parallel threads per scenario).
//!
//! Run with `cargo bench --features nlopt --bench compare`; criterion prints
//! the time per run, and the simulated duration is in the benchmark's name.

use criterion::{Criterion, criterion_group, criterion_main};
use keepsight::sim::{self, Scenario, batch::paper_methods};
use std::hint::black_box;

fn closed_loop(c: &mut Criterion) {
    let mut group = c.benchmark_group("closed_loop");
    group.sample_size(10);
    for name in ["paper-4.1", "paper-4.3", "paper-5.4-sharp-turn"] {
        let Ok(scenario) = Scenario::load(name) else {
            continue;
        };
        // The paper's methods there, and proposed+est beside them.
        let mut methods = paper_methods(name);
        methods.push(keepsight::controller::Method::ProposedEst);
        for method in methods {
            let id = format!("{name}/{method}/{:.0}s_simulated", scenario.duration_s());
            group.bench_function(id, |b| {
                b.iter(|| black_box(sim::run(&scenario, method, 1)).records.len())
            });
        }
    }
    group.finish();
}

criterion_group!(benches, closed_loop);
criterion_main!(benches);
