//! Many runs at once: the methods each paper experiment compares, and
//! every `(scenario, method)` pair of a comparison run on threads. Progress
//! is a plain callback; the command layer (`cli::sim`) draws it.

use crate::controller::Method;
use crate::sim::runner::{Run, run_with_progress};
use crate::sim::scenario::Scenario;

/// The methods the paper compares in the experiment a scenario reproduces:
/// 4.1 proposed vs LSM, 4.2 proposed vs `P_1,soft`, 4.3 proposed vs LSM vs
/// PBVS, 5.4 the proposed method alone; any other scenario runs all four.
pub fn paper_methods(scenario: &str) -> Vec<Method> {
    if scenario.starts_with("paper-4.1") {
        vec![Method::Proposed, Method::Lsm]
    } else if scenario.starts_with("paper-4.2") {
        vec![Method::Proposed, Method::P1soft]
    } else if scenario.starts_with("paper-4.3") {
        vec![Method::Proposed, Method::Lsm, Method::Pbvs]
    } else if scenario.starts_with("paper-5.4") {
        vec![Method::Proposed]
    } else {
        Method::ALL.to_vec()
    }
}

/// Run every `(scenario, method)` pair, the methods of a scenario in
/// parallel threads, scenarios one after another. `progress` receives
/// simulated seconds as they pass (from any thread).
pub fn run_many(jobs: &[(Scenario, Vec<Method>)], seed: u64, progress: &(dyn Fn(f64) + Sync)) -> Vec<(usize, Run)> {
    let mut out = Vec::new();
    for (i, (scenario, methods)) in jobs.iter().enumerate() {
        let runs: Vec<Run> = std::thread::scope(|scope| {
            let handles: Vec<_> = methods
                .iter()
                .map(|m| {
                    scope.spawn(move || {
                        let mut last = 0.0;
                        run_with_progress(scenario, *m, seed, &mut |t| {
                            progress(t - last);
                            last = t;
                        })
                    })
                })
                .collect();
            handles.into_iter().filter_map(|h| h.join().ok()).collect()
        });
        out.extend(runs.into_iter().map(|r| (i, r)));
    }
    out
}
