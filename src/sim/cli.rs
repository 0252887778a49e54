//! `keepsight sim` and `keepsight compare`: argument structs and the work
//! behind them (runs, CSV, `summary.json`, figures, the comparison table).
//!
//! This is the simulator's edge to the terminal and the file system; it
//! uses anyhow for errors, as the binary does, and no network.
