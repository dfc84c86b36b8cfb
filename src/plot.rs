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
        let root = BitMapBackend::new(tmp, (900, 800)).into_drawing_area();
        root.fill(&WHITE).map_err(|e| draw_err(path, e))?;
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
            .draw_series(pts.map(|s| Pixel::new((s[0], s[1]), heading_colour(s[2]))))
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
        root.present().map_err(|e| draw_err(path, e))
    })
}

/// Grouped bar chart: one group per level (`levels` labels), one bar per series.
pub fn bars(
    path: &Path,
    title: &str,
    y_label: &str,
    levels: &[usize],
    series: &[(String, Vec<f64>)],
) -> Result<()> {
    render(path, |tmp| {
        let root = BitMapBackend::new(tmp, (1100, 600)).into_drawing_area();
        root.fill(&WHITE).map_err(|e| draw_err(path, e))?;
        let groups = levels.len().max(1) as f64;
        let mut chart = ChartBuilder::on(&root)
            .caption(title, ("sans-serif", 24))
            .margin(12)
            .x_label_area_size(40)
            .y_label_area_size(55)
            .build_cartesian_2d(-0.5..groups - 0.5, 0.0..1.05)
            .map_err(|e| draw_err(path, e))?;
        let labels = levels.to_vec();
        chart
            .configure_mesh()
            .x_desc("level set")
            .y_desc(y_label)
            .x_labels(levels.len().min(25))
            .x_label_formatter(&|x| {
                let i = x.round().max(0.0) as usize;
                labels.get(i).map(|l| l.to_string()).unwrap_or_default()
            })
            .draw()
            .map_err(|e| draw_err(path, e))?;
        let ns = series.len().max(1) as f64;
        let width = 0.8 / ns;
        for (si, (name, values)) in series.iter().enumerate() {
            let colour = PALETTE[si % PALETTE.len()];
            chart
                .draw_series(values.iter().enumerate().map(|(g, &v)| {
                    let x0 = g as f64 - 0.4 + si as f64 * width;
                    Rectangle::new(
                        [(x0, 0.0), (x0 + width, v.clamp(0.0, 1.05))],
                        colour.filled(),
                    )
                }))
                .map_err(|e| draw_err(path, e))?
                .label(name.clone())
                .legend(move |(x, y)| {
                    Rectangle::new([(x, y - 5), (x + 10, y + 5)], colour.filled())
                });
        }
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .position(SeriesLabelPosition::LowerRight)
            .draw()
            .map_err(|e| draw_err(path, e))?;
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
    if !paths.is_empty() {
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

/// One or more closed-loop paths over a scenario's obstacles, optionally with the last tick's
/// sampled trajectories (grey) and a goal marker.
pub fn episodes(
    path: &Path,
    title: &str,
    scenario: &crate::scenario::Scenario,
    paths: &[(String, Vec<State>)],
    samples: &[Vec<(f64, f64)>],
) -> Result<()> {
    render(path, |tmp| {
        let root = BitMapBackend::new(tmp, episode_size(scenario, 1000)).into_drawing_area();
        let views: Vec<(String, &[State])> = paths
            .iter()
            .map(|(n, p)| (n.clone(), p.as_slice()))
            .collect();
        draw_episode(&root, path, title, scenario, &views, samples)
    })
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
    fn rejects_non_png() {
        let t = Trajectories::zeros(1, 1);
        assert!(samples(Path::new("x.jpg"), "t", &[], &t, 1).is_err());
    }
}
