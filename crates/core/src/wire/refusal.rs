//! What a vehicle reports of the requests its autopilot refused
//! (`state.autopilot_refused`, `state.autopilot_refusal`,
//! `docs/PROTOCOL.md`): the record of the last refusal, its bounds and its
//! checks. A sender builds one with [`AutopilotRefusal::new`], which cannot
//! make an invalid one; a receiver checks it with
//! [`AutopilotRefusal::validate`] as part of the `state`'s validation. It
//! knows nothing of MAVLink links, the station or the dashboard.

use super::error::WireError;
use serde::{Deserialize, Serialize};

/// The longest `request` or `answer` text of an [`AutopilotRefusal`],
/// bytes (printable ASCII: one character, one byte).
pub const MAX_REFUSAL_TEXT: usize = 80;

/// One request the vehicle's autopilot refused, and what the vehicle did
/// instead. The numbers are MAVLink's: `command` a MAV_CMD, `result` the
/// MAV_RESULT of the autopilot's COMMAND_ACK.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct AutopilotRefusal {
    /// What was asked, in words: `SET_MESSAGE_INTERVAL 30 at 50 Hz`,
    /// `GUIDED_CHANGE_SPEED 16.0 m/s`, `DO_SET_MODE OFFBOARD`. 1 to 80
    /// printable ASCII characters (`MAX_REFUSAL_TEXT`).
    #[schemars(length(min = 1, max = 80), regex(pattern = r"^[ -~]+$"))]
    pub request: String,
    /// The MAVLink command number (MAV_CMD) of the request: 511
    /// SET_MESSAGE_INTERVAL, 176 DO_SET_MODE, 192 DO_REPOSITION, ...
    pub command: u16,
    /// The autopilot's answer (MAV_RESULT): 1 TEMPORARILY_REJECTED, 2
    /// DENIED, 3 UNSUPPORTED, 4 FAILED, 6 CANCELLED, ...; never 0
    /// (ACCEPTED) or 5 (IN_PROGRESS), which are no refusals.
    pub result: u8,
    /// What the vehicle did instead, in words: `asked again at 40 Hz,
    /// granted`, `TECS keeps its own targets; asked again in 1 s`. The same
    /// bounds as `request`.
    #[schemars(length(min = 1, max = 80), regex(pattern = r"^[ -~]+$"))]
    pub answer: String,
}

/// `text` as a refusal text: non-printable characters replaced by `?`,
/// cut to [`MAX_REFUSAL_TEXT`], `?` when empty.
fn bounded(text: &str) -> String {
    let mut out: String = text
        .chars()
        .map(|c| if (' '..='~').contains(&c) { c } else { '?' })
        .take(MAX_REFUSAL_TEXT)
        .collect();
    if out.is_empty() {
        out.push('?');
    }
    out
}

fn check_text(field: &'static str, text: &str) -> Result<(), WireError> {
    if text.is_empty() || text.len() > MAX_REFUSAL_TEXT {
        return Err(WireError::OutOfRange {
            field,
            value: text.len() as f64,
            reason: "must be 1 to 80 characters",
        });
    }
    if !text.bytes().all(|b| (b' '..=b'~').contains(&b)) {
        return Err(WireError::Malformed {
            message_kind: "state",
            reason: format!("`{field}` must be printable ASCII"),
        });
    }
    Ok(())
}

impl AutopilotRefusal {
    /// The record of `request` (MAV_CMD `command`) refused with MAV_RESULT
    /// `result`, answered with `answer`; both texts made valid (see
    /// [`MAX_REFUSAL_TEXT`]: non-printable characters become `?`, the rest
    /// is cut).
    pub fn new(request: &str, command: u16, result: u8, answer: &str) -> Self {
        Self {
            request: bounded(request),
            command,
            result,
            answer: bounded(answer),
        }
    }

    /// The same record with `answer` in place of its answer (made valid
    /// likewise): what became of a request asked again.
    #[must_use]
    pub fn answered(mut self, answer: &str) -> Self {
        self.answer = bounded(answer);
        self
    }

    /// Check the texts (1 to [`MAX_REFUSAL_TEXT`] printable ASCII
    /// characters) and that `result` is a refusal.
    ///
    /// # Errors
    /// The first problem, naming the field (`autopilot_refusal.request`,
    /// `autopilot_refusal.answer`, `autopilot_refusal.result`).
    pub fn validate(&self) -> Result<(), WireError> {
        check_text("autopilot_refusal.request", &self.request)?;
        check_text("autopilot_refusal.answer", &self.answer)?;
        if matches!(self.result, 0 | 5) {
            return Err(WireError::OutOfRange {
                field: "autopilot_refusal.result",
                value: f64::from(self.result),
                reason: "must be a refusal: not 0 (ACCEPTED) or 5 (IN_PROGRESS)",
            });
        }
        Ok(())
    }
}

/// Check a `state`'s refusal fields together: the record is valid, and
/// comes with a count of at least one.
///
/// # Errors
/// The first problem, naming the field.
pub(super) fn check(count: Option<u64>, last: Option<&AutopilotRefusal>) -> Result<(), WireError> {
    let Some(last) = last else { return Ok(()) };
    last.validate()?;
    if count.is_none_or(|n| n == 0) {
        return Err(WireError::Missing(
            "autopilot_refused",
            "at least 1 with autopilot_refusal",
        ));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_sender_cannot_build_an_invalid_record() {
        let long = "x".repeat(200);
        let r = AutopilotRefusal::new("SET\nMESSAGE_INTERVAL \u{1b}[31m", 511, 2, &long);
        assert_eq!(r.request, "SET?MESSAGE_INTERVAL ?[31m");
        assert_eq!(r.answer.len(), MAX_REFUSAL_TEXT);
        assert!(r.validate().is_ok());
        assert_eq!(AutopilotRefusal::new("", 1, 3, "é").request, "?");
        assert_eq!(AutopilotRefusal::new("", 1, 3, "é").answer, "?");
        let granted = r.answered("asked again at 40 Hz, granted");
        assert_eq!(granted.answer, "asked again at 40 Hz, granted");
    }

    /// A way to spoil a good record (given a text too long), and the field
    /// its refusal must name.
    type Spoil = (fn(&mut AutopilotRefusal, &str), &'static str);

    #[test]
    fn a_bad_record_is_refused_naming_its_field() {
        let ok = AutopilotRefusal::new("DO_SET_MODE OFFBOARD", 176, 1, "asked again in 0.5 s");
        let long = "a".repeat(MAX_REFUSAL_TEXT + 1);
        let cases: [Spoil; 4] = [
            (|r, long| r.request = long.to_owned(), "autopilot_refusal.request"),
            (|r, _| r.answer = "tab\there".into(), "autopilot_refusal.answer"),
            (|r, _| r.answer = String::new(), "autopilot_refusal.answer"),
            (|r, _| r.result = 0, "autopilot_refusal.result"),
        ];
        for (spoil, field) in cases {
            let mut r = ok.clone();
            spoil(&mut r, &long);
            let e = r.validate().unwrap_err().to_string();
            assert!(e.contains(field), "{e}");
        }
        assert!(check(Some(1), Some(&ok)).is_ok());
        assert!(check(None, None).is_ok() && check(Some(4), None).is_ok());
        for count in [None, Some(0)] {
            let e = check(count, Some(&ok)).unwrap_err().to_string();
            assert!(e.contains("autopilot_refused"), "{e}");
        }
    }
}
