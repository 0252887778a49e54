//! The detector input: JSON lines over UDP, one object per camera frame,
//! from any detector (`docs/ONBOARD.md`):
//!
//! ```json
//! {"t": 1765600000.125, "boxes": [{"x": 610, "y": 330, "w": 40, "h": 28, "confidence": 0.91}]}
//! ```
//!
//! `t` is the capture time (seconds, on the clock the config names), each
//! box is `x, y` (top-left corner, pixels from the image's top-left), `w, h`
//! (pixels) and `confidence` (0..1); an optional `label` is ignored. An
//! empty `boxes` is a frame without detection. Several lines may share a
//! datagram.
//!
//! [`Tracker`] picks the tracked target: among the boxes at or above the
//! confidence threshold, the one nearest to the last pick (the most
//! confident one when there is none), and reports "no detection" when none
//! passes. [`capture_time`] puts a capture on the autopilot's clock unless
//! it is from the future or older than 5 s, and [`FrameRefusal`] says why a
//! frame (a detector line or a camera's report) was not published.
//! Untrusted bytes: everything is checked; nothing here panics.

use super::FrameRefusals;
use super::clock::AutopilotClock;
use serde::Deserialize;

/// The longest line accepted, bytes.
pub const MAX_LINE_BYTES: usize = 16_384;
/// The most boxes accepted in one frame.
pub const MAX_BOXES: usize = 256;
/// Consecutive frames without a pick after which the last pick is forgotten.
pub const FORGET_AFTER_MISSES: u32 = 16;

/// A detector line that cannot be used.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum DetectionError {
    /// Too long, not JSON, or JSON of the wrong shape (serde names the field).
    #[error("malformed detector line: {0}")]
    Malformed(String),
    /// A number is out of range or not finite.
    #[error("detector field `{field}` = {value} is out of range")]
    OutOfRange {
        /// The field.
        field: &'static str,
        /// Its value.
        value: f64,
    },
}

/// One bounding box, image pixels from the top-left corner.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BoundingBox {
    /// Left edge, px.
    pub x: f64,
    /// Top edge, px.
    pub y: f64,
    /// Width, px.
    pub w: f64,
    /// Height, px.
    pub h: f64,
    /// Confidence, 0..1.
    pub confidence: f64,
    /// Class label, ignored.
    #[serde(default)]
    label: Option<serde::de::IgnoredAny>,
}

impl BoundingBox {
    /// A box at `(x, y)` of size `(w, h)`, px, with `confidence`.
    pub fn new(x: f64, y: f64, w: f64, h: f64, confidence: f64) -> Self {
        Self {
            x,
            y,
            w,
            h,
            confidence,
            label: None,
        }
    }

    /// The centre, px from the image's top-left corner.
    pub fn centre(&self) -> (f64, f64) {
        (self.x + self.w / 2.0, self.y + self.h / 2.0)
    }
}

/// One detector frame.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Detection {
    /// Capture time, seconds on the detector's clock (absent with
    /// `clock = "arrival"`).
    #[serde(default)]
    pub t: Option<f64>,
    /// The boxes of the frame.
    pub boxes: Vec<BoundingBox>,
}

fn range(field: &'static str, x: f64, lo: f64, hi: f64) -> Result<(), DetectionError> {
    if x.is_finite() && (lo..=hi).contains(&x) {
        Ok(())
    } else {
        Err(DetectionError::OutOfRange { field, value: x })
    }
}

/// Parse and check one line.
///
/// # Errors
/// [`DetectionError`] naming the problem.
pub fn parse_line(line: &[u8]) -> Result<Detection, DetectionError> {
    if line.len() > MAX_LINE_BYTES {
        return Err(DetectionError::Malformed(format!(
            "{} bytes exceed {MAX_LINE_BYTES}",
            line.len()
        )));
    }
    let d: Detection = serde_json::from_slice(line).map_err(|e| DetectionError::Malformed(e.to_string()))?;
    if let Some(t) = d.t {
        range("t", t, -1e10, 1e10)?;
    }
    if d.boxes.len() > MAX_BOXES {
        return Err(DetectionError::Malformed(format!("more than {MAX_BOXES} boxes")));
    }
    for b in &d.boxes {
        range("x", b.x, -1e5, 1e5)?;
        range("y", b.y, -1e5, 1e5)?;
        range("w", b.w, 0.0, 1e5)?;
        range("h", b.h, 0.0, 1e5)?;
        range("confidence", b.confidence, 0.0, 1.0)?;
    }
    Ok(d)
}

/// Picks the tracked target frame after frame.
#[derive(Debug, Clone)]
pub struct Tracker {
    width: f64,
    height: f64,
    min_confidence: f64,
    last: Option<(f64, f64)>,
    misses: u32,
}

impl Tracker {
    /// A tracker for a `width` x `height` px image and a confidence threshold.
    pub fn new(width: u32, height: u32, min_confidence: f64) -> Self {
        Self {
            width: f64::from(width),
            height: f64::from(height),
            min_confidence,
            last: None,
            misses: 0,
        }
    }

    /// The tracked target's pixel `(u, v)`, px from the image centre (right,
    /// down), or `None` ("no detection"). Boxes whose centre lies outside
    /// the image are ignored.
    pub fn pick(&mut self, boxes: &[BoundingBox]) -> Option<(f64, f64)> {
        let (w, h) = (self.width, self.height);
        let candidates = boxes.iter().filter(|b| {
            let (cx, cy) = b.centre();
            b.confidence >= self.min_confidence && (0.0..=w).contains(&cx) && (0.0..=h).contains(&cy)
        });
        let best = match self.last {
            Some((lx, ly)) => candidates.min_by(|a, b| {
                let d = |b: &BoundingBox| {
                    let (cx, cy) = b.centre();
                    (cx - lx).powi(2) + (cy - ly).powi(2)
                };
                d(a).total_cmp(&d(b))
            }),
            None => candidates.max_by(|a, b| a.confidence.total_cmp(&b.confidence)),
        };
        match best {
            Some(b) => {
                let c = b.centre();
                self.last = Some(c);
                self.misses = 0;
                Some((c.0 - w / 2.0, c.1 - h / 2.0))
            }
            None => {
                self.misses += 1;
                if self.misses >= FORGET_AFTER_MISSES {
                    self.last = None;
                }
                None
            }
        }
    }
}

/// A tracking camera's normalised point (`x`, `y` in 0..1 from the image's
/// top-left, as CAMERA_TRACKING_IMAGE_STATUS gives it) in pixels from the
/// image centre, for a `width` x `height` image; `None` outside 0..1.
pub fn pixel_from_normalised(x: f64, y: f64, width: u32, height: u32) -> Option<(f64, f64)> {
    let inside = |a: f64| a.is_finite() && (0.0..=1.0).contains(&a);
    (inside(x) && inside(y)).then(|| ((x - 0.5) * f64::from(width), (y - 0.5) * f64::from(height)))
}

/// Why a frame was not published.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FrameRefusal {
    /// Not a valid detector line or frame.
    Malformed,
    /// Before the autopilot's clock was known.
    NoClock,
    /// Captured after it arrived.
    Future,
    /// Captured more than 5 s before it arrived.
    TooOld,
    /// Not newer than the frame published last.
    OutOfOrder,
}

impl FrameRefusal {
    /// Count it in the report's `refused_frames`.
    pub fn count(self, r: &mut FrameRefusals) {
        let n = match self {
            Self::Malformed => &mut r.malformed,
            Self::NoClock => &mut r.no_clock,
            Self::Future => &mut r.future,
            Self::TooOld => &mut r.too_old,
            Self::OutOfOrder => &mut r.out_of_order,
        };
        *n += 1;
    }
}

/// A capture at `capture_local` (bridge clock, s) on the autopilot's clock,
/// if the clock is known and the capture is neither from the future nor
/// older than 5 s (`now_local`).
pub fn capture_time(clock: &AutopilotClock, capture_local: f64, now_local: f64) -> Result<f64, FrameRefusal> {
    if capture_local > now_local + 0.05 {
        return Err(FrameRefusal::Future);
    }
    if capture_local < now_local - 5.0 {
        return Err(FrameRefusal::TooOld);
    }
    clock.to_autopilot(capture_local).ok_or(FrameRefusal::NoClock)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lines_are_parsed_strictly() {
        let d = parse_line(
            br#"{"t": 12.5, "boxes": [{"x": 600, "y": 340, "w": 80, "h": 40, "confidence": 0.9, "label": "car"}]}"#,
        )
        .unwrap();
        assert_eq!(d.t, Some(12.5));
        assert_eq!(d.boxes[0].centre(), (640.0, 360.0));
        for (bad, needle) in [
            (
                &br#"{"t": 1, "boxes": [{"x": 1, "y": 1, "w": 1, "h": 1, "confidence": 1.5}]}"#[..],
                "confidence",
            ),
            (
                br#"{"t": 1, "boxes": [{"x": 1, "y": 1, "w": -1, "h": 1, "confidence": 1}]}"#,
                "`w`",
            ),
            (br#"{"t": 1, "boxes": [], "extra": 1}"#, "extra"),
            (br#"{"t": 1}"#, "boxes"),
            (b"not json", "malformed"),
        ] {
            let e = parse_line(bad).unwrap_err().to_string();
            assert!(e.contains(needle), "{e}");
        }
        assert!(parse_line(&vec![b' '; MAX_LINE_BYTES + 1]).is_err());
    }

    #[test]
    fn the_tracker_keeps_the_box_nearest_to_the_last_one() {
        let mut t = Tracker::new(1280, 720, 0.5);
        let target = BoundingBox::new(700.0, 400.0, 20.0, 20.0, 0.7);
        let brighter = BoundingBox::new(100.0, 100.0, 20.0, 20.0, 0.95);
        let faint = BoundingBox::new(705.0, 402.0, 20.0, 20.0, 0.3);
        // First frame: the most confident.
        assert_eq!(t.pick(&[target, brighter]), Some((110.0 - 640.0, 110.0 - 360.0)));
        // Start tracking the target alone, then keep it though a more
        // confident box is in view; the faint one never counts.
        let mut t = Tracker::new(1280, 720, 0.5);
        assert_eq!(t.pick(&[target]), Some((70.0, 50.0)));
        let moved = BoundingBox::new(710.0, 395.0, 20.0, 20.0, 0.6);
        assert_eq!(t.pick(&[brighter, moved, faint]), Some((80.0, 45.0)));
        // Below the threshold: no detection.
        assert_eq!(t.pick(&[faint]), None);
        assert_eq!(t.pick(&[]), None);
        // A centre outside the image is ignored.
        assert_eq!(t.pick(&[BoundingBox::new(1290.0, 10.0, 10.0, 10.0, 0.9)]), None);
    }

    #[test]
    fn normalised_tracking_points_become_centred_pixels() {
        assert_eq!(pixel_from_normalised(0.5, 0.5, 1280, 720), Some((0.0, 0.0)));
        assert_eq!(pixel_from_normalised(0.75, 0.0, 1280, 720), Some((320.0, -360.0)));
        assert_eq!(pixel_from_normalised(1.2, 0.5, 1280, 720), None);
        assert_eq!(pixel_from_normalised(f64::NAN, 0.5, 1280, 720), None);
    }

    proptest::proptest! {
        #[test]
        fn arbitrary_bytes_never_panic_and_picks_stay_in_the_image(
            bytes in proptest::collection::vec(proptest::prelude::any::<u8>(), 0..400),
            x in -2e3f64..3e3, y in -2e3f64..3e3, c in 0.0f64..1.0,
        ) {
            let _ = parse_line(&bytes);
            let mut t = Tracker::new(1280, 720, 0.5);
            if let Some((u, v)) = t.pick(&[BoundingBox::new(x, y, 10.0, 10.0, c)]) {
                proptest::prop_assert!(u.abs() <= 640.0 && v.abs() <= 360.0);
            }
        }
    }
}
