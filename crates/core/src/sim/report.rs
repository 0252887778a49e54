//! What one run leaves on disk and on the terminal: `timeseries.csv` (one
//! row per frame, through the `csv` crate), `summary.json`, the figures,
//! and the side-by-side table of summaries. Files only; no terminal
//! handling (the command layer, `cli::sim`, prints).

use crate::sim::metrics::Summary;
use crate::sim::plot;
use crate::sim::runner::Run;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// A run's files could not be written.
#[derive(Debug, thiserror::Error)]
pub enum ReportError {
    /// A directory or file could not be created or written.
    #[error("writing {path}: {source}")]
    Io {
        /// The path that failed.
        path: PathBuf,
        /// What the OS said.
        source: std::io::Error,
    },
    /// The summary could not be encoded.
    #[error("encoding the summary: {0}")]
    Json(#[from] serde_json::Error),
    /// A figure could not be drawn.
    #[error(transparent)]
    Plot(#[from] plot::PlotError),
}

fn io_at(path: &Path) -> impl FnOnce(std::io::Error) -> ReportError + '_ {
    move |source| ReportError::Io {
        path: path.to_owned(),
        source,
    }
}

/// Write `timeseries.csv`, `summary.json` and (if `figures`) the figures of
/// one run into `dir`.
///
/// # Errors
/// The file that could not be written.
pub fn write_run(dir: &Path, run: &Run, summary: &Summary, figures: bool) -> Result<(), ReportError> {
    std::fs::create_dir_all(dir).map_err(io_at(dir))?;
    let csv = dir.join("timeseries.csv");
    std::fs::write(&csv, timeseries_csv(run)).map_err(io_at(&csv))?;
    let js = dir.join("summary.json");
    std::fs::write(&js, serde_json::to_string_pretty(summary)?).map_err(io_at(&js))?;
    if figures {
        plot::figures(dir, &[run])?;
    }
    Ok(())
}

/// The CSV header of [`timeseries_csv`].
pub const CSV_HEADER: &str = "t,uav_x,uav_y,uav_yaw,uav_roll,target_x,target_y,u1,v1,u2,v2,u3,v3,range_m,range_est_m,\
g1,n1,mode,yaw_rate_cmd,pan_rate_cmd,tilt_rate_cmd,pan,tilt,solve_us,solve_status,iterations,in_image,u2_true,v2_true";

/// A number written with `D` decimals (the CSV's fixed precision per column).
#[derive(Debug, Clone, Copy)]
struct Fixed<const D: usize>(f64);

impl<const D: usize> serde::Serialize for Fixed<D> {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.collect_str(&format_args!("{:.*}", D, self.0))
    }
}

/// One row of `timeseries.csv`: its field names are the header, in order,
/// so the header cannot drift from the columns. `None` is an empty cell.
#[derive(Debug, serde::Serialize)]
struct CsvRow<'a> {
    t: Fixed<4>,
    uav_x: Fixed<3>,
    uav_y: Fixed<3>,
    uav_yaw: Fixed<5>,
    uav_roll: Fixed<5>,
    target_x: Fixed<3>,
    target_y: Fixed<3>,
    u1: Option<Fixed<6>>,
    v1: Option<Fixed<6>>,
    u2: Option<Fixed<6>>,
    v2: Option<Fixed<6>>,
    u3: Option<Fixed<6>>,
    v3: Option<Fixed<6>>,
    range_m: Fixed<3>,
    range_est_m: Option<Fixed<6>>,
    g1: Option<Fixed<6>>,
    n1: Option<u32>,
    mode: &'a str,
    yaw_rate_cmd: Option<Fixed<6>>,
    pan_rate_cmd: Option<Fixed<6>>,
    tilt_rate_cmd: Option<Fixed<6>>,
    pan: Fixed<5>,
    tilt: Fixed<5>,
    solve_us: Option<Fixed<6>>,
    solve_status: &'a str,
    iterations: Option<usize>,
    in_image: u8,
    u2_true: Option<Fixed<6>>,
    v2_true: Option<Fixed<6>>,
}

/// The run's time series as CSV (through the `csv` crate, one `CsvRow`
/// per frame): times in seconds, positions in metres ENU, angles in
/// radians, pixels from the image centre, rates in rad/s. `range_m` is the
/// true horizontal range, `range_est_m` and `g1` the controller's
/// (Eqs. 16, 20); empty cells where undefined.
pub fn timeseries_csv(run: &Run) -> String {
    let mut w = csv::WriterBuilder::new()
        .terminator(csv::Terminator::Any(b'\n'))
        .from_writer(Vec::with_capacity(run.records.len() * 200 + 300));
    let opt = |x: Option<f64>| x.map(Fixed::<6>);
    for r in &run.records {
        let st = r.step.as_ref();
        let per = st.and_then(|x| x.perception);
        let tr = &r.truth;
        let row = CsvRow {
            t: Fixed(r.t),
            uav_x: Fixed(tr.uav_xy[0]),
            uav_y: Fixed(tr.uav_xy[1]),
            uav_yaw: Fixed(tr.yaw),
            uav_roll: Fixed(tr.roll),
            target_x: Fixed(tr.target_xy[0]),
            target_y: Fixed(tr.target_xy[1]),
            u1: opt(r.pixel.map(|p| p.u)),
            v1: opt(r.pixel.map(|p| p.v)),
            u2: opt(st.and_then(|x| x.ideal_pixel).map(|p| p.u)),
            v2: opt(st.and_then(|x| x.ideal_pixel).map(|p| p.v)),
            u3: opt(per.map(|p| p.horizontal.u)),
            v3: opt(per.map(|p| p.horizontal.v)),
            range_m: Fixed(tr.range_m),
            range_est_m: opt(per.map(|p| p.range)),
            g1: opt(per.map(|p| p.g1)),
            n1: st.and_then(|x| x.n1),
            mode: st.map_or("rejected", |x| x.mode.as_str()),
            yaw_rate_cmd: opt(st.map(|x| x.command.yaw_rate)),
            pan_rate_cmd: opt(st.map(|x| x.command.pan_rate)),
            tilt_rate_cmd: opt(st.map(|x| x.command.tilt_rate)),
            pan: Fixed(tr.gimbal.pan),
            tilt: Fixed(tr.gimbal.tilt),
            solve_us: opt(st.map(|x| x.solve.time_us)),
            solve_status: st.map_or("", |x| x.solve.outcome.as_str()),
            iterations: st.map(|x| x.solve.iterations),
            in_image: u8::from(r.in_image),
            u2_true: opt(r.truth_ideal_pixel.map(|p| p.u)),
            v2_true: opt(r.truth_ideal_pixel.map(|p| p.v)),
        };
        if let Err(e) = w.serialize(&row) {
            tracing::warn!("timeseries.csv row at t = {} could not be written: {e}", r.t);
        }
    }
    if run.records.is_empty() {
        // The csv crate writes the header with the first row.
        let mut s = CSV_HEADER.to_owned();
        s.push('\n');
        return s;
    }
    match w.into_inner() {
        Ok(bytes) => String::from_utf8(bytes).unwrap_or_default(),
        Err(e) => {
            tracing::warn!("timeseries.csv could not be flushed: {e}");
            String::new()
        }
    }
}

/// A side-by-side table of summaries, one column per run.
pub fn table(summaries: &[Summary]) -> String {
    let mut out = String::new();
    let mut by_scenario: Vec<(&str, Vec<&Summary>)> = Vec::new();
    for s in summaries {
        match by_scenario.iter_mut().find(|(n, _)| *n == s.scenario) {
            Some((_, v)) => v.push(s),
            None => by_scenario.push((&s.scenario, vec![s])),
        }
    }
    type Row = (&'static str, fn(&Summary) -> String);
    let rows: [Row; 14] = [
        ("max R [m]", |s| format!("{:.1}", s.max_range_m)),
        ("R_M [m]", |s| format!("{:.0}", s.range_limit_m)),
        ("RMSE s2 truth [px]", |s| format!("{:.1}", s.rmse_s2_px)),
        ("RMSE s2 measured [px]", |s| format!("{:.1}", s.rmse_s2_measured_px)),
        ("frac outside", |s| format!("{:.3}", s.frac_outside)),
        ("excursions", |s| s.excursions.to_string()),
        ("longest exc. [s]", |s| format!("{:.2}", s.longest_excursion_s)),
        ("mean exc. [s]", |s| format!("{:.2}", s.mean_excursion_s)),
        ("frac in image", |s| format!("{:.3}", s.frac_target_in_image)),
        ("solve p50 [us]", |s| format!("{:.0}", s.solve_us_p50)),
        ("solve p99 [us]", |s| format!("{:.0}", s.solve_us_p99)),
        ("solve max [us]", |s| format!("{:.0}", s.solve_us_max)),
        ("fallbacks", |s| s.fallbacks.to_string()),
        ("est. vel. err [m/s]", |s| {
            s.velocity_rms_error_settled_mps
                .map_or_else(|| "-".to_owned(), |v| format!("{v:.2}"))
        }),
    ];
    for (name, runs) in by_scenario {
        let _ = writeln!(
            out,
            "{name} ({:.0} s)",
            runs.first().map(|s| s.duration_s).unwrap_or(0.0)
        );
        let _ = write!(out, "  {:<24}", "");
        for s in &runs {
            let _ = write!(out, "{:>12}", s.method);
        }
        out.push('\n');
        for (label, f) in rows {
            let _ = write!(out, "  {label:<24}");
            for s in &runs {
                let _ = write!(out, "{:>12}", f(s));
            }
            out.push('\n');
        }
        out.push('\n');
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The header the csv crate writes from [`CsvRow`]'s fields is
    /// [`CSV_HEADER`], and a row has as many cells as the header.
    #[test]
    fn the_csv_header_is_the_row_type() {
        let row = CsvRow {
            t: Fixed(1.0),
            uav_x: Fixed(0.0),
            uav_y: Fixed(0.0),
            uav_yaw: Fixed(0.0),
            uav_roll: Fixed(0.0),
            target_x: Fixed(0.0),
            target_y: Fixed(0.0),
            u1: None,
            v1: None,
            u2: None,
            v2: None,
            u3: None,
            v3: None,
            range_m: Fixed(100.0),
            range_est_m: None,
            g1: None,
            n1: Some(2),
            mode: "J1",
            yaw_rate_cmd: Some(Fixed(0.1)),
            pan_rate_cmd: None,
            tilt_rate_cmd: None,
            pan: Fixed(0.0),
            tilt: Fixed(0.0),
            solve_us: None,
            solve_status: "converged",
            iterations: Some(7),
            in_image: 1,
            u2_true: None,
            v2_true: None,
        };
        let mut w = csv::Writer::from_writer(Vec::new());
        w.serialize(&row).unwrap();
        let text = String::from_utf8(w.into_inner().unwrap()).unwrap();
        let mut lines = text.lines();
        assert_eq!(lines.next().unwrap(), CSV_HEADER);
        let cells: Vec<&str> = lines.next().unwrap().split(',').collect();
        assert_eq!(cells.len(), CSV_HEADER.split(',').count());
        assert_eq!(
            (cells[0], cells[13], cells[16], cells[18]),
            ("1.0000", "100.000", "2", "0.100000")
        );
    }
}
