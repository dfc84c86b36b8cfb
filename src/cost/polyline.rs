//! Polylines for path-following and corridor terms: validated points, loaded from `x,y` CSV
//! files of bounded size, with f32 distance and arc-length queries.

use crate::error::{Error, Result};
use std::io::Read;
use std::path::Path;

/// Most points a polyline may hold (each query is linear in the number of segments).
pub const MAX_POLYLINE_POINTS: usize = 10_000;

/// Largest polyline CSV file accepted (bytes).
pub const MAX_POLYLINE_FILE_BYTES: u64 = 1 << 20;

/// Largest coordinate magnitude accepted (m); keeps f32 queries accurate to well below 1 mm.
pub const MAX_COORDINATE: f64 = 1.0e4;

/// An open polyline of at least two distinct points (world frame, m), stored per segment in
/// structure-of-arrays f32 form so that distance queries vectorise.
#[derive(Debug, Clone, PartialEq)]
pub struct Polyline {
    points: Vec<[f64; 2]>,
    ax: Vec<f32>,
    ay: Vec<f32>,
    dx: Vec<f32>,
    dy: Vec<f32>,
    inv_len2: Vec<f32>,
    /// Arc length at the start of each segment.
    s0: Vec<f32>,
    seg_len: Vec<f32>,
    length: f32,
}

impl Polyline {
    /// Validate and build from points. Consecutive duplicates are dropped; at least two
    /// distinct points and at most [`MAX_POLYLINE_POINTS`] are required, every coordinate
    /// finite and within [`MAX_COORDINATE`]. `field` names the source in errors.
    pub fn new(points: &[[f64; 2]], field: &str) -> Result<Self> {
        if points.len() > MAX_POLYLINE_POINTS {
            return Err(Error::config(
                field,
                format!(
                    "{} points, more than the limit {MAX_POLYLINE_POINTS}",
                    points.len()
                ),
            ));
        }
        let mut pts: Vec<[f64; 2]> = Vec::with_capacity(points.len());
        for (i, p) in points.iter().enumerate() {
            if !p.iter().all(|v| v.is_finite() && v.abs() <= MAX_COORDINATE) {
                return Err(Error::config(
                    field,
                    format!("point {i} {p:?} is not finite or beyond +-{MAX_COORDINATE} m"),
                ));
            }
            if pts.last() != Some(p) {
                pts.push(*p);
            }
        }
        if pts.len() < 2 {
            return Err(Error::config(field, "needs at least two distinct points"));
        }
        let m = pts.len() - 1;
        let mut line = Self {
            ax: Vec::with_capacity(m),
            ay: Vec::with_capacity(m),
            dx: Vec::with_capacity(m),
            dy: Vec::with_capacity(m),
            inv_len2: Vec::with_capacity(m),
            s0: Vec::with_capacity(m),
            seg_len: Vec::with_capacity(m),
            length: 0.0,
            points: Vec::new(),
        };
        let mut s = 0.0f64;
        for w in pts.windows(2) {
            let (dx, dy) = (w[1][0] - w[0][0], w[1][1] - w[0][1]);
            let len2 = dx * dx + dy * dy;
            let len = len2.sqrt();
            line.ax.push(w[0][0] as f32);
            line.ay.push(w[0][1] as f32);
            line.dx.push(dx as f32);
            line.dy.push(dy as f32);
            line.inv_len2.push((1.0 / len2) as f32);
            line.s0.push(s as f32);
            line.seg_len.push(len as f32);
            s += len;
        }
        line.length = s as f32;
        line.points = pts;
        Ok(line)
    }

    /// Parse CSV text of `x,y` rows. Blank lines and lines starting with `#` are skipped, and
    /// so is a first row that is not numeric (a header such as `x,y`). `source` names the
    /// file in errors.
    pub fn from_csv_str(text: &str, source: &Path) -> Result<Self> {
        let mut pts = Vec::new();
        let mut first = true;
        for (ln, line) in text.lines().enumerate() {
            let line = line.trim();
            if line.is_empty() || line.starts_with('#') {
                continue;
            }
            let cols: Vec<&str> = line.split(',').map(str::trim).collect();
            let parsed: Option<Vec<f64>> = cols.iter().map(|c| c.parse().ok()).collect();
            match parsed {
                Some(v) if v.len() == 2 => pts.push([v[0], v[1]]),
                None if first => {} // header
                _ => {
                    return Err(Error::format(
                        source,
                        format!("line {}: expected two numbers `x,y`, got `{line}`", ln + 1),
                    ))
                }
            }
            first = false;
            if pts.len() > MAX_POLYLINE_POINTS {
                return Err(Error::format(
                    source,
                    format!("more than {MAX_POLYLINE_POINTS} points"),
                ));
            }
        }
        Self::new(&pts, &source.display().to_string())
    }

    /// Load an `x,y` CSV file (see [`Polyline::from_csv_str`]) of at most
    /// [`MAX_POLYLINE_FILE_BYTES`] bytes.
    pub fn load(path: &Path) -> Result<Self> {
        let file = std::fs::File::open(path).map_err(|e| Error::io(path, e))?;
        let mut text = String::new();
        file.take(MAX_POLYLINE_FILE_BYTES + 1)
            .read_to_string(&mut text)
            .map_err(|e| Error::io(path, e))?;
        if text.len() as u64 > MAX_POLYLINE_FILE_BYTES {
            return Err(Error::format(
                path,
                format!("larger than the limit of {MAX_POLYLINE_FILE_BYTES} bytes"),
            ));
        }
        Self::from_csv_str(&text, path)
    }

    /// The distinct points, in order.
    pub fn points(&self) -> &[[f64; 2]] {
        &self.points
    }

    /// Total arc length (m).
    pub fn length(&self) -> f32 {
        self.length
    }

    /// Squared distance from `(x, y)` to segment `i`, and the segment parameter in [0, 1].
    #[inline(always)]
    fn seg_d2(&self, i: usize, x: f32, y: f32) -> (f32, f32) {
        let (px, py) = (x - self.ax[i], y - self.ay[i]);
        let t = ((px * self.dx[i] + py * self.dy[i]) * self.inv_len2[i]).clamp(0.0, 1.0);
        let (ex, ey) = (px - t * self.dx[i], py - t * self.dy[i]);
        (ex * ex + ey * ey, t)
    }

    /// Euclidean distance (m) from `(x, y)` to the polyline.
    #[inline]
    pub fn distance(&self, x: f32, y: f32) -> f32 {
        let mut best = f32::INFINITY;
        for i in 0..self.ax.len() {
            best = best.min(self.seg_d2(i, x, y).0);
        }
        best.sqrt()
    }

    /// Distance (m) to the polyline and arc length (m, from the first point) of the nearest
    /// point on it; ties go to the earliest segment.
    #[inline]
    pub fn project(&self, x: f32, y: f32) -> (f32, f32) {
        let mut best = (f32::INFINITY, 0.0f32);
        for i in 0..self.ax.len() {
            let (d2, t) = self.seg_d2(i, x, y);
            if d2 < best.0 {
                best = (d2, self.s0[i] + t * self.seg_len[i]);
            }
        }
        (best.0.sqrt(), best.1)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ell() -> Polyline {
        // (0,0) -> (2,0) -> (2,1): length 3.
        Polyline::new(&[[0.0, 0.0], [2.0, 0.0], [2.0, 0.0], [2.0, 1.0]], "p").unwrap()
    }

    #[test]
    fn distance_and_projection_to_known_polyline() {
        let p = ell();
        assert_eq!(p.points().len(), 3);
        assert!((p.length() - 3.0).abs() < 1e-6);
        assert!((p.distance(1.0, 0.5) - 0.5).abs() < 1e-6);
        assert!((p.distance(-3.0, 4.0) - 5.0).abs() < 1e-6);
        assert!((p.distance(3.0, 0.5) - 1.0).abs() < 1e-6);
        let (d, s) = p.project(1.5, -0.25);
        assert!((d - 0.25).abs() < 1e-6 && (s - 1.5).abs() < 1e-6);
        let (d, s) = p.project(2.5, 0.75);
        assert!((d - 0.5).abs() < 1e-6 && (s - 2.75).abs() < 1e-6);
        let (d, s) = p.project(2.0, 3.0);
        assert!((d - 2.0).abs() < 1e-6 && (s - 3.0).abs() < 1e-6);
    }

    #[test]
    fn csv_parsing_and_errors() {
        let src = Path::new("mem.csv");
        let p = Polyline::from_csv_str("x,y\n# c\n0,0\n\n 1.5 , 0\n", src).unwrap();
        assert_eq!(p.points(), &[[0.0, 0.0], [1.5, 0.0]]);
        let e = Polyline::from_csv_str("0,0\n1,x\n", src).unwrap_err();
        assert!(e.to_string().contains("line 2"), "{e}");
        assert!(Polyline::from_csv_str("0,0,0\n1,1,1\n", src).is_err());
        assert!(Polyline::from_csv_str("0,0\n0,0\n", src).is_err());
        assert!(Polyline::from_csv_str("0,0\nNaN,1\n", src).is_err());
        assert!(Polyline::from_csv_str("", src).is_err());
        let many: String = (0..=MAX_POLYLINE_POINTS)
            .map(|i| format!("{i},0\n"))
            .collect();
        let e = Polyline::from_csv_str(&many, src).unwrap_err();
        assert!(e.to_string().contains("more than"), "{e}");
    }

    #[test]
    fn load_checks_existence_and_size() {
        let dir = tempfile::tempdir().unwrap();
        let missing = dir.path().join("none.csv");
        let e = Polyline::load(&missing).unwrap_err();
        assert!(matches!(e, Error::Io { .. }) && e.to_string().contains("none.csv"));
        let big = dir.path().join("big.csv");
        let line = "0.000000000000000000000000000000,1.000000000000000000000000000000\n";
        let n = (MAX_POLYLINE_FILE_BYTES as usize) / line.len() + 2;
        std::fs::write(&big, line.repeat(n)).unwrap();
        let e = Polyline::load(&big).unwrap_err();
        assert!(e.to_string().contains("limit"), "{e}");
        let ok = dir.path().join("ok.csv");
        std::fs::write(&ok, "0,0\n3,4\n").unwrap();
        assert!((Polyline::load(&ok).unwrap().length() - 5.0).abs() < 1e-6);
    }
}
