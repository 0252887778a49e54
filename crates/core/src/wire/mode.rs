//! The mode of a command: what produced it, or why none did. It travels
//! on the wire (`cmd.mode`, `status.mode`, the recorded samples), so it
//! lives in the contract and the controllers import it from here. It owns
//! no behaviour: which controller produces which mode is `controller`'s.

/// What produced a command, or why none did: every mode that goes on the
/// wire (`cmd.mode`, `status.mode`, the recorded samples), with one
/// spelling ([`Mode::as_str`] is the serde name). The controllers produce
/// the first ten; the per-vehicle loop (`control`) adds `paused` and
/// `stale`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize, schemars::JsonSchema)]
pub enum Mode {
    /// `J_1,soft` (Eq. 29): circling with the target inside the range.
    J1,
    /// `J_2,soft` (Eq. 38): just back inside, per-axis contraction.
    J2,
    /// `J_g,soft` (Eq. 36): bringing the target back into range.
    Jg,
    /// The LSM baseline.
    #[serde(rename = "lsm")]
    Lsm,
    /// `P_1,soft` (Eq. 30), no switching.
    #[serde(rename = "p1soft")]
    P1Soft,
    /// The PBVS baseline.
    #[serde(rename = "pbvs")]
    Pbvs,
    /// `proposed+est`'s escort law: a weaving standoff behind a target too
    /// fast to orbit (`escort`).
    #[serde(rename = "escort")]
    Escort,
    /// No detection: a safe clockwise orbit at the equilibrium rate.
    #[serde(rename = "lost")]
    Lost,
    /// The no-runaway guard flies back towards the target's estimate
    /// (`guard`), whatever the method.
    #[serde(rename = "return")]
    Return,
    /// The solver failed or ran out of time: the shifted warm start, clipped.
    #[serde(rename = "fallback")]
    Fallback,
    /// The operator paused the vehicle: the safe orbit, gimbal held.
    #[serde(rename = "paused")]
    Paused,
    /// The vehicle's link is lost: no command goes out (`status` only).
    #[serde(rename = "stale")]
    Stale,
}

impl Mode {
    /// Every mode, in the order the plots stack them.
    pub const ALL: [Mode; 12] = [
        Mode::J1,
        Mode::J2,
        Mode::Jg,
        Mode::Lsm,
        Mode::P1Soft,
        Mode::Pbvs,
        Mode::Escort,
        Mode::Lost,
        Mode::Return,
        Mode::Fallback,
        Mode::Paused,
        Mode::Stale,
    ];

    /// The name used on the wire, in files and on the dashboard (the serde
    /// name).
    pub fn as_str(self) -> &'static str {
        match self {
            Mode::J1 => "J1",
            Mode::J2 => "J2",
            Mode::Jg => "Jg",
            Mode::Lsm => "lsm",
            Mode::P1Soft => "p1soft",
            Mode::Pbvs => "pbvs",
            Mode::Escort => "escort",
            Mode::Lost => "lost",
            Mode::Return => "return",
            Mode::Fallback => "fallback",
            Mode::Paused => "paused",
            Mode::Stale => "stale",
        }
    }
}

impl std::fmt::Display for Mode {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

impl std::str::FromStr for Mode {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Mode::ALL
            .into_iter()
            .find(|m| m.as_str() == s)
            .ok_or_else(|| format!("unknown mode `{s}`"))
    }
}
