//! keepsight's integration tests: one binary, so the heavy dependencies are
//! linked once. Shared fixtures live in `util/`; the heavy tests (browser,
//! Python peers) skip with a message naming what is missing (`util::skip`).

mod arduplane;
mod attacks;
mod attacks_http;
mod bench;
mod browser;
mod bus;
mod conformance;
mod controller;
mod dashboard;
mod estimator;
mod events;
mod faults;
mod feasible;
mod integrity;
mod jsbsim;
mod layering;
mod onboard;
mod onboard_rules;
mod px4;
mod reliability;
mod security;
mod sim;
mod station_record;
mod stations;
mod util;
mod vehicle;
