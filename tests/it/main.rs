//! keepsight's integration tests: one binary, so the heavy dependencies are
//! linked once. Shared fixtures live in `util`.

mod bench;
mod bus;
mod conformance;
mod controller;
mod dashboard;
mod layering;
mod reliability;
mod sim;
mod station_record;
mod util;
