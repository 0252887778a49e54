//! The switching counter `n1` and the cost it selects (Eqs. 40-43), as one
//! small explicit state machine.
//!
//! `n1` counts the consecutive steps with the target inside the perception
//! range (`g1 <= 0`), saturating at `n_max` (Eqs. 41-42), and drops to 0 when
//! the target is outside (`g1 > 0`). It starts at `n_max` when the first frame
//! sees the target inside, else at 0 (Eq. 43).
//!
//! Which cost each count selects depends on the reading of Eq. 40
//! ([`SwitchReading`]): the default follows `docs/MODEL.md` (outside runs
//! `J_g`, just back inside runs `J_2`, settled runs `J_1`); the literal one
//! runs Eq. 40 as printed.

use crate::config::SwitchReading;
use crate::wire::Mode;

/// The counter `n1` and its threshold.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Switch {
    n1: Option<u32>,
    n_max: u32,
    reading: SwitchReading,
}

impl Switch {
    /// A counter that initialises itself from the first `g1` it sees (Eq. 43).
    pub fn new(n_max: u32, reading: SwitchReading) -> Self {
        Self {
            n1: None,
            n_max,
            reading,
        }
    }

    /// Start from a given count (clamped to `n_max`).
    pub fn with_count(n1: u32, n_max: u32, reading: SwitchReading) -> Self {
        Self {
            n1: Some(n1.min(n_max)),
            n_max,
            reading,
        }
    }

    /// The current count, if initialised.
    pub fn count(&self) -> Option<u32> {
        self.n1
    }

    /// Forget the count; the next `g1` initialises it again (Eq. 43).
    pub fn reset(&mut self) {
        self.n1 = None;
    }

    /// Change the threshold and reading, keeping the count (clamped).
    pub fn reconfigure(&mut self, n_max: u32, reading: SwitchReading) {
        self.n_max = n_max;
        self.reading = reading;
        self.n1 = self.n1.map(|n| n.min(n_max));
    }

    /// Update `n1` from this step's `g1` (Eq. 41; Eq. 43 on the first call)
    /// and return the count and the cost it selects (Eq. 40).
    pub fn update(&mut self, g1: f64) -> (u32, Mode) {
        let inside = g1 <= 0.0;
        let n1 = match self.n1 {
            None if g1 < 0.0 => self.n_max,
            None => 0,
            Some(n) if inside => (n + 1).min(self.n_max),
            Some(_) => 0,
        };
        self.n1 = Some(n1);
        (n1, self.mode_for(n1))
    }

    /// The cost selected by a count (Eq. 40, in the configured reading).
    pub fn mode_for(&self, n1: u32) -> Mode {
        let (outside, settled) = match self.reading {
            SwitchReading::Default => (Mode::Jg, Mode::J1),
            SwitchReading::Literal => (Mode::J1, Mode::Jg),
        };
        if n1 == 0 {
            outside
        } else if n1 < self.n_max {
            Mode::J2
        } else {
            settled
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn table_of_the_default_reading() {
        let s = Switch::new(3, SwitchReading::Default);
        assert_eq!(s.mode_for(0), Mode::Jg);
        assert_eq!(s.mode_for(1), Mode::J2);
        assert_eq!(s.mode_for(2), Mode::J2);
        assert_eq!(s.mode_for(3), Mode::J1);
        let l = Switch::new(3, SwitchReading::Literal);
        assert_eq!(l.mode_for(0), Mode::J1);
        assert_eq!(l.mode_for(1), Mode::J2);
        assert_eq!(l.mode_for(3), Mode::Jg);
    }

    #[test]
    fn initialises_from_the_first_g1() {
        let mut s = Switch::new(4, SwitchReading::Default);
        assert_eq!(s.update(-0.1), (4, Mode::J1));
        let mut s = Switch::new(4, SwitchReading::Default);
        assert_eq!(s.update(0.1), (0, Mode::Jg));
        assert_eq!(s.update(-0.1), (1, Mode::J2));
    }
}
