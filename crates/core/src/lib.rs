//! keepsight's pure core: everything that decides, and nothing that talks.
//!
//! [`geometry`], [`limits`] and [`config`] at the bottom; the wire contract
//! ([`wire`]) on them; the prediction model ([`model`]) and the controllers
//! ([`controller`]); the fleet view ([`telemetry`]), the recording
//! ([`record`]) and the message schemas ([`schemas`]); the station's
//! per-vehicle loop ([`control`]); the simulator ([`sim`]); the vehicle
//! side's loop ([`vehicle`]). The floors and the rule that imports run only
//! down are in `docs/ARCHITECTURE.md`, checked by `tests/it/layering.rs`.
//!
//! This crate has no network, no async runtime and no terminal: the edges
//! (Zenoh, the dashboard, the MAVLink bridge, the command line) are the
//! `keepsight` crate, which depends on this one.

pub mod config;
pub mod control;
pub mod controller;
pub mod geometry;
pub mod limits;
pub mod model;
pub mod record;
pub mod schemas;
pub mod sim;
pub mod team;
pub mod telemetry;
pub mod vehicle;
pub mod wire;
