//! PNG figures of runs, like the paper's Figs. 4-6 and 14 (plotters, bitmap
//! backend). Each figure overlays every run it is given on the same axes, so
//! `keepsight sim` (one run) and `keepsight compare` (several) share them:
//!
//! - `trajectory.png`: top-down UAV and target paths, metres ENU;
//! - `range.png`: the true `R` against time, `R_M` dashed, excursions shaded;
//! - `yaw_rate.png`: the commanded `u_psi`, rad/s;
//! - `pixels.png`: `(u2, v2)` (controller's) and `(u1, v1)` (detected), px;
//! - `gimbal.png`: true pan and tilt, radians;
//! - `mode.png`: the mode timeline and the switching counter `n1`;
//! - `velocity.png` (runs with an estimator only): the target's estimated
//!   velocity and its 1-sigma band against the truth, m/s.
//!
//! It writes only the files the caller names; it must not run simulations.

use crate::sim::metrics::excursions;
use crate::sim::runner::Run;
use crate::wire::Mode;
use plotters::coord::Shift;
use plotters::prelude::*;
use std::path::{Path, PathBuf};

/// A figure could not be drawn or written.
#[derive(Debug, thiserror::Error)]
#[error("cannot draw {path}: {message}")]
pub struct PlotError {
    /// The figure's path.
    pub path: String,
    /// What plotters reported.
    pub message: String,
}

/// The font family of every label (installed with fontconfig).
const FONT: &str = "DejaVu Sans";

/// The colour a method is drawn in, the same in every figure.
pub fn method_color(method: &str) -> RGBColor {
    match method {
        "proposed" => RGBColor(214, 39, 40),
        "p1soft" => RGBColor(31, 119, 180),
        "lsm" => RGBColor(44, 160, 44),
        "pbvs" => RGBColor(148, 103, 189),
        "pbvs+wind" => RGBColor(140, 86, 75),
        "proposed+est" => RGBColor(23, 190, 207),
        _ => RGBColor(255, 127, 14),
    }
}

struct Series {
    label: String,
    color: RGBColor,
    dashed: bool,
    points: Vec<Option<(f64, f64)>>,
}

#[derive(Default)]
struct Panel {
    title: String,
    x_desc: String,
    y_desc: String,
    series: Vec<Series>,
    /// Dashed horizontal lines: value, colour, label.
    hlines: Vec<(f64, RGBColor, String)>,
    /// Shaded x intervals.
    shades: Vec<(f64, f64, RGBColor)>,
    equal_aspect: bool,
    /// Fixed y range, if any.
    y_range: Option<(f64, f64)>,
    /// Label the y axis with mode names.
    mode_axis: bool,
    /// Draw points instead of lines.
    scatter: bool,
    /// One-pixel lines: plotters draws near-vertical wide lines with
    /// artefacts that leave the plotting area, and step-like series (n1)
    /// are all near-vertical jumps.
    thin: bool,
}

fn bounds(values: impl Iterator<Item = f64>) -> (f64, f64) {
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for v in values.filter(|v| v.is_finite()) {
        lo = lo.min(v);
        hi = hi.max(v);
    }
    if !lo.is_finite() {
        return (0.0, 1.0);
    }
    if hi - lo < 1e-9 {
        return (lo - 1.0, hi + 1.0);
    }
    let pad = 0.05 * (hi - lo);
    (lo - pad, hi + pad)
}

/// Runs of consecutive `Some` points.
fn segments(points: &[Option<(f64, f64)>]) -> Vec<Vec<(f64, f64)>> {
    let mut out = Vec::new();
    let mut cur = Vec::new();
    for p in points {
        match p {
            Some(p) if p.0.is_finite() && p.1.is_finite() => cur.push(*p),
            _ => {
                if !cur.is_empty() {
                    out.push(std::mem::take(&mut cur));
                }
            }
        }
    }
    if !cur.is_empty() {
        out.push(cur);
    }
    out
}

const MODES: [Mode; 10] = [
    Mode::J1,
    Mode::J2,
    Mode::Jg,
    Mode::Lsm,
    Mode::P1Soft,
    Mode::Pbvs,
    Mode::Escort,
    Mode::Lost,
    Mode::Fallback,
    Mode::Return,
];

fn mode_index(m: Mode) -> f64 {
    MODES.iter().position(|x| *x == m).unwrap_or(0) as f64
}

/// The panel's axis ranges `(x0, x1, y0, y1)`: the data's bounds (or its
/// `y_range`), widened to an equal aspect when it asks, on an area of
/// `(w, h)` pixels.
fn panel_ranges(p: &Panel, (w, h): (u32, u32)) -> (f64, f64, f64, f64) {
    let all = || p.series.iter().flat_map(|s| s.points.iter().flatten());
    let (mut x0, mut x1) = bounds(all().map(|q| q.0));
    let (mut y0, mut y1) = match p.y_range {
        Some(r) => r,
        None => bounds(all().map(|q| q.1).chain(p.hlines.iter().map(|h| h.0))),
    };
    if p.equal_aspect {
        let ratio = f64::from(w.saturating_sub(80).max(1)) / f64::from(h.saturating_sub(70).max(1));
        let (xs, ys) = (x1 - x0, y1 - y0);
        if xs / ys < ratio {
            let extra = (ys * ratio - xs) / 2.0;
            x0 -= extra;
            x1 += extra;
        } else {
            let extra = (xs / ratio - ys) / 2.0;
            y0 -= extra;
            y1 += extra;
        }
    }
    (x0, x1, y0, y1)
}

/// A panel's chart: two `f64` axes.
type Chart<'a, DB> = ChartContext<
    'a,
    DB,
    plotters::coord::cartesian::Cartesian2d<
        plotters::coord::types::RangedCoordf64,
        plotters::coord::types::RangedCoordf64,
    >,
>;

/// The panel's series on `chart`: each run of points as a line, dashes or
/// dots, the first run of a labelled series in the legend.
fn draw_series<DB: DrawingBackend>(chart: &mut Chart<'_, DB>, p: &Panel) -> Result<(), String>
where
    DB::ErrorType: 'static,
{
    let e = |e: &dyn std::fmt::Display| e.to_string();
    for s in &p.series {
        let mut first = true;
        for seg in segments(&s.points) {
            let color = s.color;
            let anno = if p.scatter {
                chart
                    .draw_series(seg.into_iter().map(|q| Circle::new(q, 1, color.filled())))
                    .map_err(|x| e(&x))?
            } else if s.dashed {
                let style = ShapeStyle {
                    color: color.to_rgba(),
                    filled: false,
                    stroke_width: 1,
                };
                chart
                    .draw_series(DashedLineSeries::new(seg, 4, 3, style))
                    .map_err(|x| e(&x))?
            } else {
                let width = if p.thin { 1 } else { 2 };
                chart
                    .draw_series(LineSeries::new(seg, color.stroke_width(width)))
                    .map_err(|x| e(&x))?
            };
            if first && !s.label.is_empty() {
                anno.label(s.label.as_str())
                    .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], color.stroke_width(2)));
            }
            first = false;
        }
    }
    Ok(())
}

fn draw_panel<DB: DrawingBackend>(area: &DrawingArea<DB, Shift>, p: &Panel) -> Result<(), String>
where
    DB::ErrorType: 'static,
{
    let (x0, x1, y0, y1) = panel_ranges(p, area.dim_in_pixel());
    let e = |e: &dyn std::fmt::Display| e.to_string();
    let mut chart = ChartBuilder::on(area)
        .caption(&p.title, (FONT, 18))
        .margin(8)
        .x_label_area_size(35)
        .y_label_area_size(60)
        .build_cartesian_2d(x0..x1, y0..y1)
        .map_err(|x| e(&x))?;
    let mut mesh = chart.configure_mesh();
    mesh.x_desc(p.x_desc.as_str())
        .y_desc(p.y_desc.as_str())
        .label_style((FONT, 12))
        .axis_desc_style((FONT, 14));
    if p.mode_axis {
        mesh.y_labels(MODES.len()).y_label_formatter(&|_| String::new());
    }
    mesh.draw().map_err(|x| e(&x))?;
    if p.mode_axis {
        // Mode names inside the plot, above each mode's row.
        let x = x0 + 0.005 * (x1 - x0);
        chart
            .draw_series(
                MODES
                    .iter()
                    .enumerate()
                    .map(|(i, m)| Text::new(m.as_str(), (x, i as f64 + 0.4), (FONT, 13))),
            )
            .map_err(|x| e(&x))?;
    }
    for (a, b, c) in &p.shades {
        chart
            .draw_series(std::iter::once(Rectangle::new(
                [(*a, y0), (*b, y1)],
                c.mix(0.15).filled(),
            )))
            .map_err(|x| e(&x))?;
    }
    for (y, c, label) in &p.hlines {
        let style = ShapeStyle {
            color: c.to_rgba(),
            filled: false,
            stroke_width: 2,
        };
        let anno = chart
            .draw_series(DashedLineSeries::new(vec![(x0, *y), (x1, *y)], 8, 6, style))
            .map_err(|x| e(&x))?;
        if !label.is_empty() {
            let c = *c;
            anno.label(label.as_str())
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], c.stroke_width(2)));
        }
    }
    draw_series(&mut chart, p)?;
    let labelled =
        p.series.iter().any(|s| s.points.iter().any(Option::is_some)) || p.hlines.iter().any(|h| !h.2.is_empty());
    if !labelled {
        return Ok(());
    }
    chart
        .configure_series_labels()
        .label_font((FONT, 12))
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .position(SeriesLabelPosition::UpperRight)
        .draw()
        .map_err(|x| e(&x))?;
    Ok(())
}

/// An RGB canvas of `size` pixels (3 bytes a pixel, rows top first) for a
/// [`BitMapBackend::with_buffer`]; [`save_png`] writes it.
pub fn canvas(size: (u32, u32)) -> Vec<u8> {
    vec![255; size.0 as usize * size.1 as usize * 3]
}

/// Write a drawn [`canvas`] of `size` pixels to `path` as an 8-bit RGB PNG
/// (the `png` crate: plotters' own encoder would pull in the whole `image`
/// crate for this one format).
///
/// # Errors
/// [`PlotError`] naming `path` when the file cannot be written.
pub fn save_png(path: &Path, size: (u32, u32), pixels: &[u8]) -> Result<(), PlotError> {
    let fail = |message: String| PlotError {
        path: path.display().to_string(),
        message,
    };
    let file = std::fs::File::create(path).map_err(|e| fail(e.to_string()))?;
    let mut encoder = png::Encoder::new(std::io::BufWriter::new(file), size.0, size.1);
    encoder.set_color(png::ColorType::Rgb);
    encoder.set_depth(png::BitDepth::Eight);
    let mut writer = encoder.write_header().map_err(|e| fail(e.to_string()))?;
    writer.write_image_data(pixels).map_err(|e| fail(e.to_string()))?;
    writer.finish().map_err(|e| fail(e.to_string()))
}

fn write_png(path: &Path, size: (u32, u32), panels: &[Panel]) -> Result<(), PlotError> {
    let fail = |message: String| PlotError {
        path: path.display().to_string(),
        message,
    };
    let mut pixels = canvas(size);
    {
        let root = BitMapBackend::with_buffer(&mut pixels, size).into_drawing_area();
        root.fill(&WHITE).map_err(|x| fail(x.to_string()))?;
        let areas = root.split_evenly((panels.len().max(1), 1));
        for (area, panel) in areas.iter().zip(panels) {
            draw_panel(area, panel).map_err(fail)?;
        }
        root.present().map_err(|x| fail(x.to_string()))?;
    }
    save_png(path, size, &pixels)
}

fn time_series(run: &Run, f: impl Fn(&crate::sim::runner::Record) -> Option<f64>) -> Vec<Option<(f64, f64)>> {
    run.records.iter().map(|r| f(r).map(|y| (r.t, y))).collect()
}

/// Draw every figure for `runs` (overlaid) into `dir`, returning the paths.
///
/// # Errors
/// [`PlotError`] naming the figure that failed.
pub fn figures(dir: &Path, runs: &[&Run]) -> Result<Vec<PathBuf>, PlotError> {
    let Some(first) = runs.first() else {
        return Ok(Vec::new());
    };
    let f = Figures { dir, runs, first };
    let mut out = vec![
        f.trajectory()?,
        f.range()?,
        f.yaw_rate()?,
        f.pixels()?,
        f.gimbal()?,
        f.mode()?,
    ];
    out.extend(f.velocity()?);
    Ok(out)
}

/// The runs one set of figures overlays, and where they go.
struct Figures<'a> {
    dir: &'a Path,
    runs: &'a [&'a Run],
    /// The run whose scenario, truth and limits the figures show.
    first: &'a Run,
}

const T_DESC: &str = "t [s]";

fn label(r: &Run) -> String {
    r.method.as_str().to_owned()
}

fn color(r: &Run) -> RGBColor {
    method_color(r.method.as_str())
}

impl Figures<'_> {
    fn title(&self, what: &str) -> String {
        format!("{} - {}", self.first.scenario, what)
    }

    /// One solid series per run: `value` of each record against time.
    fn per_run(&self, value: impl Fn(&crate::sim::runner::Record) -> Option<f64>) -> Vec<Series> {
        self.runs
            .iter()
            .map(|r| Series {
                label: label(r),
                color: color(r),
                dashed: false,
                points: time_series(r, &value),
            })
            .collect()
    }

    /// A panel of `series` against time.
    fn over_time(&self, what: &str, y_desc: &str, series: Vec<Series>) -> Panel {
        Panel {
            title: self.title(what),
            x_desc: T_DESC.to_owned(),
            y_desc: y_desc.to_owned(),
            series,
            ..Panel::default()
        }
    }

    /// Write `panels` to `name` in the figures' folder.
    fn write(&self, name: &str, size: (u32, u32), panels: &[Panel]) -> Result<PathBuf, PlotError> {
        let path = self.dir.join(name);
        write_png(&path, size, panels)?;
        Ok(path)
    }

    /// The UAVs' and the target's paths on the ground.
    fn trajectory(&self) -> Result<PathBuf, PlotError> {
        let path_of = |r: &Run, target: bool| -> Vec<Option<(f64, f64)>> {
            r.records
                .iter()
                .map(|x| {
                    let p = if target { x.truth.target_xy } else { x.truth.uav_xy };
                    Some((p[0], p[1]))
                })
                .collect()
        };
        let mut series: Vec<Series> = self
            .runs
            .iter()
            .map(|r| Series {
                label: format!("UAV ({})", label(r)),
                color: color(r),
                dashed: false,
                points: path_of(r, false),
            })
            .collect();
        series.push(Series {
            label: "target".to_owned(),
            color: BLACK,
            dashed: false,
            points: path_of(self.first, true),
        });
        let panel = Panel {
            title: self.title("trajectories"),
            x_desc: "x (east) [m]".to_owned(),
            y_desc: "y (north) [m]".to_owned(),
            series,
            equal_aspect: true,
            ..Panel::default()
        };
        self.write("trajectory.png", (900, 800), &[panel])
    }

    /// The horizontal range with R_M, the excursions shaded.
    fn range(&self) -> Result<PathBuf, PlotError> {
        let mut shades = Vec::new();
        for r in self.runs {
            for ex in excursions(&r.records, r.range_limit_m, r.frame_period_s) {
                shades.push((ex.start_s, ex.start_s + ex.duration_s, color(r)));
            }
        }
        let panel = Panel {
            hlines: vec![(self.first.range_limit_m, BLACK, "R_M".to_owned())],
            shades,
            ..self.over_time("horizontal range R", "R [m]", self.per_run(|x| Some(x.truth.range_m)))
        };
        self.write("range.png", (1000, 450), &[panel])
    }

    /// The yaw-rate command.
    fn yaw_rate(&self) -> Result<PathBuf, PlotError> {
        let series = self.per_run(|x| x.step.map(|s| s.command.yaw_rate));
        let panel = self.over_time("yaw-rate command u_psi", "u_psi [rad/s]", series);
        self.write("yaw_rate.png", (1000, 450), &[panel])
    }

    /// The ideal-state pixel (u2, v2) and the detected one (u1, v1); u
    /// solid, v dashed.
    fn pixels(&self) -> Result<PathBuf, PlotError> {
        let pix = |which: u8| -> Vec<Series> {
            let mut v = Vec::new();
            for r in self.runs {
                let get = |x: &crate::sim::runner::Record| match which {
                    2 => x.step.and_then(|s| s.ideal_pixel),
                    _ => x.pixel,
                };
                for (axis, dashed) in [("u", false), ("v", true)] {
                    v.push(Series {
                        label: format!("{axis}{which} ({})", label(r)),
                        color: color(r),
                        dashed,
                        points: time_series(r, |x| get(x).map(|p| if dashed { p.v } else { p.u })),
                    });
                }
            }
            v
        };
        let panels = [
            self.over_time("ideal-state pixel (u2, v2), controller's", "[px]", pix(2)),
            self.over_time("detected pixel (u1, v1)", "[px]", pix(1)),
        ];
        self.write("pixels.png", (1000, 800), &panels)
    }

    /// Pan and tilt.
    fn gimbal(&self) -> Result<PathBuf, PlotError> {
        let panels = [
            self.over_time("pan theta_p", "[rad]", self.per_run(|x| Some(x.truth.gimbal.pan))),
            self.over_time("tilt theta_t", "[rad]", self.per_run(|x| Some(x.truth.gimbal.tilt))),
        ];
        self.write("gimbal.png", (1000, 800), &panels)
    }

    /// The mode timeline (the runs side by side within each mode's row) and
    /// the switching counter n1.
    fn mode(&self) -> Result<PathBuf, PlotError> {
        let n = self.runs.len().max(1) as f64;
        let modes = self
            .runs
            .iter()
            .enumerate()
            .map(|(i, r)| Series {
                label: label(r),
                color: color(r),
                dashed: false,
                points: time_series(r, |x| x.step.map(|s| mode_index(s.mode) + 0.3 * (i as f64 / n - 0.5))),
            })
            .collect();
        let panels = [
            Panel {
                y_range: Some((-0.5, MODES.len() as f64 - 0.5)),
                mode_axis: true,
                scatter: true,
                ..self.over_time("mode", "", modes)
            },
            Panel {
                thin: true,
                ..self.over_time(
                    "switching counter n1",
                    "n1",
                    self.per_run(|x| x.step.and_then(|s| s.n1).map(f64::from)),
                )
            },
        ];
        self.write("mode.png", (1000, 800), &panels)
    }

    /// The target's velocity: estimated (with its 1-sigma band, dashed)
    /// against the truth, for the runs with an estimator (proposed+est);
    /// `None` when no run has one.
    fn velocity(&self) -> Result<Option<PathBuf>, PlotError> {
        let with_est: Vec<&&Run> = self
            .runs
            .iter()
            .filter(|r| r.records.iter().any(|x| x.estimate.is_some()))
            .collect();
        if with_est.is_empty() {
            return Ok(None);
        }
        let axis = |k: usize, name: &str| -> Panel {
            let mut series = vec![Series {
                label: format!("true v_{name}"),
                color: BLACK,
                dashed: false,
                points: time_series(self.first, |x| Some(crate::sim::metrics::true_target_velocity(x)[k])),
            }];
            for r in &with_est {
                let est = |x: &crate::sim::runner::Record| x.estimate.map(|e| (e.velocity[k], e.velocity_std()[k]));
                series.push(Series {
                    label: format!("estimated v_{name} ({})", label(r)),
                    color: color(r),
                    dashed: false,
                    points: time_series(r, |x| est(x).map(|e| e.0)),
                });
                for (sign, tag) in [(1.0, "+1 sigma"), (-1.0, "-1 sigma")] {
                    series.push(Series {
                        label: format!("{tag} ({})", label(r)),
                        color: color(r),
                        dashed: true,
                        points: time_series(r, |x| est(x).map(|e| e.0 + sign * e.1)),
                    });
                }
            }
            Panel {
                // The filter's start (8 m/s sigma) would flatten the rest.
                y_range: Some((-16.0, 16.0)),
                ..self.over_time(
                    &format!("target velocity, {name} component: estimate vs truth"),
                    &format!("v_{name} [m/s]"),
                    series,
                )
            }
        };
        self.write("velocity.png", (1000, 800), &[axis(0, "east"), axis(1, "north")])
            .map(Some)
    }
}
