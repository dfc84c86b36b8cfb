//! PNG figures drawn with plotters and an embedded DejaVu Sans font, so rendering needs no system
//! fonts (a bare CI machine has none).
//!
//! - [`samples`]: the paper's Fig. 1 view: the reachable area (all level-set cells, grey), the
//!   visited area (sampled states), heading as colour.
//! - [`bars`]: grouped bars per level (uniformity per sampler, the paper's Fig. 4).

use crate::dynamics::State;
use crate::error::{Error, Result};
use crate::sampler::Trajectories;
use plotters::prelude::*;
use std::path::Path;
use std::sync::Once;

static FONT: Once = Once::new();

fn register_font() {
    FONT.call_once(|| {
        let bytes: &'static [u8] = include_bytes!("../assets/DejaVuSans.ttf");
        // The font is a compile-time constant known to parse; failure would be a build defect.
        let _ = plotters::style::register_font("sans-serif", FontStyle::Normal, bytes);
    });
}

fn draw_err(path: &Path, e: impl std::fmt::Display) -> Error {
    Error::Input(format!("cannot draw {}: {e}", path.display()))
}

/// Error unless `path` ends in `.ext`; `what` names the output in the message.
fn check_extension(path: &Path, ext: &str, what: &str) -> Result<()> {
    if path.extension().and_then(|e| e.to_str()) != Some(ext) {
        return Err(Error::Input(format!(
            "{what} {} must end in .{ext}",
            path.display()
        )));
    }
    Ok(())
}

/// Render a PNG to a temporary sibling, then rename, so a failed plot leaves no partial file.
fn render(path: &Path, f: impl FnOnce(&Path) -> Result<()>) -> Result<()> {
    render_as(path, "png", "plot output", f)
}

/// [`render`] for any file type the bitmap backend writes (chosen by `ext`, which the
/// temporary name keeps).
fn render_as(
    path: &Path,
    ext: &str,
    what: &str,
    f: impl FnOnce(&Path) -> Result<()>,
) -> Result<()> {
    check_extension(path, ext, what)?;
    register_font();
    let dir = path.parent().filter(|d| !d.as_os_str().is_empty());
    if let Some(d) = dir {
        std::fs::create_dir_all(d).map_err(|e| Error::io(d, e))?;
    }
    let tmp = path.with_extension(format!("{}.tmp.{ext}", std::process::id()));
    let r = f(&tmp).and_then(|_| std::fs::rename(&tmp, path).map_err(|e| Error::io(path, e)));
    if r.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    r
}

/// Colour of a heading: hue around the circle.
fn heading_colour(h: f64) -> RGBColor {
    let hue = (h.rem_euclid(2.0 * std::f64::consts::PI)) / (2.0 * std::f64::consts::PI);
    let (r, g, b) = hsl_to_rgb(hue, 0.85, 0.45);
    RGBColor(r, g, b)
}

fn hsl_to_rgb(h: f64, s: f64, l: f64) -> (u8, u8, u8) {
    let c = (1.0 - (2.0 * l - 1.0).abs()) * s;
    let hp = h * 6.0;
    let x = c * (1.0 - (hp % 2.0 - 1.0).abs());
    let (r, g, b) = match hp as u32 {
        0 => (c, x, 0.0),
        1 => (x, c, 0.0),
        2 => (0.0, c, x),
        3 => (0.0, x, c),
        4 => (x, 0.0, c),
        _ => (c, 0.0, x),
    };
    let m = l - c / 2.0;
    let f = |v: f64| ((v + m) * 255.0).round().clamp(0.0, 255.0) as u8;
    (f(r), f(g), f(b))
}

/// Fig. 1 view: reachable cell centres (`reachable`, grey) and the states of up to
/// `max_trajectories` trajectories coloured by heading.
pub fn samples(
    path: &Path,
    title: &str,
    reachable: &[State],
    trajs: &Trajectories,
    max_trajectories: usize,
) -> Result<()> {
    render(path, |tmp| {
        let full = BitMapBackend::new(tmp, (900, 860)).into_drawing_area();
        full.fill(&WHITE).map_err(|e| draw_err(path, e))?;
        let (root, key) = full.split_vertically(800);
        heading_key(&key).map_err(|e| draw_err(path, e))?;
        let shown = trajs.n.min(max_trajectories);
        let pts = (0..shown).flat_map(|i| trajs.states_of(i).iter().copied());
        let all: Vec<State> = reachable.iter().copied().chain(pts.clone()).collect();
        let (mut x0, mut x1, mut y0, mut y1) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
        for s in &all {
            x0 = x0.min(s[0]);
            x1 = x1.max(s[0]);
            y0 = y0.min(s[1]);
            y1 = y1.max(s[1]);
        }
        if all.is_empty() {
            (x0, x1, y0, y1) = (-1.0, 1.0, -1.0, 1.0);
        }
        let pad = 0.05 * (x1 - x0).max(y1 - y0).max(1e-3);
        let mut chart = ChartBuilder::on(&root)
            .caption(title, ("sans-serif", 24))
            .margin(12)
            .x_label_area_size(40)
            .y_label_area_size(50)
            .build_cartesian_2d((x0 - pad)..(x1 + pad), (y0 - pad)..(y1 + pad))
            .map_err(|e| draw_err(path, e))?;
        chart
            .configure_mesh()
            .x_desc("x [m]")
            .y_desc("y [m]")
            .light_line_style(WHITE)
            .draw()
            .map_err(|e| draw_err(path, e))?;
        let grey = RGBColor(205, 205, 205);
        chart
            .draw_series(
                reachable
                    .iter()
                    .map(|s| Circle::new((s[0], s[1]), 2, grey.filled())),
            )
            .map_err(|e| draw_err(path, e))?
            .label("reachable area (level-set cells)")
            .legend(move |(x, y)| Circle::new((x, y), 4, grey.filled()));
        chart
            // 1-px discs, not single pixels: a flow sampler's states sit on cell centres, and
            // one pixel per centre would be invisible.
            .draw_series(pts.map(|s| Circle::new((s[0], s[1]), 1, heading_colour(s[2]).filled())))
            .map_err(|e| draw_err(path, e))?
            .label(format!("{shown} sampled trajectories (colour = heading)"))
            .legend(|(x, y)| Circle::new((x, y), 4, heading_colour(0.5).filled()));
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .position(SeriesLabelPosition::UpperLeft)
            .draw()
            .map_err(|e| draw_err(path, e))?;
        full.present().map_err(|e| draw_err(path, e))
    })
}

/// The heading colour key under a Fig. 1 view: a strip of [`heading_colour`] from -180 to 180
/// degrees, labelled.
fn heading_key<DB: DrawingBackend>(
    area: &DrawingArea<DB, plotters::coord::Shift>,
) -> std::result::Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
    let (w, _) = area.dim_in_pixel();
    let (x0, x1, y0, y1) = (120, w as i32 - 120, 12, 30);
    let n = 72;
    let step = (x1 - x0) as f64 / n as f64;
    for i in 0..n {
        let h = -std::f64::consts::PI + (i as f64 + 0.5) * 2.0 * std::f64::consts::PI / n as f64;
        let a = x0 + (i as f64 * step) as i32;
        let b = x0 + ((i + 1) as f64 * step).ceil() as i32;
        area.draw(&Rectangle::new(
            [(a, y0), (b, y1)],
            heading_colour(h).filled(),
        ))?;
    }
    let font = ("sans-serif", 14).into_font();
    area.draw(&Text::new("heading", (20, y0 + 2), font.clone()))?;
    for (deg, frac) in [(-180, 0.0), (-90, 0.25), (0, 0.5), (90, 0.75), (180, 1.0)] {
        let x = x0 + ((x1 - x0) as f64 * frac) as i32;
        area.draw(&Text::new(
            format!("{deg}\u{b0}"),
            (x - 12, y1 + 4),
            font.clone(),
        ))?;
    }
    Ok(())
}

/// The fixed colour of a sampler or method family, so that one sampler has the same colour in
/// every figure; names outside the known set get a palette colour from a hash of the name.
pub fn sampler_colour(name: &str) -> RGBColor {
    let known = [
        "neural",
        "neural-graph",
        "flow",
        "flow-balanced",
        "flow-balanced-continuous",
        "uniform",
        "mppi_sigma0.05",
        "mppi_sigma0.10",
        "log_mppi",
    ];
    match known.iter().position(|k| *k == name) {
        Some(i) => PALETTE[i],
        None => {
            // FNV-1a of the name: stable across runs and platforms.
            let h = name.bytes().fold(0xcbf2_9ce4_8422_2325u64, |h, b| {
                (h ^ b as u64).wrapping_mul(0x0100_0000_01b3)
            });
            PALETTE[known.len() + (h % (PALETTE.len() - known.len()) as u64) as usize]
        }
    }
}

/// The y range of a bar chart: from a little below the smallest value (rounded down to 0.05)
/// to just above 1. The lowest 5 % of the bars (the first levels, where every sampler is far
/// below the rest) are left out of the floor so the axis shows the 0.90-0.97 differences of
/// the others; [`bars`] lists the bars it cuts off.
fn bar_range(series: &[(String, Vec<f64>)]) -> (f64, f64) {
    let mut finite: Vec<f64> = series
        .iter()
        .flat_map(|(_, v)| v.iter().copied())
        .filter(|v| v.is_finite())
        .collect();
    if finite.is_empty() {
        return (0.0, 1.05);
    }
    finite.sort_by(f64::total_cmp);
    let lo = finite[finite.len() / 20];
    let hi = finite[finite.len() - 1];
    let floor = (((lo - 0.02) * 20.0).floor() / 20.0).clamp(0.0, 0.95);
    (floor, hi.max(1.0) + 0.01)
}

/// Grouped bar chart: one group per level (`levels` labels), one bar per series, each series
/// in its [`sampler_colour`]. The y axis starts a little below the smallest value but for the
/// lowest 5 % of bars ([`bar_range`]; those are drawn to the axis and listed with their values
/// under the legend), and the legend sits to the right of the plot, where it hides no bar.
pub fn bars(
    path: &Path,
    title: &str,
    y_label: &str,
    levels: &[usize],
    series: &[(String, Vec<f64>)],
) -> Result<()> {
    render(path, |tmp| {
        let root = BitMapBackend::new(tmp, (1400, 600)).into_drawing_area();
        root.fill(&WHITE).map_err(|e| draw_err(path, e))?;
        let (plot_area, legend_area) = root.split_horizontally(1060);
        let groups = levels.len().max(1) as f64;
        let (y0, y1) = bar_range(series);
        let mut chart = ChartBuilder::on(&plot_area)
            .caption(title, ("sans-serif", 24))
            .margin(12)
            .x_label_area_size(40)
            .y_label_area_size(60)
            .build_cartesian_2d(-0.5..groups - 0.5, y0..y1)
            .map_err(|e| draw_err(path, e))?;
        let labels = levels.to_vec();
        chart
            .configure_mesh()
            .x_desc("level set")
            .y_desc(y_label)
            .x_labels(levels.len().min(25))
            .y_labels(12)
            .y_label_formatter(&|v| format!("{v:.2}"))
            .x_label_formatter(&|x| {
                let i = x.round().max(0.0) as usize;
                labels.get(i).map(|l| l.to_string()).unwrap_or_default()
            })
            .draw()
            .map_err(|e| draw_err(path, e))?;
        let ns = series.len().max(1) as f64;
        let width = 0.8 / ns;
        for (si, (name, values)) in series.iter().enumerate() {
            let colour = sampler_colour(name);
            chart
                .draw_series(values.iter().enumerate().map(|(g, &v)| {
                    let x0 = g as f64 - 0.4 + si as f64 * width;
                    let top = if v.is_finite() { v.clamp(y0, y1) } else { y0 };
                    Rectangle::new([(x0, y0), (x0 + width, top)], colour.filled())
                }))
                .map_err(|e| draw_err(path, e))?;
        }
        let font = ("sans-serif", 14).into_font();
        let mut cut = Vec::new();
        for (si, (name, values)) in series.iter().enumerate() {
            for (g, &v) in values.iter().enumerate() {
                if v.is_finite() && v < y0 {
                    let level = levels.get(g).copied().unwrap_or(g);
                    cut.push(format!("L{level} {name} {v:.3}"));
                }
            }
            let colour = sampler_colour(name);
            let y = 60 + 26 * si as i32;
            legend_area
                .draw(&Rectangle::new([(8, y - 7), (24, y + 7)], colour.filled()))
                .map_err(|e| draw_err(path, e))?;
            let finite: Vec<f64> = values.iter().copied().filter(|v| v.is_finite()).collect();
            let mean = finite.iter().sum::<f64>() / finite.len().max(1) as f64;
            legend_area
                .draw(&Text::new(
                    format!("{name} (mean {mean:.3})"),
                    (30, y - 8),
                    font.clone(),
                ))
                .map_err(|e| draw_err(path, e))?;
        }
        if !cut.is_empty() {
            let y = 80 + 26 * series.len() as i32;
            let head = format!("below the axis ({y0:.2}):");
            let more = cut.len().saturating_sub(12);
            let lines = std::iter::once(head)
                .chain(cut.into_iter().take(12))
                .chain((more > 0).then(|| format!("and {more} more")));
            for (i, line) in lines.enumerate() {
                legend_area
                    .draw(&Text::new(line, (8, y + 18 * i as i32), font.clone()))
                    .map_err(|e| draw_err(path, e))?;
            }
        }
        root.present().map_err(|e| draw_err(path, e))
    })
}

/// Twenty distinguishable line colours (matplotlib's tab20 order: ten hues, then their light
/// variants), so figures with many methods do not repeat a colour.
const PALETTE: [RGBColor; 20] = [
    RGBColor(31, 119, 180),
    RGBColor(214, 39, 40),
    RGBColor(44, 160, 44),
    RGBColor(255, 127, 14),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
    RGBColor(127, 127, 127),
    RGBColor(188, 189, 34),
    RGBColor(23, 190, 207),
    RGBColor(174, 199, 232),
    RGBColor(255, 152, 150),
    RGBColor(152, 223, 138),
    RGBColor(255, 187, 120),
    RGBColor(197, 176, 213),
    RGBColor(196, 156, 148),
    RGBColor(247, 182, 210),
    RGBColor(199, 199, 199),
    RGBColor(219, 219, 141),
    RGBColor(158, 218, 229),
];

/// Pixel size of an episode figure for `scenario` at `width` px.
fn episode_size(scenario: &crate::scenario::Scenario, width: u32) -> (u32, u32) {
    let [x0, y0, x1, y1] = scenario.extent;
    let aspect = ((y1 - y0) / (x1 - x0)).clamp(0.25, 4.0);
    let h = ((width as f64 * aspect) as u32 + 80).clamp(300, 1400);
    (width, h)
}

/// Draw one episode view (obstacles, grey samples, coloured paths, goal) on any backend: the
/// PNG of [`episodes`] and every frame of [`episode_gif`].
fn draw_episode<DB: DrawingBackend>(
    root: &DrawingArea<DB, plotters::coord::Shift>,
    path: &Path,
    title: &str,
    scenario: &crate::scenario::Scenario,
    paths: &[(String, &[State])],
    samples: &[Vec<(f64, f64)>],
    overlay: &Overlay,
) -> Result<()> {
    let [x0, y0, x1, y1] = scenario.extent;
    let (w, _) = root.dim_in_pixel();
    root.fill(&WHITE).map_err(|e| draw_err(path, e))?;
    let mut chart = ChartBuilder::on(root)
        .caption(title, ("sans-serif", if w >= 800 { 22 } else { 16 }))
        .margin(12)
        .x_label_area_size(35)
        .y_label_area_size(45)
        .build_cartesian_2d(x0..x1, y0..y1)
        .map_err(|e| draw_err(path, e))?;
    chart
        .configure_mesh()
        .x_desc("x [m]")
        .y_desc("y [m]")
        .light_line_style(WHITE)
        .draw()
        .map_err(|e| draw_err(path, e))?;
    let grey = RGBColor(190, 190, 190);
    for s in samples {
        chart
            .draw_series(LineSeries::new(s.iter().copied(), grey.mix(0.3)))
            .map_err(|e| draw_err(path, e))?;
    }
    let obstacle = RGBColor(60, 60, 60);
    chart
        .draw_series(scenario.circles.iter().map(|c| {
            let px = chart_radius_px(c.r, x1 - x0, w);
            Circle::new((c.x, c.y), px, obstacle.filled())
        }))
        .map_err(|e| draw_err(path, e))?;
    // The sensing window of the tick drawn (the local costmap's square), in blue.
    if let Some([wx0, wy0, wx1, wy1]) = overlay.window {
        let blue = RGBColor(40, 90, 200);
        chart
            .draw_series(std::iter::once(PathElement::new(
                vec![(wx0, wy0), (wx1, wy0), (wx1, wy1), (wx0, wy1), (wx0, wy0)],
                blue.stroke_width(1),
            )))
            .map_err(|e| draw_err(path, e))?
            .label("sensing window")
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 16, y)], blue));
    }
    // The nominal the controller chose at that tick (CU variants: the best bank candidate).
    if overlay.nominal.len() > 1 {
        chart
            .draw_series(LineSeries::new(
                overlay.nominal.iter().copied(),
                BLACK.stroke_width(3),
            ))
            .map_err(|e| draw_err(path, e))?
            .label("chosen nominal")
            .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 16, y)], BLACK.stroke_width(3)));
    }
    for (i, (name, p)) in paths.iter().enumerate() {
        let colour = PALETTE[i % PALETTE.len()];
        chart
            .draw_series(LineSeries::new(
                p.iter().map(|s| (s[0], s[1])),
                colour.stroke_width(2),
            ))
            .map_err(|e| draw_err(path, e))?
            .label(name.clone())
            .legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 16, y)], colour.stroke_width(2))
            });
        if let Some(last) = p.last() {
            chart
                .draw_series(std::iter::once(Circle::new(
                    (last[0], last[1]),
                    3,
                    colour.filled(),
                )))
                .map_err(|e| draw_err(path, e))?;
        }
    }
    let g = scenario.goal;
    chart
        .draw_series(std::iter::once(Cross::new(
            (g[0], g[1]),
            8,
            BLACK.stroke_width(2),
        )))
        .map_err(|e| draw_err(path, e))?;
    // The goal heading (an arrow of 0.5 m) when the task has one, and the success radius.
    if scenario.heading_tolerance_deg.is_some() {
        let tip = (g[0] + 0.5 * g[2].cos(), g[1] + 0.5 * g[2].sin());
        let wing = |side: f64| {
            let a = g[2] + std::f64::consts::PI + side * 0.45;
            (tip.0 + 0.15 * a.cos(), tip.1 + 0.15 * a.sin())
        };
        chart
            .draw_series(std::iter::once(PathElement::new(
                vec![(g[0], g[1]), tip, wing(1.0), tip, wing(-1.0)],
                BLACK.stroke_width(2),
            )))
            .map_err(|e| draw_err(path, e))?;
    }
    let ring: Vec<(f64, f64)> = (0..=48)
        .map(|i| {
            let a = i as f64 * std::f64::consts::TAU / 48.0;
            let r = scenario.goal_tolerance;
            (g[0] + r * a.cos(), g[1] + r * a.sin())
        })
        .collect();
    chart
        .draw_series(std::iter::once(PathElement::new(ring, BLACK.mix(0.5))))
        .map_err(|e| draw_err(path, e))?;
    // The car's footprint at the start (black) and at each path's last pose (its colour).
    let footprint = crate::sim::Footprint::default();
    chart
        .draw_series(std::iter::once(PathElement::new(
            footprint_outline(&footprint, &scenario.start),
            BLACK.stroke_width(2),
        )))
        .map_err(|e| draw_err(path, e))?;
    for (i, (_, p)) in paths.iter().enumerate() {
        if let Some(last) = p.last() {
            chart
                .draw_series(std::iter::once(PathElement::new(
                    footprint_outline(&footprint, last),
                    PALETTE[i % PALETTE.len()].stroke_width(1),
                )))
                .map_err(|e| draw_err(path, e))?;
        }
    }
    if !paths.is_empty() || overlay.window.is_some() || overlay.nominal.len() > 1 {
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .position(SeriesLabelPosition::UpperRight)
            .draw()
            .map_err(|e| draw_err(path, e))?;
    }
    root.present().map_err(|e| draw_err(path, e))
}

/// The closed outline of `footprint` at `pose` (world frame, five corners, the first repeated).
fn footprint_outline(footprint: &crate::sim::Footprint, pose: &State) -> Vec<(f64, f64)> {
    let (sin, cos) = pose[2].sin_cos();
    let (hl, hw) = (footprint.length / 2.0, footprint.width / 2.0);
    [(hl, hw), (-hl, hw), (-hl, -hw), (hl, -hw), (hl, hw)]
        .iter()
        .map(|&(dx, dy)| {
            let dx = dx + footprint.center_offset;
            (pose[0] + dx * cos - dy * sin, pose[1] + dx * sin + dy * cos)
        })
        .collect()
}

/// One panel per path, on a grid of panels, each titled with its path's name, so that many
/// methods' paths do not hide one another (the C2C figures).
pub fn episode_panels(
    path: &Path,
    title: &str,
    scenario: &crate::scenario::Scenario,
    paths: &[(String, Vec<State>)],
) -> Result<()> {
    if paths.is_empty() {
        return episodes(path, title, scenario, paths, &[]);
    }
    let cols = (paths.len() as f64).sqrt().ceil() as usize;
    let rows = paths.len().div_ceil(cols);
    let (pw, ph) = episode_size(scenario, 420);
    render(path, |tmp| {
        let size = (
            (pw as usize * cols) as u32,
            (ph as usize * rows + 40) as u32,
        );
        let root = BitMapBackend::new(tmp, size).into_drawing_area();
        root.fill(&WHITE).map_err(|e| draw_err(path, e))?;
        let (head, body) = root.split_vertically(40);
        head.titled(title, ("sans-serif", 24))
            .map_err(|e| draw_err(path, e))?;
        for (panel, (name, p)) in body.split_evenly((rows, cols)).iter().zip(paths) {
            draw_episode(
                panel,
                path,
                name,
                scenario,
                &[(name.clone(), p.as_slice())],
                &[],
                &Overlay::default(),
            )?;
        }
        root.present().map_err(|e| draw_err(path, e))
    })
}

/// One or more closed-loop paths over a scenario's obstacles, optionally with the last tick's
/// sampled trajectories (grey) and a goal marker.
pub fn episodes(
    path: &Path,
    title: &str,
    scenario: &crate::scenario::Scenario,
    paths: &[(String, Vec<State>)],
    samples: &[Vec<(f64, f64)>],
) -> Result<()> {
    episodes_with(path, title, scenario, paths, samples, &Overlay::default())
}

/// [`episodes`] with one tick's sensing window and chosen nominal drawn over it.
pub fn episodes_with(
    path: &Path,
    title: &str,
    scenario: &crate::scenario::Scenario,
    paths: &[(String, Vec<State>)],
    samples: &[Vec<(f64, f64)>],
    overlay: &Overlay,
) -> Result<()> {
    render(path, |tmp| {
        let root = BitMapBackend::new(tmp, episode_size(scenario, 1000)).into_drawing_area();
        let views: Vec<(String, &[State])> = paths
            .iter()
            .map(|(n, p)| (n.clone(), p.as_slice()))
            .collect();
        draw_episode(&root, path, title, scenario, &views, samples, overlay)
    })
}

/// What an episode picture shows of one control tick besides the samples: the sensing window
/// (the local costmap's extent `[x0, y0, x1, y1]`, m) and the nominal the controller chose
/// (x, y points; empty when it has none to show).
#[derive(Debug, Clone, Default)]
pub struct Overlay {
    /// The sensing window of the tick.
    pub window: Option<[f64; 4]>,
    /// The chosen nominal's path.
    pub nominal: Vec<(f64, f64)>,
}

/// One frame of an episode animation: the tick, how much of the path has been driven, and the
/// controller's sampled trajectories at that tick.
#[derive(Debug, Clone, Default)]
pub struct Frame {
    /// Simulated time of the frame (s).
    pub time: f64,
    /// Number of recorded path states driven by then.
    pub path_len: usize,
    /// Sampled trajectories (x, y) at that tick.
    pub samples: Vec<Vec<(f64, f64)>>,
    /// The tick's sensing window and chosen nominal.
    pub overlay: Overlay,
}

/// Error unless `path` names a `.gif` file (checked before an episode runs, so a bad name
/// costs nothing).
pub fn check_gif_path(path: &Path) -> Result<()> {
    check_extension(path, "gif", "animation output")
}

/// An animated GIF of one episode: the path growing frame by frame with that tick's samples,
/// `delay_ms` between frames. Written to a temporary sibling and renamed, like the PNGs.
pub fn episode_gif(
    path: &Path,
    title: &str,
    scenario: &crate::scenario::Scenario,
    name: &str,
    driven: &[State],
    frames: &[Frame],
    delay_ms: u32,
) -> Result<()> {
    if frames.is_empty() {
        return Err(Error::Input("an animation needs at least one frame".into()));
    }
    render_as(path, "gif", "animation output", |tmp| {
        let root = BitMapBackend::gif(tmp, episode_size(scenario, 560), delay_ms)
            .map_err(|e| draw_err(path, e))?
            .into_drawing_area();
        for f in frames {
            let driven = &driven[..f.path_len.min(driven.len())];
            let caption = format!("{title}  t = {:.1} s", f.time);
            draw_episode(
                &root,
                path,
                &caption,
                scenario,
                &[(name.to_string(), driven)],
                &f.samples,
                &f.overlay,
            )?;
        }
        Ok(())
    })
}

/// Pixel radius of a world-frame radius `r` on a chart `span` metres wide and `width` px wide.
fn chart_radius_px(r: f64, span: f64, width: u32) -> i32 {
    ((r / span) * (width as f64 - 70.0)).round().max(1.0) as i32
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn heading_colours_are_distinct() {
        assert_ne!(heading_colour(0.0), heading_colour(std::f64::consts::PI));
        assert_eq!(hsl_to_rgb(0.0, 0.0, 1.0), (255, 255, 255));
    }

    #[test]
    fn sampler_colours_are_fixed_and_distinct() {
        let names = ["neural", "flow", "flow-balanced", "uniform", "mppi"];
        for (i, a) in names.iter().enumerate() {
            assert_eq!(sampler_colour(a), sampler_colour(a));
            for b in &names[i + 1..] {
                assert_ne!(sampler_colour(a), sampler_colour(b), "{a} / {b}");
            }
        }
    }

    #[test]
    fn the_bar_axis_ignores_the_lowest_bars_and_shows_small_differences() {
        // 20 levels: the first far below, the rest 0.90-0.97.
        let mut v: Vec<f64> = (0..20).map(|i| 0.90 + 0.07 * i as f64 / 19.0).collect();
        v[0] = 0.39;
        let series = vec![
            ("neural".to_string(), v.clone()),
            ("uniform".to_string(), v),
        ];
        let (lo, hi) = bar_range(&series);
        assert!((0.80..=0.88).contains(&lo), "{lo}");
        assert!(hi > 1.0 && hi < 1.05);
        let (lo, _) = bar_range(&[("x".to_string(), vec![f64::NAN])]);
        assert_eq!(lo, 0.0);
        let dir = tempfile::tempdir().unwrap();
        let levels: Vec<usize> = (1..=20).collect();
        bars(&dir.path().join("b.png"), "t", "y", &levels, &series).unwrap();
        assert!(dir.path().join("b.png").exists());
    }

    #[test]
    fn rejects_non_png() {
        let t = Trajectories::zeros(1, 1);
        assert!(samples(Path::new("x.jpg"), "t", &[], &t, 1).is_err());
    }
}
