//! `keepsight onboard` in a build without the `onboard` feature (the
//! station's: the MAVLink crate and its generated dialect sat on a cold
//! build's critical path, `docs/ONBOARD.md`). The subcommand parses as in
//! a full build and says how to get the bridge.

use crate::shell::Report;
use crate::shutdown::Shutdown;

#[path = "args.rs"]
mod args;
pub use args::OnboardArgs;

/// Why there is no bridge in this build, and how to build one.
pub const ABSENT: &str = "this keepsight was built without the onboard MAVLink bridge \
     (the station's build leaves it out): build it with `cargo build --release --features onboard`";

/// `keepsight onboard` without the bridge: an error that says how to get it.
///
/// # Errors
/// Always: [`ABSENT`].
pub async fn command(args: OnboardArgs, _shutdown: Shutdown) -> anyhow::Result<Report> {
    anyhow::bail!("keepsight onboard --config {}: {ABSENT}", args.config.display())
}
