//! keepsight's integration tests: one binary, so the heavy dependencies are
//! linked once. Shared fixtures live in `util`.

mod conformance;
mod dashboard;
mod layering;
mod util;
