//! The wind sweep (`keepsight compare --wind-sweep`): every method on the
//! paper's scenarios and `fast-11`, in winds of 0, 4, 6 and 8 m/s from eight
//! directions, calm and in moderate Dryden turbulence, over several seeds.
//!
//! A cell is one scenario, wind (speed, bearing, turbulence), seed and
//! method; its row is the run's [`Summary`] plus the wind and the share of
//! time outside `R_M` after the first [`SETTLE_S`] seconds. Cells run in
//! parallel on `threads` worker threads (std scoped threads pulling from
//! one atomic work index: a sweep is thousands of independent runs, no
//! work-stealing needed). The heat map draws, per method, the mean share
//! outside `R_M` per wind speed and direction.
//!
//! Pure simulation plus one PNG writer; the terminal edge is `cli`.

use crate::controller::Method;
use crate::sim::metrics::{Summary, summarize};
use crate::sim::plot::PlotError;
use crate::sim::runner::{Run, run};
use crate::sim::scenario::Scenario;
use crate::sim::wind::{Turbulence, WindSpec};
use plotters::prelude::*;
use serde::{Deserialize, Serialize};
use std::path::Path;
use std::sync::Mutex;
use std::sync::atomic::{AtomicUsize, Ordering};

/// Rows count the share outside `R_M` from this time on, seconds (the
/// turn-in from the paper's initial condition comes first).
pub const SETTLE_S: f64 = 10.0;

/// The default wind speeds, m/s.
pub const SPEEDS: [f64; 4] = [0.0, 4.0, 6.0, 8.0];

/// Which air data the simulated vehicle reports in `state`: the three cases
/// of `docs/MODEL.md`, "Wind".
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum AirData {
    /// Case (c), the paper's no-GPS premise: neither the ground velocity
    /// nor a wind estimate.
    #[default]
    None,
    /// Case (b): the ground velocity (GNSS/INS), so the station estimates
    /// the wind itself; the realistic field case.
    Ground,
    /// Case (a): the ground velocity and the autopilot's wind estimate.
    Autopilot,
}

impl AirData {
    /// The name in rows and tables.
    pub fn as_str(self) -> &'static str {
        match self {
            AirData::None => "none",
            AirData::Ground => "ground",
            AirData::Autopilot => "autopilot",
        }
    }

    /// The case letter of `docs/MODEL.md`, "Wind".
    pub fn case(self) -> char {
        match self {
            AirData::None => 'c',
            AirData::Ground => 'b',
            AirData::Autopilot => 'a',
        }
    }
}

/// One cell's result.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Row {
    /// The run's summary (the fields of `compare --json`).
    #[serde(flatten)]
    pub summary: Summary,
    /// Mean wind speed, m/s.
    pub wind_speed_mps: f64,
    /// Where it blows from, compass degrees.
    pub wind_from_deg: f64,
    /// The gusts.
    pub turbulence: Turbulence,
    /// The air data in `state` (rows written before it existed are case (c)).
    #[serde(default)]
    pub air_data: AirData,
    /// Share of frames with `R > R_M` from [`SETTLE_S`] on.
    pub frac_outside_settled: f64,
    /// RMS error of the controller's wind estimate against the true air-mass
    /// velocity, m/s, after [`SETTLE_S`]; `None` without an estimate.
    pub wind_rms_error_mps: Option<f64>,
    /// The run's [`along_track_growth`], metres: how far the target's lead
    /// along its own course grows over some interval whatever the UAV does
    /// (rows written before it existed read 0).
    #[serde(default)]
    pub along_track_growth_m: f64,
}

/// A bound no controller escapes, from a run's truth (metres). A UAV's
/// ground velocity along the target's course `c` is at most
/// `V_t + w . c` (its air velocity has length `V_t`), so the target's lead
/// along `c`, `s = c . (p_T - p_UAV)`, grows at least at
/// `|v_T| - V_t - w . c`, exactly on straight legs. This is the largest
/// integral of that rate over any interval of the run (Kadane's scan), with
/// the true airspeed `|v_ground - w|`, the true wind at the UAV and the
/// target's true speed and heading. A UAV that starts that interval no
/// further ahead than `a` along the target's course ends it at least
/// `G - a` behind: with `G` above `1.3 R_M + a`, no controller keeps the
/// range inside 1.3 R_M (`docs/REPRODUCTION.md`, "Where no method can meet
/// them").
pub fn along_track_growth(records: &[crate::sim::runner::Record]) -> f64 {
    let (mut best, mut run) = (0.0f64, 0.0f64);
    for w in records.windows(2) {
        let (a, b) = (&w[0].truth, &w[1].truth);
        let dt = b.t - a.t;
        if !(dt.is_finite() && dt > 0.0) {
            continue;
        }
        let (s, c) = a.target_heading.sin_cos();
        let air = (a.ground_velocity[0] - a.wind[0]).hypot(a.ground_velocity[1] - a.wind[1]);
        let rate = a.target_speed - air - (a.wind[0] * c + a.wind[1] * s);
        run = (run + rate * dt).max(0.0);
        best = best.max(run);
    }
    best
}

/// One cell to run.
#[derive(Debug, Clone)]
pub struct Cell {
    /// The scenario with the cell's wind.
    pub scenario: Scenario,
    /// The wind.
    pub wind: WindSpec,
    /// The seed.
    pub seed: u64,
    /// The method.
    pub method: Method,
    /// The air data the vehicle reports.
    pub air_data: AirData,
}

/// The sweep's cells: every scenario x speed x direction (one direction for
/// calm air) x turbulence x seed x method, with each scenario cut to at
/// most `max_duration_s` seconds when given; case (c), no air data in
/// `state` ([`with_air_data`] sets another case).
///
/// # Errors
/// A wind the scenario cannot take (faster than its airspeed).
pub fn cells(
    scenarios: &[Scenario],
    speeds: &[f64],
    directions: usize,
    turbulence: &[Turbulence],
    seeds: &[u64],
    methods: &[Method],
    max_duration_s: Option<f64>,
) -> Result<Vec<Cell>, crate::sim::ScenarioError> {
    let mut out = Vec::new();
    for s in scenarios {
        for &speed in speeds {
            let dirs = if speed == 0.0 { 1 } else { directions.max(1) };
            for d in 0..dirs {
                let from = 360.0 * d as f64 / dirs as f64;
                for &turb in turbulence {
                    let wind = WindSpec {
                        speed_mps: speed,
                        from_deg: from,
                        turbulence: turb,
                        ..WindSpec::default()
                    };
                    let mut spec = s.spec().clone();
                    spec.wind = wind.clone();
                    if let Some(cap) = max_duration_s {
                        spec.duration_s = spec.duration_s.min(cap);
                    }
                    let scenario = Scenario::from_spec(spec)?;
                    for &seed in seeds {
                        for &method in methods {
                            out.push(Cell {
                                scenario: scenario.clone(),
                                wind: wind.clone(),
                                seed,
                                method,
                                air_data: AirData::None,
                            });
                        }
                    }
                }
            }
        }
    }
    Ok(out)
}

/// `cells` with their vehicles reporting the air data of `air` (the
/// scenarios' `[sensors]` `ground_velocity` and `wind_estimate`).
///
/// # Errors
/// A scenario that no longer validates (none of the shipped ones).
pub fn with_air_data(cells: Vec<Cell>, air: AirData) -> Result<Vec<Cell>, crate::sim::ScenarioError> {
    cells
        .into_iter()
        .map(|c| {
            let mut spec = c.scenario.spec().clone();
            spec.sensors.ground_velocity = air != AirData::None;
            spec.sensors.wind_estimate = air == AirData::Autopilot;
            Ok(Cell {
                scenario: Scenario::from_spec(spec)?,
                air_data: air,
                ..c
            })
        })
        .collect()
}

/// The row of a finished run in `wind` with the air data `air`.
pub fn row(run: &Run, wind: &WindSpec, air: AirData) -> Row {
    let settled: Vec<_> = run.records.iter().filter(|r| r.t >= SETTLE_S).collect();
    let outside = settled.iter().filter(|r| r.truth.range_m > run.range_limit_m).count();
    let (mut sq, mut n) = (0.0, 0usize);
    for r in &settled {
        if let Some(w) = &r.wind_estimate {
            sq += (w.wind[0] - r.truth.wind[0]).powi(2) + (w.wind[1] - r.truth.wind[1]).powi(2);
            n += 1;
        }
    }
    Row {
        summary: summarize(run),
        wind_speed_mps: wind.speed_mps,
        wind_from_deg: wind.from_deg,
        turbulence: wind.turbulence,
        air_data: air,
        frac_outside_settled: if settled.is_empty() {
            0.0
        } else {
            outside as f64 / settled.len() as f64
        },
        wind_rms_error_mps: (n > 0).then(|| (sq / n as f64).sqrt()),
        along_track_growth_m: along_track_growth(&run.records),
    }
}

/// Run every cell on `threads` threads; `done` is called after each cell
/// with its row and the number finished (e.g. to stream rows to a file, so
/// a sweep stopped early keeps what it ran). Rows come back in the cells'
/// order.
pub fn run_cells(cells: &[Cell], threads: usize, done: &(dyn Fn(&Row, usize) + Sync)) -> Vec<Row> {
    let next = AtomicUsize::new(0);
    let finished = AtomicUsize::new(0);
    let rows: Mutex<Vec<(usize, Row)>> = Mutex::new(Vec::with_capacity(cells.len()));
    std::thread::scope(|scope| {
        for _ in 0..threads.max(1) {
            scope.spawn(|| {
                loop {
                    let i = next.fetch_add(1, Ordering::Relaxed);
                    let Some(c) = cells.get(i) else {
                        break;
                    };
                    let r = row(&run(&c.scenario, c.method, c.seed), &c.wind, c.air_data);
                    done(&r, finished.fetch_add(1, Ordering::Relaxed) + 1);
                    if let Ok(mut v) = rows.lock() {
                        v.push((i, r));
                    }
                }
            });
        }
    });
    let mut rows = rows.into_inner().unwrap_or_default();
    rows.sort_by_key(|(i, _)| *i);
    rows.into_iter().map(|(_, r)| r).collect()
}

/// The heat map: one panel per method (in `methods`' order), wind speed
/// up, wind direction across, each cell the mean share of time outside
/// `R_M` (after [`SETTLE_S`]) over the rows of that speed and direction
/// (every scenario, seed and turbulence in `rows`), its value printed.
///
/// # Errors
/// [`PlotError`] when the PNG cannot be drawn or written.
pub fn heatmap(path: &Path, rows: &[Row], methods: &[Method], title: &str) -> Result<(), PlotError> {
    let fail = |message: String| PlotError {
        path: path.display().to_string(),
        message,
    };
    let mut speeds: Vec<f64> = rows.iter().map(|r| r.wind_speed_mps).collect();
    speeds.sort_by(f64::total_cmp);
    speeds.dedup();
    let mut dirs: Vec<f64> = rows
        .iter()
        .filter(|r| r.wind_speed_mps > 0.0)
        .map(|r| r.wind_from_deg)
        .collect();
    dirs.sort_by(f64::total_cmp);
    dirs.dedup();
    if dirs.is_empty() {
        dirs.push(0.0);
    }
    let cols = methods.len().clamp(1, 3);
    let lines = methods.len().div_ceil(cols).max(1);
    let size = (420 * cols as u32, 60 + 300 * lines as u32);
    let mut pixels = super::plot::canvas(size);
    {
        let root = BitMapBackend::with_buffer(&mut pixels, size).into_drawing_area();
        root.fill(&WHITE).map_err(|x| fail(x.to_string()))?;
        let (head, body) = root.split_vertically(50);
        head.draw(&Text::new(title.to_owned(), (10, 15), ("DejaVu Sans", 18)))
            .map_err(|x| fail(x.to_string()))?;
        let areas = body.split_evenly((lines, cols));
        for (area, method) in areas.iter().zip(methods) {
            let mine: Vec<&Row> = rows.iter().filter(|r| r.summary.method == method.as_str()).collect();
            let mut chart = ChartBuilder::on(area)
                .caption(method.as_str(), ("DejaVu Sans", 16))
                .margin(8)
                .x_label_area_size(30)
                .y_label_area_size(45)
                .build_cartesian_2d(0.0..dirs.len() as f64, 0.0..speeds.len() as f64)
                .map_err(|x| fail(x.to_string()))?;
            let dlabels = dirs.clone();
            let slabels = speeds.clone();
            chart
                .configure_mesh()
                .disable_mesh()
                .x_labels(dirs.len() * 2 + 1)
                .y_labels(speeds.len() * 2 + 1)
                .x_label_formatter(&|x| {
                    let i = (x - 0.5).round();
                    if (x - 0.5 - i).abs() < 0.01 && i >= 0.0 {
                        dlabels.get(i as usize).map(|d| format!("{d:.0}")).unwrap_or_default()
                    } else {
                        String::new()
                    }
                })
                .y_label_formatter(&|y| {
                    let i = (y - 0.5).round();
                    if (y - 0.5 - i).abs() < 0.01 && i >= 0.0 {
                        slabels.get(i as usize).map(|s| format!("{s:.0}")).unwrap_or_default()
                    } else {
                        String::new()
                    }
                })
                .x_desc("wind from [deg]")
                .y_desc("wind [m/s]")
                .label_style(("DejaVu Sans", 11))
                .draw()
                .map_err(|x| fail(x.to_string()))?;
            for (si, s) in speeds.iter().enumerate() {
                for (di, d) in dirs.iter().enumerate() {
                    let vals: Vec<f64> = mine
                        .iter()
                        .filter(|r| r.wind_speed_mps == *s && (*s == 0.0 || r.wind_from_deg == *d))
                        .map(|r| r.frac_outside_settled)
                        .collect();
                    if vals.is_empty() {
                        continue;
                    }
                    let mean = vals.iter().sum::<f64>() / vals.len() as f64;
                    // White at 0, red at 0.2 and above.
                    let k = (mean / 0.2).clamp(0.0, 1.0);
                    let color = RGBColor(255, (255.0 * (1.0 - k)) as u8, (255.0 * (1.0 - k)) as u8);
                    let (x, y) = (di as f64, si as f64);
                    chart
                        .draw_series(std::iter::once(Rectangle::new(
                            [(x, y), (x + 1.0, y + 1.0)],
                            color.filled(),
                        )))
                        .map_err(|x| fail(x.to_string()))?;
                    chart
                        .draw_series(std::iter::once(Text::new(
                            format!("{:.1}%", 100.0 * mean),
                            (x + 0.12, y + 0.6),
                            ("DejaVu Sans", 11),
                        )))
                        .map_err(|x| fail(x.to_string()))?;
                }
            }
        }
        root.present().map_err(|x| fail(x.to_string()))?;
    }
    super::plot::save_png(path, size, &pixels)
}

/// The worst of `rows` per scenario, method, wind speed and turbulence
/// (over directions and seeds): `(scenario, method, speed, turbulence,
/// max R / R_M, worst settled share outside, least share in image, cells)`.
pub type Worst = (String, String, f64, Turbulence, f64, f64, f64, usize);

/// Aggregate `rows` into [`Worst`] lines, in first-seen order.
pub fn worst(rows: &[Row]) -> Vec<Worst> {
    let mut out: Vec<Worst> = Vec::new();
    for r in rows {
        let s = &r.summary;
        let key = (s.scenario.clone(), s.method.clone(), r.wind_speed_mps, r.turbulence);
        let ratio = s.max_range_m / s.range_limit_m;
        match out
            .iter_mut()
            .find(|w| (w.0.as_str(), w.1.as_str(), w.2, w.3) == (key.0.as_str(), key.1.as_str(), key.2, key.3))
        {
            Some(w) => {
                w.4 = w.4.max(ratio);
                w.5 = w.5.max(r.frac_outside_settled);
                w.6 = w.6.min(s.frac_target_in_image);
                w.7 += 1;
            }
            None => out.push((
                key.0,
                key.1,
                key.2,
                key.3,
                ratio,
                r.frac_outside_settled,
                s.frac_target_in_image,
                1,
            )),
        }
    }
    out
}

/// The goals for one method over the cells of `scenarios` in
/// `rows` (`docs/REPRODUCTION.md`, "The wind sweep").
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct Goals {
    /// Cells of the method in the goal scenarios.
    pub cells: usize,
    /// Of them, with a mean wind.
    pub windy: usize,
    /// Cells with max R beyond 1.3 R_M.
    pub beyond_1_3_rm: usize,
    /// Of them, cells whose [`along_track_growth`] puts 1.3 R_M out of
    /// reach of a UAV that starts the interval at the escort's station
    /// behind the target (the escort's standoff back along its course, times
    /// the cosine of `escort.station_bearing_deg`).
    pub beyond_out_of_reach: usize,
    /// Cells with the target in the image in under 99 % of frames.
    pub in_image_below_99: usize,
    /// Cells with more than 2 % of frames outside R_M after [`SETTLE_S`].
    pub outside_above_2pct: usize,
    /// Calm, still-air cells with any frame outside R_M after [`SETTLE_S`].
    pub calm_outside: usize,
    /// Windy cells where the method's share outside is lower than each
    /// baseline's in the same scenario, wind, turbulence and seed (a tie
    /// at zero counts).
    pub better_than: Vec<(String, usize)>,
    /// The largest max R / R_M, the least share in the image and the
    /// largest share outside after [`SETTLE_S`].
    pub worst: (f64, f64, f64),
}

/// Evaluate [`Goals`] for `method` against `baselines` on `scenarios`.
pub fn goals(rows: &[Row], method: &str, baselines: &[&str], scenarios: &[&str]) -> Goals {
    let same = |a: &Row, b: &Row| {
        a.summary.scenario == b.summary.scenario
            && a.wind_speed_mps == b.wind_speed_mps
            && a.wind_from_deg == b.wind_from_deg
            && a.turbulence == b.turbulence
            && a.summary.seed == b.summary.seed
            && a.air_data == b.air_data
    };
    // The escort's station, how far behind the target along its course.
    let params = crate::config::Params::default();
    let station = -params.escort_geometry().standoff_m * params.escort.station_bearing_deg.to_radians().cos();
    let mut g = Goals {
        better_than: baselines.iter().map(|b| ((*b).to_owned(), 0)).collect(),
        worst: (0.0, 1.0, 0.0),
        ..Goals::default()
    };
    for r in rows
        .iter()
        .filter(|r| r.summary.method == method && scenarios.contains(&r.summary.scenario.as_str()))
    {
        let s = &r.summary;
        g.cells += 1;
        let ratio = s.max_range_m / s.range_limit_m;
        g.worst = (
            g.worst.0.max(ratio),
            g.worst.1.min(s.frac_target_in_image),
            g.worst.2.max(r.frac_outside_settled),
        );
        g.beyond_1_3_rm += usize::from(ratio > 1.3);
        g.beyond_out_of_reach += usize::from(ratio > 1.3 && station + r.along_track_growth_m > 1.3 * s.range_limit_m);
        g.in_image_below_99 += usize::from(s.frac_target_in_image < 0.99);
        g.outside_above_2pct += usize::from(r.frac_outside_settled > 0.02);
        let calm = r.wind_speed_mps == 0.0 && r.turbulence == Turbulence::None;
        g.calm_outside += usize::from(calm && r.frac_outside_settled > 0.0);
        if r.wind_speed_mps > 0.0 {
            g.windy += 1;
            for (name, n) in &mut g.better_than {
                let mine = r.frac_outside_settled;
                if let Some(b) = rows.iter().find(|b| b.summary.method == *name && same(r, b)) {
                    let theirs = b.frac_outside_settled;
                    *n += usize::from(mine < theirs || (mine == 0.0 && theirs == 0.0));
                }
            }
        }
    }
    g
}

/// The shipped scenarios of the wind sweep: the paper's and `fast-11`.
/// The goal scenarios (4.1, 4.3, 5.4) come first, then 4.2 and fast-11.
pub fn sweep_scenarios() -> Vec<String> {
    let mut names: Vec<String> = crate::sim::scenario::shipped_names()
        .into_iter()
        .filter(|n| n.starts_with("paper-") || n == "fast-11")
        .collect();
    names.sort_by_key(|n| (n == "paper-4.2" || n == "fast-11", n.clone()));
    names
}

#[cfg(test)]
mod tests {
    use super::*;

    fn row(method: &str, wind: f64, outside: f64, max_r: f64) -> Row {
        let text = "duration_s = 1.0\n[target]\n";
        let s = Scenario::from_toml(text, "input", "paper-4.1").unwrap();
        let mut r = super::row(&run(&s, Method::Lsm, 1), &WindSpec::default(), AirData::None);
        r.summary.method = method.to_owned();
        r.summary.max_range_m = max_r;
        r.wind_speed_mps = wind;
        r.frac_outside_settled = outside;
        r
    }

    #[test]
    fn the_air_data_case_sets_the_vehicles_sensors_and_labels_the_rows() {
        let s = Scenario::from_toml("duration_s = 1.0\n[target]\n", "input", "paper-4.1").unwrap();
        let turb = [Turbulence::None];
        for (air, ground, wind) in [
            (AirData::None, false, false),
            (AirData::Ground, true, false),
            (AirData::Autopilot, true, true),
        ] {
            let plain = cells(std::slice::from_ref(&s), &[4.0], 2, &turb, &[1], &[Method::Lsm], None).unwrap();
            let cells = with_air_data(plain, air).unwrap();
            assert_eq!(cells.len(), 2);
            for c in &cells {
                let sensors = &c.scenario.spec().sensors;
                assert_eq!(
                    (sensors.ground_velocity, sensors.wind_estimate),
                    (ground, wind),
                    "{air:?}"
                );
                assert_eq!(c.air_data, air);
            }
            let r = super::row(&run(&cells[0].scenario, Method::Lsm, 1), &cells[0].wind, air);
            assert_eq!(r.air_data, air);
            let back: Row = serde_json::from_str(&serde_json::to_string(&r).unwrap()).unwrap();
            assert_eq!(back.air_data, air);
        }
    }

    #[test]
    fn goals_count_each_cell_against_the_same_cell_of_each_baseline() {
        let rows = vec![
            row("proposed+est", 0.0, 0.0, 90.0),
            row("proposed+est", 8.0, 0.01, 140.0),
            row("proposed", 8.0, 0.2, 150.0),
            row("pbvs+wind", 8.0, 0.005, 120.0),
        ];
        let g = goals(&rows, "proposed+est", &["proposed", "pbvs+wind"], &["paper-4.1"]);
        assert_eq!((g.cells, g.windy, g.beyond_1_3_rm, g.calm_outside), (2, 1, 1, 0));
        assert_eq!(
            g.better_than,
            vec![("proposed".to_owned(), 1), ("pbvs+wind".to_owned(), 0)]
        );
        assert!((g.worst.0 - 1.4).abs() < 1e-12);
    }

    /// The bound on fast-11 (the target east at 11 m/s) from the run's
    /// truth: in still air the UAV's 16 m/s outruns it (no growth); with
    /// 8 m/s blowing from the east the UAV makes at most 8 m/s upwind, so
    /// the target's lead grows at 3 m/s for the whole run, 3 x 60 s; with
    /// the same wind from the west it never grows. Whatever the method flew,
    /// its range ends above what the bound forces from its start.
    #[test]
    fn the_along_track_bound_integrates_the_targets_lead_over_the_uavs_best() {
        let s = Scenario::load("fast-11").unwrap();
        let all = cells(
            std::slice::from_ref(&s),
            &[0.0, 8.0],
            4,
            &[Turbulence::None],
            &[1],
            &[Method::ProposedEst],
            Some(60.0),
        )
        .unwrap();
        for (speed, from, want) in [(0.0, 0.0, 0.0), (8.0, 90.0, 180.0), (8.0, 270.0, 0.0)] {
            let cell = all
                .iter()
                .find(|c| c.wind.speed_mps == speed && c.wind.from_deg == from)
                .unwrap();
            let r = super::row(&run(&cell.scenario, cell.method, 1), &cell.wind, AirData::None);
            let g = r.along_track_growth_m;
            assert!(
                (g - want).abs() <= 0.02 * want + 0.5,
                "{speed} m/s from {from}: G = {g:.1} m, want {want}"
            );
            // The UAV starts 85 m behind the target, the growth's interval
            // starts at once (the wind is steady), so the lead ends at
            // least 85 m + G.
            let max_r = r.summary.max_range_m;
            assert!(
                max_r >= 85.0 + g - 1.0,
                "max R {max_r:.1} m below the bound 85 + {g:.1} m"
            );
        }
    }
}
