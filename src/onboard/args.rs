//! `keepsight onboard`'s arguments: the same in every build, so that the
//! command line parses alike with and without the `onboard` feature.

use std::path::PathBuf;

/// `keepsight onboard` arguments.
#[derive(Debug, Clone, clap::Args)]
pub struct OnboardArgs {
    /// The bridge's config (as `config/onboard.toml`).
    #[arg(long)]
    pub config: PathBuf,
    /// Stop after this many seconds (default: run until SIGINT/SIGTERM).
    #[arg(long)]
    pub duration: Option<f64>,
    /// Print the report as one JSON object at the end.
    #[arg(long)]
    pub json: bool,
}
