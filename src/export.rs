//! `keepsight export --mcap OUT.mcap RECORDING`: a recording
//! (`docs/RECORDING.md`) as an MCAP file for Foxglove, Lichtblick,
//! PlotJuggler or Rerun, written with the `mcap` crate (Foxglove's own
//! reference implementation of the format).
//!
//! - One channel per vehicle and entry kind (`/uav1/pixels`, `/uav1/state`,
//!   `/uav1/cmd`, `/uav1/sample`, `/uav1/link`, ...): message encoding
//!   `json`, each with a schema of encoding `jsonschema` generated from the
//!   kind's payload type (`record::EntryKind::payload_schema`), the same
//!   schemas as `docs/schemas/`.
//! - Every message's log time and publish time is the entry's `t_rx` (the
//!   station's receive time, or publish time for commands); its sequence
//!   number is the entry's `seq` (modulo 2^32).
//! - Positions for the 3D panel: each `state` with a position also goes out
//!   as a `foxglove.FrameTransform` on `/uav1/tf` (frame `enu` to `uav1`,
//!   at the altitude, with the attitude `Rz(yaw) Ry(-pitch) Rx(roll)` of
//!   docs/MODEL.md), and the simulator's target, when the state carries it,
//!   on `/uav1/target_tf` (`enu` to `uav1/target`). No geodetic origin is
//!   recorded, so there is no `foxglove.LocationFix` for the map panel.
//!
//! `keepsight replay` keeps reading the native recording; this is a one-way
//! export.

use crate::record::{self, Entry, EntryKind, Event};
use crate::wire;
use nalgebra::{UnitQuaternion, Vector3};
use schemars::JsonSchema;
use serde::Serialize;
use std::collections::BTreeMap;
use std::io::BufWriter;
use std::path::{Path, PathBuf};

/// `keepsight export` arguments.
#[derive(Debug, Clone, clap::Args)]
pub struct ExportArgs {
    /// Write an MCAP file here.
    #[arg(long, value_name = "OUT.mcap")]
    pub mcap: PathBuf,
    /// A recording file or folder (every `*.jsonl` in it, in name order).
    pub recording: PathBuf,
}

/// What an export wrote.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct ExportReport {
    /// Recording entries read.
    pub entries: u64,
    /// Messages written (entries plus the derived transforms).
    pub messages: u64,
    /// Channels, by topic, with their message counts.
    pub channels: BTreeMap<String, u64>,
}

/// Errors of the export.
#[derive(Debug, thiserror::Error)]
pub enum ExportError {
    /// The recording could not be read.
    #[error(transparent)]
    Record(#[from] record::RecordError),
    /// The output could not be created or written.
    #[error("{path}: {source}")]
    Io {
        /// The output file.
        path: PathBuf,
        /// The cause.
        #[source]
        source: std::io::Error,
    },
    /// The MCAP writer failed.
    #[error("{path}: MCAP: {source}")]
    Mcap {
        /// The output file.
        path: PathBuf,
        /// The cause.
        #[source]
        source: mcap::McapError,
    },
    /// The recording holds nothing to export.
    #[error("{0}: the recording holds no entries")]
    Empty(PathBuf),
    /// An entry's time cannot be an MCAP timestamp.
    #[error("recording entry {seq}: t_rx {t_rx} is not a time after 1970")]
    Time {
        /// The entry.
        seq: u64,
        /// Its time.
        t_rx: f64,
    },
}

/// `foxglove.Time`: seconds and nanoseconds since the Unix epoch.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, JsonSchema)]
#[schemars(title = "time")]
pub struct FoxgloveTime {
    /// Whole seconds.
    pub sec: u32,
    /// Nanoseconds, below 10^9.
    pub nsec: u32,
}

/// `foxglove.Vector3`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, JsonSchema)]
#[schemars(title = "foxglove.Vector3")]
pub struct FoxgloveVector3 {
    /// x.
    pub x: f64,
    /// y.
    pub y: f64,
    /// z.
    pub z: f64,
}

/// `foxglove.Quaternion`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, JsonSchema)]
#[schemars(title = "foxglove.Quaternion")]
pub struct FoxgloveQuaternion {
    /// x.
    pub x: f64,
    /// y.
    pub y: f64,
    /// z.
    pub z: f64,
    /// w.
    pub w: f64,
}

/// Foxglove's well-known `foxglove.FrameTransform`: the pose of
/// `child_frame_id` in `parent_frame_id`.
#[derive(Debug, Clone, PartialEq, Serialize, JsonSchema)]
#[schemars(title = "foxglove.FrameTransform")]
pub struct FrameTransform {
    /// When.
    pub timestamp: FoxgloveTime,
    /// The parent frame (`enu`).
    pub parent_frame_id: String,
    /// The child frame (the vehicle id, or `ID/target`).
    pub child_frame_id: String,
    /// The child's origin in the parent frame, metres.
    pub translation: FoxgloveVector3,
    /// The child's orientation in the parent frame.
    pub rotation: FoxgloveQuaternion,
}

/// The parent frame of every transform: the world frame W (ENU) of
/// docs/MODEL.md.
pub const WORLD_FRAME: &str = "enu";

/// The topic suffix of an entry kind (`/ID/<suffix>`): its name, `cmd`
/// for commands (the wire's topic), `other` for kinds this version does
/// not know.
fn suffix(kind: EntryKind) -> &'static str {
    match kind {
        EntryKind::Command => "cmd",
        k => k.as_str(),
    }
}

/// Unix seconds as MCAP nanoseconds.
fn nanos(e: &Entry) -> Result<u64, ExportError> {
    let ns = (e.t_rx * 1e9).round();
    if ns.is_finite() && ns >= 0.0 && ns < u64::MAX as f64 {
        Ok(ns as u64)
    } else {
        Err(ExportError::Time {
            seq: e.seq,
            t_rx: e.t_rx,
        })
    }
}

fn time_of(ns: u64) -> FoxgloveTime {
    FoxgloveTime {
        sec: u32::try_from(ns / 1_000_000_000).unwrap_or(u32::MAX),
        nsec: (ns % 1_000_000_000) as u32,
    }
}

/// The transforms a `state` payload gives: the vehicle's pose, and the
/// simulator's target when present. A state without a position gives none.
pub fn transforms(id: &str, state: &wire::State, ns: u64) -> Vec<(&'static str, FrameTransform)> {
    let mut out = Vec::new();
    let timestamp = time_of(ns);
    if let (Some(x), Some(y)) = (state.x, state.y) {
        // R_world_body = Rz(yaw) Ry(-pitch) Rx(roll) (docs/MODEL.md).
        let q = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), state.yaw)
            * UnitQuaternion::from_axis_angle(&Vector3::y_axis(), -state.pitch)
            * UnitQuaternion::from_axis_angle(&Vector3::x_axis(), state.roll);
        out.push((
            "tf",
            FrameTransform {
                timestamp,
                parent_frame_id: WORLD_FRAME.to_owned(),
                child_frame_id: id.to_owned(),
                translation: FoxgloveVector3 {
                    x,
                    y,
                    z: state.altitude,
                },
                rotation: FoxgloveQuaternion {
                    x: q.i,
                    y: q.j,
                    z: q.k,
                    w: q.w,
                },
            },
        ));
    }
    if let (Some(x), Some(y)) = (state.target_x, state.target_y) {
        out.push((
            "target_tf",
            FrameTransform {
                timestamp,
                parent_frame_id: WORLD_FRAME.to_owned(),
                child_frame_id: format!("{id}/target"),
                translation: FoxgloveVector3 { x, y, z: 0.0 },
                rotation: FoxgloveQuaternion {
                    x: 0.0,
                    y: 0.0,
                    z: 0.0,
                    w: 1.0,
                },
            },
        ));
    }
    out
}

/// The writer and the channels opened so far.
struct Out {
    path: PathBuf,
    writer: mcap::Writer<BufWriter<std::fs::File>>,
    schemas: BTreeMap<&'static str, u16>,
    channels: BTreeMap<String, u16>,
    counts: BTreeMap<String, u64>,
}

impl Out {
    fn mcap(&self) -> impl FnOnce(mcap::McapError) -> ExportError + '_ {
        move |source| ExportError::Mcap {
            path: self.path.clone(),
            source,
        }
    }

    fn channel(
        &mut self,
        topic: String,
        name: &'static str,
        schema: impl FnOnce() -> schemars::Schema,
    ) -> Result<u16, ExportError> {
        if let Some(&id) = self.channels.get(&topic) {
            return Ok(id);
        }
        let schema_id = match self.schemas.get(name) {
            Some(&id) => id,
            None => {
                let data = serde_json::to_vec(&schema()).map_err(|e| ExportError::Io {
                    path: self.path.clone(),
                    source: e.into(),
                })?;
                let id = self.writer.add_schema(name, "jsonschema", &data).map_err(self.mcap())?;
                self.schemas.insert(name, id);
                id
            }
        };
        let id = self
            .writer
            .add_channel(schema_id, &topic, "json", &BTreeMap::new())
            .map_err(self.mcap())?;
        self.channels.insert(topic, id);
        Ok(id)
    }

    fn write(
        &mut self,
        topic: String,
        name: &'static str,
        schema: impl FnOnce() -> schemars::Schema,
        seq: u64,
        ns: u64,
        data: &[u8],
    ) -> Result<(), ExportError> {
        let channel_id = self.channel(topic.clone(), name, schema)?;
        let header = mcap::records::MessageHeader {
            channel_id,
            sequence: seq as u32,
            log_time: ns,
            publish_time: ns,
        };
        self.writer.write_to_known_channel(&header, data).map_err(self.mcap())?;
        *self.counts.entry(topic).or_insert(0) += 1;
        Ok(())
    }
}

/// Export the recording at `recording` (a file or a folder) to the MCAP
/// file `out`.
///
/// # Errors
/// An unreadable or empty recording, an entry time before 1970, or a
/// failure to write `out`.
pub fn export_mcap(recording: &Path, out: &Path) -> Result<ExportReport, ExportError> {
    let entries = record::read_all(recording)?;
    if entries.is_empty() {
        return Err(ExportError::Empty(recording.to_owned()));
    }
    let io = |source| ExportError::Io {
        path: out.to_owned(),
        source,
    };
    let file = std::fs::File::create(out).map_err(io)?;
    let options = mcap::WriteOptions::new()
        .compression(None)
        .profile("")
        .library(concat!("keepsight ", env!("CARGO_PKG_VERSION")));
    let writer = options
        .create(BufWriter::new(file))
        .map_err(|source| ExportError::Mcap {
            path: out.to_owned(),
            source,
        })?;
    let mut o = Out {
        path: out.to_owned(),
        writer,
        schemas: BTreeMap::new(),
        channels: BTreeMap::new(),
        counts: BTreeMap::new(),
    };
    let mut messages = 0u64;
    for e in &entries {
        let ns = nanos(e)?;
        let kind = e.kind();
        let data = serde_json::to_vec(&e.event.payload()).map_err(|err| io(err.into()))?;
        o.write(
            format!("/{}/{}", e.id, suffix(kind)),
            kind.schema_name(),
            || kind.payload_schema(),
            e.seq,
            ns,
            &data,
        )?;
        messages += 1;
        if let Event::State(state) = &e.event {
            for (suffix, tf) in transforms(&e.id, state, ns) {
                let data = serde_json::to_vec(&tf).map_err(|err| io(err.into()))?;
                o.write(
                    format!("/{}/{suffix}", e.id),
                    "foxglove.FrameTransform",
                    || schemars::schema_for!(FrameTransform),
                    e.seq,
                    ns,
                    &data,
                )?;
                messages += 1;
            }
        }
    }
    o.writer.finish().map_err(|source| ExportError::Mcap {
        path: out.to_owned(),
        source,
    })?;
    Ok(ExportReport {
        entries: entries.len() as u64,
        messages,
        channels: o.counts,
    })
}

/// `keepsight export`: write the MCAP file and print what it holds.
///
/// # Errors
/// As [`export_mcap`].
pub fn run(args: &ExportArgs) -> anyhow::Result<crate::shell::Report> {
    let report = export_mcap(&args.recording, &args.mcap)?;
    Ok(crate::shell::Report::json(&report)?.and_note(format_args!(
        "{}: {} messages on {} channels from {} recording entries",
        args.mcap.display(),
        report.messages,
        report.channels.len(),
        report.entries
    )))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_level_vehicle_heading_north_is_a_quarter_turn_about_up() {
        let state: wire::State = serde_json::from_value(serde_json::json!({
            "schema": 1, "t": 1.0, "roll": 0.0, "pitch": 0.0, "yaw": std::f64::consts::FRAC_PI_2,
            "pan": 0.0, "tilt": 0.0, "airspeed": 20.0, "altitude": 100.0, "x": 3.0, "y": 4.0,
        }))
        .unwrap();
        let tf = transforms("uav1", &state, 1_500_000_000);
        assert_eq!(tf.len(), 1);
        let (topic, t) = &tf[0];
        assert_eq!(*topic, "tf");
        assert_eq!((t.translation.x, t.translation.y, t.translation.z), (3.0, 4.0, 100.0));
        let h = std::f64::consts::FRAC_PI_4;
        assert!((t.rotation.z - h.sin()).abs() < 1e-12 && (t.rotation.w - h.cos()).abs() < 1e-12);
        assert_eq!(
            t.timestamp,
            FoxgloveTime {
                sec: 1,
                nsec: 500_000_000
            }
        );
    }
}
