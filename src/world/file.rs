//! User worlds from files: a CSV of circles, or a ROS `map_server` map (YAML + PGM).
//!
//! [`World::load`] picks the format from the extension:
//!
//! - `.csv`: one circle per row, `x,y,r` in metres (the header `x,y,r` is optional, `#` starts
//!   a comment line). At most [`MAX_CIRCLES`] circles.
//! - `.yaml` / `.yml`: a `map_server` map description (`image`, `resolution`,
//!   `origin: [x, y, yaw]`, `negate`, `occupied_thresh`, `free_thresh`, optional `mode`)
//!   naming a PGM image (binary P5 or ASCII P2, 8-bit) relative to the YAML's folder. Pixels
//!   are classified exactly as Nav2's `map_io` does (see [`MapMode`]); image row 0 is the top
//!   of the map, so rows are flipped into [`OccupancyGrid`]'s row = y order. At most
//!   [`MAX_MAP_CELLS`] pixels. A non-zero origin yaw is rejected.
//!
//! The YAML is parsed by hand: a map description has seven flat keys, and a full YAML crate
//! would be the crate's largest parser dependency for them. Quoted strings, `#` comments,
//! flow (`[a, b, c]`) and block (`- a`) sequences are understood; other keys are ignored, as
//! `map_server` ignores them.

use super::{Circle, Costmap, InflationParams, OccupancyGrid, OutsidePolicy, RectFootprint};
use crate::error::{Error, Result};
use serde::{Deserialize, Serialize};
use std::io::Read;
use std::path::Path;

/// Most circles a CSV world may hold.
pub const MAX_CIRCLES: usize = 100_000;
/// Most pixels a map image may hold (10 000 x 10 000).
pub const MAX_MAP_CELLS: usize = 100_000_000;
/// Most cells of a local costmap window, margins included (4000 x 4000: the distance
/// transform needs two f64 buffers per cell).
pub const MAX_WINDOW_CELLS: usize = 16_000_000;
/// Largest CSV file read (16 MiB: 100 000 rows of 160 characters).
const MAX_CSV_BYTES: u64 = 16 << 20;
/// Largest map YAML read.
const MAX_YAML_BYTES: u64 = 64 << 10;
/// Largest PGM read: every pixel as a 3-digit ASCII value plus a separator, and a header.
const MAX_PGM_BYTES: u64 = 4 * MAX_MAP_CELLS as u64 + (1 << 20);

/// How a `map_server` image's pixels become cell values (the YAML's `mode`).
///
/// With `shade = value / maxval` and `occ = 1 - shade` (`shade` if `negate`):
/// - trinary: occupied (100) if `occ > occupied_thresh`, free (0) if `occ < free_thresh`, else
///   unknown (-1);
/// - scale: as trinary, but between the thresholds
///   `rint(100 (occ - free_thresh) / (occupied_thresh - free_thresh))` (PGM has no alpha, so no
///   pixel is transparent-unknown);
/// - raw: `round(255 shade)` if it lies in 0..=100, else unknown (`negate` is ignored).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum MapMode {
    /// Occupied / free / unknown by the two thresholds (the default).
    #[default]
    Trinary,
    /// Thresholds, with a linear 0..100 ramp between them.
    Scale,
    /// Pixel values are the cell values.
    Raw,
}

/// How a loaded map's cell values become a boolean grid, and what lies beyond its edges.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct MapOptions {
    /// Whether unknown cells (value -1) count as occupied. Default `true`: a car should not
    /// drive into unmapped space, and the released CU-MPPI code maps unknown to 100. (Nav2's
    /// static layer differs: with `track_unknown_space: false` it makes unknown cells free, with
    /// `true` it keeps them as "no information", which its planners may cross.)
    pub unknown_occupied: bool,
    /// Cells whose value (0..=100) reaches this are occupied. Default 100, Nav2's
    /// `lethal_cost_threshold`: in scale mode the ramp between the thresholds is not an
    /// obstacle.
    pub lethal_threshold: u8,
    /// Space beyond the image's edges. Default [`OutsidePolicy::Lethal`] (the map's border is a
    /// wall, as unknown space is by default).
    pub outside: OutsidePolicy,
}

impl Default for MapOptions {
    fn default() -> Self {
        Self {
            unknown_occupied: true,
            lethal_threshold: 100,
            outside: OutsidePolicy::Lethal,
        }
    }
}

impl MapOptions {
    /// Check the threshold lies in 1..=100 and the outside policy is valid.
    pub fn validate(&self) -> Result<()> {
        if !(1..=100).contains(&self.lethal_threshold) {
            return Err(Error::config(
                "map.lethal_threshold",
                format!("must lie in 1..=100, got {}", self.lethal_threshold),
            ));
        }
        self.outside.validate()
    }
}

/// An occupancy-grid world: the map and the policy for space beyond its edges.
#[derive(Debug, Clone, PartialEq)]
pub struct GridMap {
    /// The map (row = y index, row 0 at the bottom).
    pub grid: OccupancyGrid,
    /// Space beyond the grid's edges: [`OutsidePolicy::Lethal`] makes it an obstacle (in the
    /// costmap and for collisions); otherwise it is free space that costs
    /// [`OutsidePolicy::cost`] in the costmap.
    pub outside: OutsidePolicy,
}

impl GridMap {
    /// A map with the given outside policy; errors on a malformed grid or policy.
    pub fn new(grid: OccupancyGrid, outside: OutsidePolicy) -> Result<Self> {
        grid.validate()?;
        outside.validate()?;
        Ok(Self { grid, outside })
    }

    /// Error unless the grid is well formed (cells match the size, finite frame) and the
    /// outside policy is valid.
    pub fn validate(&self) -> Result<()> {
        self.grid.validate()?;
        self.outside.validate()
    }

    /// `[x_min, y_min, x_max, y_max]` of the map (m).
    pub fn bounds(&self) -> [f64; 4] {
        let g = &self.grid;
        [
            g.origin_x,
            g.origin_y,
            g.origin_x + g.width as f64 * g.resolution,
            g.origin_y + g.height as f64 * g.resolution,
        ]
    }

    /// Whether `rect` at `pose` (x, y, heading) overlaps an occupied cell (or leaves the map,
    /// when the outside is lethal). Exact, see [`OccupancyGrid::rect_hits`].
    pub fn footprint_hits(&self, pose: &[f64; 3], rect: &RectFootprint) -> bool {
        self.grid.rect_hits(pose, rect, self.outside.is_lethal())
    }

    /// The local costmap of the square window `[x_min, x_min + side] x [y_min, y_min + side]`
    /// at the map's own resolution (the cells are the map's cells, so the window snaps outward
    /// to them), with `circles` rasterised into it (cells whose centre lies in a circle).
    ///
    /// The distance transform runs on a crop with a margin of the inflation radius (plus a
    /// cell), so costs inside the window are those of the whole map. Lookups beyond the window
    /// answer the inflation's `outside_cost`; window cells beyond the map follow
    /// [`GridMap::outside`].
    pub fn local_costmap(
        &self,
        circles: &[Circle],
        x_min: f64,
        y_min: f64,
        side: f64,
        inflation: &InflationParams,
    ) -> Result<Costmap> {
        inflation.validate()?;
        if !(x_min.is_finite() && y_min.is_finite() && side.is_finite() && side > 0.0) {
            return Err(Error::Input(format!(
                "costmap window ({x_min}, {y_min}) side {side} must be finite with a positive side"
            )));
        }
        let g = &self.grid;
        let res = g.resolution;
        // Window in cell coordinates of the map (may lie partly or wholly off it).
        let fi0 = ((x_min - g.origin_x) / res).floor();
        let fj0 = ((y_min - g.origin_y) / res).floor();
        let fi1 = ((x_min + side - g.origin_x) / res).ceil();
        let fj1 = ((y_min + side - g.origin_y) / res).ceil();
        const FAR: f64 = 1e12;
        if [fi0, fj0, fi1, fj1].iter().any(|v| v.abs() > FAR) {
            return Err(Error::Input(format!(
                "costmap window at ({x_min}, {y_min}) lies too far from the map"
            )));
        }
        let margin = (inflation.inflation_radius.max(inflation.robot_radius) / res).ceil() + 1.0;
        let (ww, wh) = ((fi1 - fi0).max(1.0), (fj1 - fj0).max(1.0));
        let (cw, ch) = (ww + 2.0 * margin, wh + 2.0 * margin);
        if cw * ch > MAX_WINDOW_CELLS as f64 {
            return Err(Error::Input(format!(
                "costmap window of {ww} x {wh} cells (plus margins) is too large"
            )));
        }
        let (ww, wh, m) = (ww as usize, wh as usize, margin as usize);
        let (cw, ch) = (cw as usize, ch as usize);
        let (ci0, cj0) = (fi0 as i64 - m as i64, fj0 as i64 - m as i64);
        let in_map = |gi: i64, gj: i64| {
            (0..g.width as i64).contains(&gi) && (0..g.height as i64).contains(&gj)
        };
        let beyond = self.outside.is_lethal();
        let mut crop = OccupancyGrid::free(
            g.origin_x + ci0 as f64 * res,
            g.origin_y + cj0 as f64 * res,
            res,
            cw,
            ch,
        );
        for b in 0..ch {
            let gj = cj0 + b as i64;
            for a in 0..cw {
                let gi = ci0 + a as i64;
                crop.occupied[b * cw + a] = if in_map(gi, gj) {
                    g.occupied[gj as usize * g.width + gi as usize]
                } else {
                    beyond
                };
            }
        }
        rasterise(&mut crop, circles)?;
        let full = Costmap::from_occupancy(&crop, inflation)?;
        let mut sdf = Vec::with_capacity(ww * wh);
        for b in m..m + wh {
            sdf.extend_from_slice(&full.sdf[b * cw + m..b * cw + m + ww]);
        }
        let (ox, oy) = (g.origin_x + fi0 * res, g.origin_y + fj0 * res);
        let mut cm = Costmap::from_sdf(sdf, ox, oy, res, ww, wh, inflation);
        if let OutsidePolicy::Cost(c) = self.outside {
            if c < 1.0 {
                for b in 0..wh {
                    for a in 0..ww {
                        if !in_map(fi0 as i64 + a as i64, fj0 as i64 + b as i64) {
                            let k = b * ww + a;
                            cm.cost[k] = cm.cost[k].max(c);
                        }
                    }
                }
                cm.repad();
            }
        }
        Ok(cm)
    }
}

/// Mark the cells of `grid` whose centre lies inside one of `circles`.
fn rasterise(grid: &mut OccupancyGrid, circles: &[Circle]) -> Result<()> {
    check_circles(circles)?;
    let res = grid.resolution;
    for c in circles {
        // Cells whose centre may lie within the circle, clamped to the grid.
        let lo = |v: f64, o: f64, n: usize| ((v - o) / res - 0.5).floor().clamp(0.0, n as f64);
        let hi = |v: f64, o: f64, n: usize| ((v - o) / res + 0.5).ceil().clamp(0.0, n as f64);
        let (i0, i1) = (
            lo(c.x - c.r, grid.origin_x, grid.width) as usize,
            hi(c.x + c.r, grid.origin_x, grid.width) as usize,
        );
        let (j0, j1) = (
            lo(c.y - c.r, grid.origin_y, grid.height) as usize,
            hi(c.y + c.r, grid.origin_y, grid.height) as usize,
        );
        for j in j0..j1 {
            for i in i0..i1 {
                let (x, y) = grid.center(i, j);
                if (x - c.x).hypot(y - c.y) <= c.r {
                    grid.occupied[j * grid.width + i] = true;
                }
            }
        }
    }
    Ok(())
}

fn check_circles(circles: &[Circle]) -> Result<()> {
    if circles
        .iter()
        .any(|c| !(c.x.is_finite() && c.y.is_finite() && c.r.is_finite() && c.r >= 0.0))
    {
        return Err(Error::Input(
            "circle with non-finite centre or radius".into(),
        ));
    }
    Ok(())
}

/// A user's world: circles, or an occupancy-grid map.
#[derive(Debug, Clone, PartialEq)]
pub enum World {
    /// Circular obstacles (world frame, metres).
    Circles(Vec<Circle>),
    /// A `map_server` occupancy grid.
    Grid(GridMap),
}

impl World {
    /// Load a world file with the default [`MapOptions`], by extension: `.csv` circles, or a
    /// `.yaml` / `.yml` `map_server` map.
    pub fn load(path: &Path) -> Result<Self> {
        Self::load_with(path, &MapOptions::default())
    }

    /// [`World::load`] with explicit options for grid maps (ignored for circles).
    pub fn load_with(path: &Path, options: &MapOptions) -> Result<Self> {
        let ext = path
            .extension()
            .map(|e| e.to_string_lossy().to_ascii_lowercase());
        match ext.as_deref() {
            Some("csv") => Ok(Self::Circles(load_circles_csv(path)?)),
            Some("yaml" | "yml") => Ok(Self::Grid(load_map_yaml(path, options)?)),
            _ => Err(Error::format(
                path,
                "unknown world file type: expected a .csv of circles or a map_server .yaml",
            )),
        }
    }

    /// `[x_min, y_min, x_max, y_max]` of the obstacles (circles) or of the map; `None` for no
    /// circles.
    pub fn bounds(&self) -> Option<[f64; 4]> {
        match self {
            Self::Circles(cs) => cs.iter().fold(None, |b, c| {
                let [x0, y0, x1, y1] = b.unwrap_or([f64::MAX, f64::MAX, f64::MIN, f64::MIN]);
                Some([
                    x0.min(c.x - c.r),
                    y0.min(c.y - c.r),
                    x1.max(c.x + c.r),
                    y1.max(c.y + c.r),
                ])
            }),
            Self::Grid(g) => Some(g.bounds()),
        }
    }

    /// The local costmap of the square window `[x_min, x_min + side] x [y_min, y_min + side]`:
    /// for circles [`Costmap::from_circles`] at `resolution` (`ceil(side / resolution)` cells a
    /// side), for a grid [`GridMap::local_costmap`] (at the map's resolution).
    pub fn local_costmap(
        &self,
        x_min: f64,
        y_min: f64,
        side: f64,
        resolution: f64,
        inflation: &InflationParams,
    ) -> Result<Costmap> {
        match self {
            Self::Circles(cs) => {
                if !(side.is_finite() && side > 0.0 && resolution.is_finite() && resolution > 0.0) {
                    return Err(Error::Input(format!(
                        "costmap window side {side} and resolution {resolution} must be positive"
                    )));
                }
                let cells = (side / resolution).ceil();
                if cells * cells > MAX_WINDOW_CELLS as f64 {
                    return Err(Error::Input(format!(
                        "costmap window of {cells} x {cells} cells is too large"
                    )));
                }
                let cells = cells as usize;
                Costmap::from_circles(cs, x_min, y_min, resolution, cells, cells, inflation)
            }
            Self::Grid(g) => g.local_costmap(&[], x_min, y_min, side, inflation),
        }
    }

    /// Whether `rect` at `pose` (x, y, heading) touches an obstacle of the world.
    pub fn footprint_hits(&self, pose: &[f64; 3], rect: &RectFootprint) -> bool {
        match self {
            Self::Circles(cs) => cs.iter().any(|c| rect.hits_circle(pose, c)),
            Self::Grid(g) => g.footprint_hits(pose, rect),
        }
    }
}

/// Read at most `limit` bytes of `path`; a longer file is an error (nothing larger is
/// allocated).
fn read_capped(path: &Path, limit: u64, what: &str) -> Result<Vec<u8>> {
    let f = std::fs::File::open(path).map_err(|e| Error::io(path, e))?;
    let mut buf = Vec::new();
    f.take(limit + 1)
        .read_to_end(&mut buf)
        .map_err(|e| Error::io(path, e))?;
    if buf.len() as u64 > limit {
        return Err(Error::format(
            path,
            format!("{what} is larger than {limit} bytes"),
        ));
    }
    Ok(buf)
}

fn read_text(path: &Path, limit: u64, what: &str) -> Result<String> {
    String::from_utf8(read_capped(path, limit, what)?)
        .map_err(|_| Error::format(path, format!("{what} is not UTF-8 text")))
}

/// Load a CSV of circles (see the module docs).
pub fn load_circles_csv(path: &Path) -> Result<Vec<Circle>> {
    parse_circles_csv(&read_text(path, MAX_CSV_BYTES, "circle CSV")?, path)
}

/// Parse CSV text of circles; `path` names the source in errors.
pub fn parse_circles_csv(text: &str, path: &Path) -> Result<Vec<Circle>> {
    let mut circles = Vec::new();
    let mut seen_row = false;
    for (n, line) in text.lines().enumerate() {
        let line = line.trim().trim_start_matches('\u{feff}');
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        let fields: Vec<&str> = line.split(',').map(str::trim).collect();
        if !seen_row {
            seen_row = true;
            let lower: Vec<String> = fields.iter().map(|f| f.to_ascii_lowercase()).collect();
            if lower == ["x", "y", "r"] {
                continue;
            }
        }
        let bad = |m: String| Error::format(path, format!("line {}: {m}", n + 1));
        if fields.len() != 3 {
            return Err(bad(format!(
                "expected 3 fields x,y,r, found {} in `{line}`",
                fields.len()
            )));
        }
        let mut v = [0.0; 3];
        for (k, (f, name)) in fields.iter().zip(["x", "y", "r"]).enumerate() {
            v[k] = f
                .parse::<f64>()
                .ok()
                .filter(|v| v.is_finite())
                .ok_or_else(|| bad(format!("{name} = `{f}` is not a finite number")))?;
        }
        if v[2] < 0.0 {
            return Err(bad(format!("radius {} is negative", v[2])));
        }
        if circles.len() == MAX_CIRCLES {
            return Err(bad(format!("more than {MAX_CIRCLES} circles")));
        }
        circles.push(Circle {
            x: v[0],
            y: v[1],
            r: v[2],
        });
    }
    Ok(circles)
}

/// The fields of a `map_server` YAML.
#[derive(Debug, Clone, PartialEq)]
struct MapYaml {
    image: String,
    resolution: f64,
    origin: [f64; 3],
    negate: bool,
    occupied_thresh: f64,
    free_thresh: f64,
    mode: MapMode,
}

/// Load a `map_server` map: the YAML at `path` and the PGM it names.
pub fn load_map_yaml(path: &Path, options: &MapOptions) -> Result<GridMap> {
    options.validate()?;
    let meta = parse_map_yaml(&read_text(path, MAX_YAML_BYTES, "map YAML")?, path)?;
    // As map_server: an absolute image path stands, a relative one is from the YAML's folder.
    let image = path
        .parent()
        .unwrap_or_else(|| Path::new("."))
        .join(&meta.image);
    let bytes = read_capped(&image, MAX_PGM_BYTES, "map image")?;
    let grid = decode_pgm(&bytes, &image, &meta, options)?;
    GridMap::new(grid, options.outside)
}

/// Remove a `#` comment (at the start or after whitespace, outside quotes).
fn strip_comment(line: &str) -> &str {
    let mut quote = None;
    let mut prev_space = true;
    for (k, ch) in line.char_indices() {
        match quote {
            Some(q) if ch == q => quote = None,
            Some(_) => {}
            None if ch == '"' || ch == '\'' => quote = Some(ch),
            None if ch == '#' && prev_space => return &line[..k],
            None => {}
        }
        prev_space = ch.is_whitespace();
    }
    line
}

fn unquote(v: &str) -> &str {
    let b = v.as_bytes();
    if b.len() >= 2 && (b[0] == b'"' || b[0] == b'\'') && b[b.len() - 1] == b[0] {
        &v[1..v.len() - 1]
    } else {
        v
    }
}

fn parse_map_yaml(text: &str, path: &Path) -> Result<MapYaml> {
    const KEYS: [&str; 7] = [
        "image",
        "resolution",
        "origin",
        "negate",
        "occupied_thresh",
        "free_thresh",
        "mode",
    ];
    let mut values: [Option<(usize, String)>; 7] = Default::default();
    let mut origin_items: Vec<String> = Vec::new();
    // Index into KEYS of the key whose block the following indented lines belong to;
    // `usize::MAX` for an unknown key (its block is skipped).
    let mut current: Option<usize> = None;
    for (n, raw) in text.lines().enumerate() {
        let line_no = n + 1;
        let bad = |m: String| Error::format(path, format!("line {line_no}: {m}"));
        let raw = if n == 0 {
            raw.trim_start_matches('\u{feff}')
        } else {
            raw
        };
        let line = strip_comment(raw).trim_end();
        if line.trim().is_empty() || line == "---" || line == "..." {
            continue;
        }
        let indented = line.starts_with([' ', '\t']);
        let item = line.trim_start().strip_prefix('-');
        if indented || item.is_some_and(|r| r.is_empty() || r.starts_with([' ', '\t'])) {
            match (current, item) {
                (Some(usize::MAX), _) => continue,
                (Some(2), Some(it)) if values[2].as_ref().is_some_and(|v| v.1.is_empty()) => {
                    origin_items.push(it.trim().to_string());
                    continue;
                }
                _ => return Err(bad(format!("unexpected nested line `{}`", line.trim()))),
            }
        }
        let (key, value) = line
            .split_once(':')
            .ok_or_else(|| bad(format!("expected `key: value`, found `{line}`")))?;
        let key = unquote(key.trim());
        match KEYS.iter().position(|k| *k == key) {
            Some(k) => {
                if values[k].is_some() {
                    return Err(bad(format!("duplicate key `{key}`")));
                }
                values[k] = Some((line_no, value.trim().to_string()));
                current = Some(k);
            }
            None => current = Some(usize::MAX),
        }
    }
    let get = |k: usize| -> Result<(usize, &str)> {
        values[k]
            .as_ref()
            .map(|(l, v)| (*l, v.as_str()))
            .ok_or_else(|| Error::format(path, format!("missing key `{}`", KEYS[k])))
    };
    let num = |k: usize| -> Result<f64> {
        let (l, v) = get(k)?;
        parse_num(unquote(v)).ok_or_else(|| {
            Error::format(
                path,
                format!(
                    "line {l}: `{}` must be a finite number, found `{v}`",
                    KEYS[k]
                ),
            )
        })
    };
    let (_, image) = get(0)?;
    let image = unquote(image).to_string();
    if image.is_empty() {
        return Err(Error::format(path, "the `image` key is empty"));
    }
    let resolution = num(1)?;
    if resolution <= 0.0 {
        return Err(Error::format(
            path,
            format!("resolution must be positive, found {resolution}"),
        ));
    }
    let (ol, ov) = get(2)?;
    let items: Vec<String> = if ov.is_empty() {
        origin_items
    } else {
        let inner = ov
            .strip_prefix('[')
            .and_then(|v| v.strip_suffix(']'))
            .ok_or_else(|| {
                Error::format(
                    path,
                    format!("line {ol}: origin must be a list [x, y, yaw], found `{ov}`"),
                )
            })?;
        inner.split(',').map(|s| s.trim().to_string()).collect()
    };
    let origin: Vec<f64> = items
        .iter()
        .map(|s| parse_num(unquote(s)))
        .collect::<Option<_>>()
        .filter(|o: &Vec<f64>| o.len() == 3)
        .ok_or_else(|| {
            Error::format(
                path,
                format!(
                    "line {ol}: origin must hold 3 finite numbers [x, y, yaw], found {items:?}"
                ),
            )
        })?;
    if origin[2] != 0.0 {
        return Err(Error::format(
            path,
            format!(
                "line {ol}: origin yaw {} is not supported (only axis-aligned maps, yaw 0)",
                origin[2]
            ),
        ));
    }
    let (nl, nv) = get(3)?;
    let negate = match unquote(nv).to_ascii_lowercase().as_str() {
        "true" | "yes" | "on" | "y" => true,
        "false" | "no" | "off" | "n" => false,
        v => {
            v.parse::<i64>().map_err(|_| {
                Error::format(
                    path,
                    format!("line {nl}: negate must be 0, 1, true or false, found `{nv}`"),
                )
            })? != 0
        }
    };
    let occupied_thresh = num(4)?;
    let free_thresh = num(5)?;
    if !(0.0 <= free_thresh && free_thresh < occupied_thresh && occupied_thresh <= 1.0) {
        return Err(Error::format(
            path,
            format!(
                "thresholds must satisfy 0 <= free_thresh < occupied_thresh <= 1, found \
                 free_thresh {free_thresh}, occupied_thresh {occupied_thresh}"
            ),
        ));
    }
    let mode = match values[6].as_ref() {
        None => MapMode::Trinary,
        Some((l, v)) => match unquote(v) {
            "trinary" => MapMode::Trinary,
            "scale" => MapMode::Scale,
            "raw" => MapMode::Raw,
            other => {
                return Err(Error::format(
                    path,
                    format!("line {l}: mode must be trinary, scale or raw, found `{other}`"),
                ))
            }
        },
    };
    Ok(MapYaml {
        image,
        resolution,
        origin: [origin[0], origin[1], origin[2]],
        negate,
        occupied_thresh,
        free_thresh,
        mode,
    })
}

fn parse_num(v: &str) -> Option<f64> {
    v.trim().parse::<f64>().ok().filter(|v| v.is_finite())
}

/// A map_server cell value (-1 unknown, 0..=100) of a pixel `value` out of `maxval`.
fn cell_value(value: u32, maxval: u32, meta: &MapYaml) -> i8 {
    let shade = value as f64 / maxval as f64;
    let occ = if meta.negate { shade } else { 1.0 - shade };
    let (occ_t, free_t) = (meta.occupied_thresh, meta.free_thresh);
    match meta.mode {
        MapMode::Trinary | MapMode::Scale if occ_t < occ => 100,
        MapMode::Trinary | MapMode::Scale if occ < free_t => 0,
        MapMode::Trinary => -1,
        MapMode::Scale => ((occ - free_t) / (occ_t - free_t) * 100.0).round_ties_even() as i8,
        MapMode::Raw => {
            let v = (shade * 255.0).round();
            if (0.0..=100.0).contains(&v) {
                v as i8
            } else {
                -1
            }
        }
    }
}

/// Cursor over a PGM's bytes.
struct Pgm<'a> {
    data: &'a [u8],
    pos: usize,
}

impl Pgm<'_> {
    /// Skip whitespace and `#` comments (to the end of the line).
    fn skip_space(&mut self) {
        while let Some(&b) = self.data.get(self.pos) {
            if b == b'#' {
                while self
                    .data
                    .get(self.pos)
                    .is_some_and(|&b| b != b'\n' && b != b'\r')
                {
                    self.pos += 1;
                }
            } else if b.is_ascii_whitespace() {
                self.pos += 1;
            } else {
                break;
            }
        }
    }

    /// The next unsigned decimal number (at most 9 digits), or `None`.
    fn number(&mut self) -> Option<u32> {
        self.skip_space();
        let start = self.pos;
        while self.data.get(self.pos).is_some_and(u8::is_ascii_digit) {
            self.pos += 1;
        }
        let digits = &self.data[start..self.pos];
        if digits.is_empty() || digits.len() > 9 {
            return None;
        }
        std::str::from_utf8(digits).ok()?.parse().ok()
    }
}

/// Decode a P5 or P2 PGM into the map's boolean grid (rows flipped: image row 0 is the top).
fn decode_pgm(
    data: &[u8],
    path: &Path,
    meta: &MapYaml,
    options: &MapOptions,
) -> Result<OccupancyGrid> {
    let binary = match data.get(..2) {
        Some(b"P5") => true,
        Some(b"P2") => false,
        _ => {
            return Err(Error::format(
                path,
                "not a PGM image (P5 or P2); convert other formats first, \
                 e.g. `convert map.png map.pgm`",
            ))
        }
    };
    let mut p = Pgm { data, pos: 2 };
    let mut header = |what: &str| {
        p.number()
            .ok_or_else(|| Error::format(path, format!("PGM header: missing or bad {what}")))
    };
    let (w, h, maxval) = (header("width")?, header("height")?, header("maxval")?);
    let (w, h) = (w as usize, h as usize);
    if w == 0 || h == 0 || w.saturating_mul(h) > MAX_MAP_CELLS {
        return Err(Error::format(
            path,
            format!("image of {w} x {h} pixels: need at least 1 and at most {MAX_MAP_CELLS}"),
        ));
    }
    if maxval == 0 || maxval > 255 {
        return Err(Error::format(
            path,
            format!("maxval {maxval}: only 8-bit PGM (maxval 1..=255) is supported"),
        ));
    }
    let n = w * h;
    // Lookup table: pixel value -> occupied.
    let occupied_of = |v: u32| match cell_value(v, maxval, meta) {
        -1 => options.unknown_occupied,
        c => c >= options.lethal_threshold as i8,
    };
    let table: Vec<bool> = (0..=maxval).map(occupied_of).collect();
    let mut occupied = vec![false; n];
    let too_big = |v: u32, k: usize| {
        Error::format(
            path,
            format!(
                "pixel {k} (row {}, column {}) is {v} > maxval {maxval}",
                k / w,
                k % w
            ),
        )
    };
    if binary {
        // Exactly one whitespace byte separates maxval from the pixels.
        if !data.get(p.pos).is_some_and(u8::is_ascii_whitespace) {
            return Err(Error::format(
                path,
                "PGM header: no whitespace after maxval",
            ));
        }
        let pixels = &data[p.pos + 1..];
        if pixels.len() < n {
            return Err(Error::format(
                path,
                format!(
                    "truncated PGM: {} of {n} pixel bytes for {w} x {h}",
                    pixels.len()
                ),
            ));
        }
        if !pixels[n..].iter().all(u8::is_ascii_whitespace) {
            return Err(Error::format(
                path,
                format!("{} bytes after the {n} pixels", pixels.len() - n),
            ));
        }
        for (k, &v) in pixels[..n].iter().enumerate() {
            let v = v as u32;
            let occ = *table.get(v as usize).ok_or_else(|| too_big(v, k))?;
            occupied[(h - 1 - k / w) * w + k % w] = occ;
        }
    } else {
        for k in 0..n {
            let v = p.number().ok_or_else(|| {
                Error::format(
                    path,
                    format!("truncated or bad P2 data: pixel {k} of {n} is not a number"),
                )
            })?;
            let occ = *table.get(v as usize).ok_or_else(|| too_big(v, k))?;
            occupied[(h - 1 - k / w) * w + k % w] = occ;
        }
        p.skip_space();
        if p.pos != data.len() {
            return Err(Error::format(path, format!("data after the {n} P2 pixels")));
        }
    }
    let grid = OccupancyGrid {
        origin_x: meta.origin[0],
        origin_y: meta.origin[1],
        resolution: meta.resolution,
        width: w,
        height: h,
        occupied,
    };
    grid.validate()?;
    Ok(grid)
}

#[cfg(test)]
#[path = "file_tests.rs"]
mod tests;
