//! Gridded terrain: an ESRI ASCII grid parsed from text, georeferenced into the local
//! north-east frame, cropped, smoothed, differentiated by central differences and
//! interpolated by bicubic Hermite patches (C¹: height and slopes are continuous).
//!
//! This is the report's real-terrain procedure (section 5.1: smooth the table, take
//! numerical gradients for f_x, f_y and their gradients for the second derivatives),
//! with one change: instead of interpolating every derivative table separately, the
//! height is interpolated by Hermite patches built from the central-difference tables
//! of f, f_x, f_y and f_xy, and all derivatives are those of the interpolant. So the
//! slopes the equations use are exactly the slopes of the height they fly over.
//!
//! Parsing text is not I/O: the caller reads the file and passes a `&str`.

use crate::terrain::{Extent, Terrain, TerrainSample};

/// Why an ESRI ASCII grid was refused. Lines are 1-based.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum GridError {
    /// The text is empty.
    #[error("the grid is empty")]
    Empty,
    /// A header line is not `key value`.
    #[error("line {line}: header line is not `key value`: {text:?}")]
    MalformedHeader {
        /// Line number.
        line: usize,
        /// The line.
        text: String,
    },
    /// A header key is not one of ncols, nrows, xllcorner/xllcenter, yllcorner/yllcenter,
    /// cellsize, nodata_value.
    #[error("line {line}: unknown header key {key:?}")]
    UnknownHeader {
        /// Line number.
        line: usize,
        /// The key.
        key: String,
    },
    /// A header key appears twice.
    #[error("line {line}: header key {key:?} given twice")]
    DuplicateHeader {
        /// Line number.
        line: usize,
        /// The key.
        key: String,
    },
    /// A header value does not parse or is out of range.
    #[error("line {line}: header {key} has a bad value {value:?}: {reason}")]
    BadHeaderValue {
        /// Line number.
        line: usize,
        /// The key.
        key: String,
        /// The value.
        value: String,
        /// What is wrong.
        reason: &'static str,
    },
    /// A required header key is missing.
    #[error("line {line}: header key {key} is missing before the data")]
    MissingHeader {
        /// The line where the data start (or the last line).
        line: usize,
        /// The key.
        key: &'static str,
    },
    /// A data value does not parse as a number.
    #[error("line {line}, value {column}: {text:?} is not a number")]
    BadValue {
        /// Line number.
        line: usize,
        /// 1-based position in the row.
        column: usize,
        /// The text.
        text: String,
    },
    /// A data row has the wrong number of values.
    #[error("line {line}: row has {found} values, the header says ncols = {expected}")]
    RowLength {
        /// Line number.
        line: usize,
        /// ncols.
        expected: usize,
        /// Values on the line.
        found: usize,
    },
    /// Fewer data rows than nrows.
    #[error("line {line}: the grid ends after {found} rows, the header says nrows = {expected}")]
    TooFewRows {
        /// Last line.
        line: usize,
        /// nrows.
        expected: usize,
        /// Rows read.
        found: usize,
    },
    /// More data rows than nrows.
    #[error("line {line}: data beyond the nrows = {expected} rows of the header")]
    TooManyRows {
        /// Line number.
        line: usize,
        /// nrows.
        expected: usize,
    },
    /// A cell holds the NODATA value (holes are not filled).
    #[error(
        "line {line}, value {column}: cell is NODATA; fill holes before planning over the grid"
    )]
    NoData {
        /// Line number.
        line: usize,
        /// 1-based position in the row.
        column: usize,
    },
    /// A height (value × `value_unit_m`) no terrain has; its derivatives could overflow.
    #[error(
        "data row {row}, value {column}: height {} m is beyond any terrain (more than {max} m from sea level)",
        crate::Num(*metres),
        max = MAX_HEIGHT_M
    )]
    HeightOutOfRange {
        /// 1-based data row (the first is the northernmost).
        row: usize,
        /// 1-based position in the row.
        column: usize,
        /// The height, m.
        metres: f64,
    },
    /// The crop leaves fewer than 4 x 4 nodes.
    #[error("the crop leaves {rows} x {cols} nodes; at least 4 x 4 are needed")]
    CropTooSmall {
        /// Rows left.
        rows: usize,
        /// Columns left.
        cols: usize,
    },
    /// A processing option is out of range.
    #[error("option {0} is out of range")]
    BadOption(&'static str),
    /// A grid built in code (not parsed) that no file could give.
    #[error("malformed grid: {0}")]
    Malformed(&'static str),
}

/// The largest height magnitude a grid may hold, m (100 km: above any terrain, and far
/// from where sums of heights and their differences overflow).
pub const MAX_HEIGHT_M: f64 = 100_000.0;

/// An ESRI ASCII grid as read: rows north to south, values as in the file.
#[derive(Clone, Debug, PartialEq)]
pub struct AsciiGrid {
    /// Columns (west to east).
    pub ncols: usize,
    /// Rows (north to south in `values`).
    pub nrows: usize,
    /// West edge of the grid (xllcorner), in the grid's horizontal unit.
    pub xll_corner: f64,
    /// South edge of the grid (yllcorner).
    pub yll_corner: f64,
    /// Cell size, horizontal unit.
    pub cellsize: f64,
    /// Values, row-major, first row northernmost.
    pub values: Vec<f64>,
}

impl AsciiGrid {
    /// Parses ESRI ASCII grid text. Header keys are case-insensitive; `xllcenter` /
    /// `yllcenter` are converted to corners; one data row per line.
    ///
    /// # Errors
    /// [`GridError`] naming the line and the reason.
    pub fn parse(text: &str) -> Result<AsciiGrid, GridError> {
        let mut lines = text.lines().enumerate().map(|(i, l)| (i + 1, l)).peekable();
        let mut ncols = None;
        let mut nrows = None;
        let mut xll = None;
        let mut yll = None;
        let mut cell = None;
        let mut nodata = None;
        let mut last_line = 0;
        // header: lines whose first token starts with a letter
        while let Some(&(ln, l)) = lines.peek() {
            last_line = ln;
            let t = l.trim();
            if t.is_empty() {
                lines.next();
                continue;
            }
            if !t.starts_with(|c: char| c.is_ascii_alphabetic()) {
                break;
            }
            lines.next();
            let mut it = t.split_whitespace();
            let (Some(key), Some(val), None) = (it.next(), it.next(), it.next()) else {
                return Err(GridError::MalformedHeader {
                    line: ln,
                    text: t.to_string(),
                });
            };
            let k = key.to_ascii_lowercase();
            let bad = |reason| GridError::BadHeaderValue {
                line: ln,
                key: key.to_string(),
                value: val.to_string(),
                reason,
            };
            let num = || val.parse::<f64>().ok().filter(|v| v.is_finite());
            let dup = |set: bool| {
                if set {
                    Err(GridError::DuplicateHeader {
                        line: ln,
                        key: key.to_string(),
                    })
                } else {
                    Ok(())
                }
            };
            match k.as_str() {
                "ncols" | "nrows" => {
                    let n = val
                        .parse::<usize>()
                        .ok()
                        .filter(|n| *n >= 2)
                        .ok_or_else(|| bad("must be an integer of at least 2"))?;
                    let slot = if k == "ncols" { &mut ncols } else { &mut nrows };
                    dup(slot.is_some())?;
                    *slot = Some(n);
                }
                "xllcorner" | "xllcenter" => {
                    dup(xll.is_some())?;
                    xll = Some((
                        num().ok_or_else(|| bad("not a finite number"))?,
                        k == "xllcenter",
                    ));
                }
                "yllcorner" | "yllcenter" => {
                    dup(yll.is_some())?;
                    yll = Some((
                        num().ok_or_else(|| bad("not a finite number"))?,
                        k == "yllcenter",
                    ));
                }
                "cellsize" => {
                    dup(cell.is_some())?;
                    cell = Some(
                        num()
                            .filter(|c| *c > 0.0)
                            .ok_or_else(|| bad("must be a positive number"))?,
                    );
                }
                "nodata_value" => {
                    dup(nodata.is_some())?;
                    nodata = Some(num().ok_or_else(|| bad("not a finite number"))?);
                }
                _ => {
                    return Err(GridError::UnknownHeader {
                        line: ln,
                        key: key.to_string(),
                    });
                }
            }
        }
        if ncols.is_none() && nrows.is_none() && lines.peek().is_none() {
            return Err(GridError::Empty);
        }
        let data_line = lines.peek().map_or(last_line, |(l, _)| *l);
        let missing = |key| GridError::MissingHeader {
            line: data_line,
            key,
        };
        let ncols = ncols.ok_or_else(|| missing("ncols"))?;
        let nrows = nrows.ok_or_else(|| missing("nrows"))?;
        let (xv, xc) = xll.ok_or_else(|| missing("xllcorner"))?;
        let (yv, yc) = yll.ok_or_else(|| missing("yllcorner"))?;
        let cellsize = cell.ok_or_else(|| missing("cellsize"))?;
        let mut values = Vec::with_capacity(ncols.saturating_mul(nrows).min(1 << 26));
        let mut rows = 0;
        for (ln, l) in lines {
            last_line = ln;
            let t = l.trim();
            if t.is_empty() {
                continue;
            }
            if rows == nrows {
                return Err(GridError::TooManyRows {
                    line: ln,
                    expected: nrows,
                });
            }
            let mut found = 0;
            for (i, tok) in t.split_whitespace().enumerate() {
                let v = tok
                    .parse::<f64>()
                    .ok()
                    .filter(|v| v.is_finite())
                    .ok_or_else(|| GridError::BadValue {
                        line: ln,
                        column: i + 1,
                        text: tok.to_string(),
                    })?;
                if nodata == Some(v) {
                    return Err(GridError::NoData {
                        line: ln,
                        column: i + 1,
                    });
                }
                found += 1;
                if found <= ncols {
                    values.push(v);
                }
            }
            if found != ncols {
                return Err(GridError::RowLength {
                    line: ln,
                    expected: ncols,
                    found,
                });
            }
            rows += 1;
        }
        if rows < nrows {
            return Err(GridError::TooFewRows {
                line: last_line,
                expected: nrows,
                found: rows,
            });
        }
        let half = 0.5 * cellsize;
        Ok(AsciiGrid {
            ncols,
            nrows,
            xll_corner: if xc { xv - half } else { xv },
            yll_corner: if yc { yv - half } else { yv },
            cellsize,
            values,
        })
    }

    /// Value at row `r` (0 = north) and column `c` (0 = west).
    #[must_use]
    pub fn at(&self, r: usize, c: usize) -> f64 {
        self.values[r * self.ncols + c]
    }
}

/// How the grid's horizontal coordinates map onto the local frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum GeoReference {
    /// x = longitude, y = latitude in degrees; the local frame is the equirectangular
    /// tangent frame at the origin (metres per degree of the WGS84 ellipsoid there).
    Geographic {
        /// Origin latitude, deg.
        origin_lat_deg: f64,
        /// Origin longitude, deg.
        origin_lon_deg: f64,
    },
    /// x = easting, y = northing in metres (a projected grid).
    Projected {
        /// Origin northing, m.
        origin_north_m: f64,
        /// Origin easting, m.
        origin_east_m: f64,
    },
}

/// Processing of a grid into terrain.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GridOptions {
    /// Keep only the nodes inside this rectangle of the local frame (m).
    pub crop: Option<Extent>,
    /// Standard deviation of the Gaussian smoothing, m; 0 for none.
    pub smoothing_sigma_m: f64,
    /// Metres per unit of the grid's values (1 for metres, 0.3048 for feet).
    pub value_unit_m: f64,
}

impl Default for GridOptions {
    fn default() -> Self {
        GridOptions {
            crop: None,
            smoothing_sigma_m: 0.0,
            value_unit_m: 1.0,
        }
    }
}

/// Metres per degree of latitude and longitude on the WGS84 ellipsoid at a latitude.
#[must_use]
pub fn metres_per_degree(lat_deg: f64) -> (f64, f64) {
    let p = lat_deg.to_radians();
    let lat =
        111_132.92 - 559.82 * (2.0 * p).cos() + 1.175 * (4.0 * p).cos() - 0.0023 * (6.0 * p).cos();
    let lon = 111_412.84 * p.cos() - 93.5 * (3.0 * p).cos() + 0.118 * (5.0 * p).cos();
    (lat, lon)
}

/// Terrain on a regular north-east grid of nodes, with central-difference derivative
/// tables and bicubic Hermite interpolation.
#[derive(Clone, Debug, PartialEq)]
pub struct GridTerrain {
    /// North of node row 0 (the southernmost), m.
    north0_m: f64,
    /// East of node column 0 (the westernmost), m.
    east0_m: f64,
    /// Node spacing north, m.
    dn_m: f64,
    /// Node spacing east, m.
    de_m: f64,
    rows: usize,
    cols: usize,
    /// Per node [f, f_n·dn, f_e·de, f_ne·dn·de] (derivatives scaled to the unit cell).
    nodes: Vec<[f64; 4]>,
}

impl GridTerrain {
    /// Builds terrain from a parsed grid: georeference, smooth, differentiate, crop.
    ///
    /// # Errors
    /// [`GridError::CropTooSmall`], [`GridError::BadOption`],
    /// [`GridError::HeightOutOfRange`] or, for a grid not made by [`AsciiGrid::parse`],
    /// [`GridError::Malformed`].
    pub fn new(
        grid: &AsciiGrid,
        geo: GeoReference,
        opt: &GridOptions,
    ) -> Result<GridTerrain, GridError> {
        // `parse` gives only grids that pass these; a grid built in code (the planner's
        // altitude maps) may not.
        if grid.nrows < 2 || grid.ncols < 2 {
            return Err(GridError::Malformed("fewer than 2 rows or columns"));
        }
        if grid.values.len() != grid.nrows.saturating_mul(grid.ncols) {
            return Err(GridError::Malformed("not nrows × ncols values"));
        }
        if !(grid.cellsize > 0.0 && grid.cellsize.is_finite()) {
            return Err(GridError::Malformed("cell size not a positive number"));
        }
        if !(grid.xll_corner.is_finite() && grid.yll_corner.is_finite()) {
            return Err(GridError::Malformed("corner not finite"));
        }
        if !(opt.smoothing_sigma_m >= 0.0 && opt.smoothing_sigma_m.is_finite()) {
            return Err(GridError::BadOption("smoothing_sigma_m"));
        }
        if !(opt.value_unit_m > 0.0 && opt.value_unit_m.is_finite()) {
            return Err(GridError::BadOption("value_unit_m"));
        }
        let (rows, cols) = (grid.nrows, grid.ncols);
        let cs = grid.cellsize;
        // node (i, j): i = 0 southernmost row, j = 0 westernmost column
        let (north0, east0, dn, de) = match geo {
            GeoReference::Geographic {
                origin_lat_deg,
                origin_lon_deg,
            } => {
                if !(origin_lat_deg.abs() < 89.0 && origin_lon_deg.is_finite()) {
                    return Err(GridError::BadOption("origin"));
                }
                let (mlat, mlon) = metres_per_degree(origin_lat_deg);
                (
                    (grid.yll_corner + 0.5 * cs - origin_lat_deg) * mlat,
                    (grid.xll_corner + 0.5 * cs - origin_lon_deg) * mlon,
                    cs * mlat,
                    cs * mlon,
                )
            }
            GeoReference::Projected {
                origin_north_m,
                origin_east_m,
            } => (
                grid.yll_corner + 0.5 * cs - origin_north_m,
                grid.xll_corner + 0.5 * cs - origin_east_m,
                cs,
                cs,
            ),
        };
        let mut f = vec![0.0; rows * cols];
        for i in 0..rows {
            for j in 0..cols {
                let metres = grid.at(rows - 1 - i, j) * opt.value_unit_m;
                if !(metres.abs() <= MAX_HEIGHT_M) {
                    return Err(GridError::HeightOutOfRange {
                        row: rows - i,
                        column: j + 1,
                        metres,
                    });
                }
                f[i * cols + j] = metres;
            }
        }
        if opt.smoothing_sigma_m > 0.0 {
            f = smooth(
                &f,
                rows,
                cols,
                opt.smoothing_sigma_m / dn,
                opt.smoothing_sigma_m / de,
            );
        }
        let fn_ = diff(&f, rows, cols, true);
        let fe = diff(&f, rows, cols, false);
        let fne = diff(&fn_, rows, cols, false);
        // crop
        let (mut i0, mut i1, mut j0, mut j1) = (0, rows - 1, 0, cols - 1);
        if let Some(c) = opt.crop {
            let lo_i = ((c.north_min_m - north0) / dn).ceil().max(0.0);
            let hi_i = ((c.north_max_m - north0) / dn)
                .floor()
                .min((rows - 1) as f64);
            let lo_j = ((c.east_min_m - east0) / de).ceil().max(0.0);
            let hi_j = ((c.east_max_m - east0) / de).floor().min((cols - 1) as f64);
            if !(hi_i - lo_i >= 3.0 && hi_j - lo_j >= 3.0) {
                return Err(GridError::CropTooSmall {
                    rows: (hi_i - lo_i + 1.0).max(0.0) as usize,
                    cols: (hi_j - lo_j + 1.0).max(0.0) as usize,
                });
            }
            (i0, i1, j0, j1) = (lo_i as usize, hi_i as usize, lo_j as usize, hi_j as usize);
        }
        let (nr, nc) = (i1 - i0 + 1, j1 - j0 + 1);
        let mut nodes = Vec::with_capacity(nr * nc);
        for i in i0..=i1 {
            for j in j0..=j1 {
                let k = i * cols + j;
                nodes.push([f[k], fn_[k], fe[k], fne[k]]);
            }
        }
        Ok(GridTerrain {
            north0_m: north0 + i0 as f64 * dn,
            east0_m: east0 + j0 as f64 * de,
            dn_m: dn,
            de_m: de,
            rows: nr,
            cols: nc,
            nodes,
        })
    }

    /// Node spacing (north, east), m.
    #[must_use]
    pub fn spacing_m(&self) -> (f64, f64) {
        (self.dn_m, self.de_m)
    }

    /// Nodes (rows north, columns east).
    #[must_use]
    pub fn shape(&self) -> (usize, usize) {
        (self.rows, self.cols)
    }

    /// Height at node (i, j), i from the south, j from the west (after smoothing).
    #[must_use]
    pub fn node_height_m(&self, i: usize, j: usize) -> Option<f64> {
        (i < self.rows && j < self.cols).then(|| self.nodes[i * self.cols + j][0])
    }

    /// Lowest and highest node height, m.
    #[must_use]
    pub fn height_range_m(&self) -> (f64, f64) {
        self.nodes
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), n| {
                (lo.min(n[0]), hi.max(n[0]))
            })
    }
}

/// Separable Gaussian smoothing with renormalised weights at the edges.
fn smooth(f: &[f64], rows: usize, cols: usize, sig_i: f64, sig_j: f64) -> Vec<f64> {
    // Taps further than the grid is long never meet a node, so the radius stops there:
    // the same result, and a sigma of many cells (a fine grid) cannot ask for a kernel
    // larger than memory.
    let longest = rows.max(cols);
    let kernel = |s: f64| -> Vec<f64> {
        let r = ((3.0 * s).ceil().max(1.0) as usize).min(longest);
        (0..=2 * r)
            .map(|k| {
                let d = k as f64 - r as f64;
                (-0.5 * d * d / (s * s)).exp()
            })
            .collect()
    };
    let pass = |src: &[f64], along_rows: bool, ker: &[f64]| -> Vec<f64> {
        let r = (ker.len() / 2) as isize;
        let mut out = vec![0.0; src.len()];
        for i in 0..rows {
            for j in 0..cols {
                let (mut acc, mut wsum) = (0.0, 0.0);
                for (k, w) in ker.iter().enumerate() {
                    let d = k as isize - r;
                    let (ii, jj) = if along_rows {
                        (i as isize + d, j as isize)
                    } else {
                        (i as isize, j as isize + d)
                    };
                    if ii >= 0 && jj >= 0 && (ii as usize) < rows && (jj as usize) < cols {
                        acc += w * src[ii as usize * cols + jj as usize];
                        wsum += w;
                    }
                }
                out[i * cols + j] = acc / wsum;
            }
        }
        out
    };
    let a = pass(f, true, &kernel(sig_i.max(1e-9)));
    pass(&a, false, &kernel(sig_j.max(1e-9)))
}

/// Central differences per node index along rows (north) or columns (east), one-sided
/// at the edges: the derivative times the node spacing, as the unit-cell patches want.
fn diff(f: &[f64], rows: usize, cols: usize, north: bool) -> Vec<f64> {
    let mut out = vec![0.0; f.len()];
    for i in 0..rows {
        for j in 0..cols {
            let (n, k) = if north { (rows, i) } else { (cols, j) };
            let at = |m: usize| {
                if north {
                    f[m * cols + j]
                } else {
                    f[i * cols + m]
                }
            };
            out[i * cols + j] = if k == 0 {
                at(1) - at(0)
            } else if k == n - 1 {
                at(n - 1) - at(n - 2)
            } else {
                0.5 * (at(k + 1) - at(k - 1))
            };
        }
    }
    out
}

/// Hermite basis on [0, 1]: values, first and second derivatives of
/// [h00 (value at 0), h01 (value at 1), h10 (slope at 0), h11 (slope at 1)].
fn basis(u: f64) -> ([f64; 4], [f64; 4], [f64; 4]) {
    let u2 = u * u;
    let u3 = u2 * u;
    (
        [
            2.0 * u3 - 3.0 * u2 + 1.0,
            -2.0 * u3 + 3.0 * u2,
            u3 - 2.0 * u2 + u,
            u3 - u2,
        ],
        [
            6.0 * u2 - 6.0 * u,
            -6.0 * u2 + 6.0 * u,
            3.0 * u2 - 4.0 * u + 1.0,
            3.0 * u2 - 2.0 * u,
        ],
        [
            12.0 * u - 6.0,
            -12.0 * u + 6.0,
            6.0 * u - 4.0,
            6.0 * u - 2.0,
        ],
    )
}

impl Terrain for GridTerrain {
    fn sample(&self, north_m: f64, east_m: f64) -> TerrainSample {
        let gi = ((north_m - self.north0_m) / self.dn_m).clamp(0.0, (self.rows - 1) as f64);
        let gj = ((east_m - self.east0_m) / self.de_m).clamp(0.0, (self.cols - 1) as f64);
        let i = (gi.floor() as usize).min(self.rows - 2);
        let j = (gj.floor() as usize).min(self.cols - 2);
        let (u, v) = (gi - i as f64, gj - j as f64);
        let (hu, du, ddu) = basis(u);
        let (hv, dv, ddv) = basis(v);
        let mut acc = [0.0f64; 6]; // f, f_u, f_v, f_uu, f_uv, f_vv
        for a in 0..2 {
            for b in 0..2 {
                let nd = &self.nodes[(i + a) * self.cols + j + b];
                // value and slope basis indices for this corner
                let (va, sa) = (a, 2 + a);
                let (vb, sb) = (b, 2 + b);
                let terms = [
                    (va, vb, nd[0]),
                    (sa, vb, nd[1]),
                    (va, sb, nd[2]),
                    (sa, sb, nd[3]),
                ];
                for (bu, bv, c) in terms {
                    acc[0] += c * hu[bu] * hv[bv];
                    acc[1] += c * du[bu] * hv[bv];
                    acc[2] += c * hu[bu] * dv[bv];
                    acc[3] += c * ddu[bu] * hv[bv];
                    acc[4] += c * du[bu] * dv[bv];
                    acc[5] += c * hu[bu] * ddv[bv];
                }
            }
        }
        let (dn, de) = (self.dn_m, self.de_m);
        TerrainSample {
            f: acc[0],
            fx: acc[1] / dn,
            fy: acc[2] / de,
            fxx: acc[3] / (dn * dn),
            fxy: acc[4] / (dn * de),
            fyy: acc[5] / (de * de),
        }
    }

    fn extent(&self) -> Option<Extent> {
        Some(Extent {
            north_min_m: self.north0_m,
            north_max_m: self.north0_m + (self.rows - 1) as f64 * self.dn_m,
            east_min_m: self.east0_m,
            east_max_m: self.east0_m + (self.cols - 1) as f64 * self.de_m,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn grid_text(rows: usize, cols: usize, f: impl Fn(usize, usize) -> f64) -> String {
        let mut s = format!(
            "ncols {cols}\nnrows {rows}\nxllcorner -84.0\nyllcorner 36.0\ncellsize 0.001\nNODATA_value -9999\n"
        );
        for r in 0..rows {
            let row: Vec<String> = (0..cols).map(|c| format!("{}", f(r, c))).collect();
            s.push_str(&row.join(" "));
            s.push('\n');
        }
        s
    }

    #[test]
    fn parses_header_and_rows_north_first() {
        let t = grid_text(3, 4, |r, c| (10 * r + c) as f64);
        let g = AsciiGrid::parse(&t).unwrap_or_else(|e| panic!("{e}"));
        assert_eq!((g.nrows, g.ncols), (3, 4));
        assert_eq!(g.at(0, 3), 3.0);
        assert_eq!(g.at(2, 0), 20.0);
    }

    /// Malformed grids are refused with the line and the reason.
    #[test]
    fn refuses_malformed_grids_with_line_and_reason() {
        let good = grid_text(4, 4, |r, c| (r + c) as f64);
        let cases: Vec<(String, usize, &str)> = vec![
            (good.replace("ncols 4\n", ""), 6, "ncols"),
            (good.replace("cellsize 0.001", "cellsize -1"), 5, "positive"),
            (
                good.replace("cellsize 0.001", "cellsize abc"),
                5,
                "positive",
            ),
            (good.replace("nrows 4", "nrows 4 5"), 2, "key value"),
            (good.replace("NODATA_value", "nodatum"), 6, "unknown header"),
            (good.replacen("0 1 2 3", "0 1 2", 1), 7, "row has 3 values"),
            (
                good.replacen("1 2 3 4", "1 2 x 4", 1),
                8,
                "\"x\" is not a number",
            ),
            (good.replacen("3 4 5 6", "3 4 -9999 6", 1), 10, "NODATA"),
            (good.replace("nrows 4", "nrows 5"), 10, "ends after 4 rows"),
            (good.replace("nrows 4", "nrows 3"), 10, "beyond"),
            (format!("{good}ncols 4\n"), 11, "beyond"),
        ];
        for (text, line, reason) in cases {
            let e = AsciiGrid::parse(&text)
                .err()
                .unwrap_or_else(|| panic!("accepted: {reason}"));
            let msg = e.to_string();
            assert!(
                msg.contains(&format!("line {line}")),
                "{msg} (wanted line {line})"
            );
            assert!(msg.contains(reason), "{msg} (wanted {reason})");
        }
        assert_eq!(AsciiGrid::parse(""), Err(GridError::Empty));
    }

    /// Interpolated slopes are the derivatives of the interpolated height, and the
    /// surface is C¹ across cell edges.
    #[test]
    fn hermite_interpolant_is_consistent_and_c1() {
        let t = grid_text(12, 14, |r, c| {
            let (x, y) = (r as f64 * 0.7, c as f64 * 0.5);
            100.0 + 20.0 * x.sin() * y.cos() + 3.0 * x
        });
        let g = AsciiGrid::parse(&t).unwrap_or_else(|e| panic!("{e}"));
        let geo = GeoReference::Geographic {
            origin_lat_deg: 36.005,
            origin_lon_deg: -83.995,
        };
        let opt = GridOptions {
            smoothing_sigma_m: 60.0,
            ..GridOptions::default()
        };
        let ter = GridTerrain::new(&g, geo, &opt).unwrap_or_else(|e| panic!("{e}"));
        let ex = ter.extent().unwrap_or_else(|| panic!("no extent"));
        let h = 1e-3;
        for k in 0..40 {
            let n = ex.north_min_m
                + (ex.north_max_m - ex.north_min_m) * (0.05 + 0.9 * (k as f64 * 0.618).fract());
            let e = ex.east_min_m
                + (ex.east_max_m - ex.east_min_m) * (0.05 + 0.9 * (k as f64 * 0.377).fract());
            let s = ter.sample(n, e);
            let fx = (ter.sample(n + h, e).f - ter.sample(n - h, e).f) / (2.0 * h);
            let fy = (ter.sample(n, e + h).f - ter.sample(n, e - h).f) / (2.0 * h);
            assert!((s.fx - fx).abs() < 1e-6, "fx {} vs {fx}", s.fx);
            assert!((s.fy - fy).abs() < 1e-6, "fy {} vs {fy}", s.fy);
            let fxy = (ter.sample(n, e + h).fx - ter.sample(n, e - h).fx) / (2.0 * h);
            assert!((s.fxy - fxy).abs() < 1e-6, "fxy {} vs {fxy}", s.fxy);
        }
        // continuity of f and slopes across a cell edge
        let (dn, _) = ter.spacing_m();
        let edge = ex.north_min_m + 5.0 * dn;
        let e = 0.5 * (ex.east_min_m + ex.east_max_m);
        let (a, b) = (ter.sample(edge - 1e-7, e), ter.sample(edge + 1e-7, e));
        assert!(
            (a.f - b.f).abs() < 1e-6 && (a.fx - b.fx).abs() < 1e-6 && (a.fy - b.fy).abs() < 1e-6
        );
        // nodes reproduce the smoothed grid heights
        let (i, j) = (3, 4);
        let node = ter.node_height_m(i, j).unwrap_or(f64::NAN);
        let s = ter.sample(
            ex.north_min_m + i as f64 * dn,
            ex.east_min_m + j as f64 * ter.spacing_m().1,
        );
        assert!((s.f - node).abs() < 1e-9);
    }

    #[test]
    fn georeference_and_crop() {
        let t = grid_text(10, 10, |r, _| r as f64);
        let g = AsciiGrid::parse(&t).unwrap_or_else(|e| panic!("{e}"));
        // origin at the centre of the south-west cell
        let geo = GeoReference::Geographic {
            origin_lat_deg: 36.0005,
            origin_lon_deg: -83.9995,
        };
        let ter =
            GridTerrain::new(&g, geo, &GridOptions::default()).unwrap_or_else(|e| panic!("{e}"));
        let ex = ter.extent().unwrap_or_else(|| panic!("no extent"));
        assert!(ex.north_min_m.abs() < 1e-6 && ex.east_min_m.abs() < 1e-6);
        let (mlat, mlon) = metres_per_degree(36.0005);
        assert!((ex.north_max_m - 9.0 * 0.001 * mlat).abs() < 1e-6);
        assert!((ex.east_max_m - 9.0 * 0.001 * mlon).abs() < 1e-6);
        // first row of the file is the northernmost: heights fall to the north
        assert!(ter.sample(0.0, 0.0).f > ter.sample(ex.north_max_m, 0.0).f);
        assert!(ter.sample(50.0, 50.0).fx < 0.0);
        let crop = Extent {
            north_min_m: 200.0,
            north_max_m: 700.0,
            east_min_m: 100.0,
            east_max_m: 600.0,
        };
        let c = GridTerrain::new(
            &g,
            geo,
            &GridOptions {
                crop: Some(crop),
                ..GridOptions::default()
            },
        )
        .unwrap_or_else(|e| panic!("{e}"));
        let cx = c.extent().unwrap_or_else(|| panic!("no extent"));
        assert!(cx.north_min_m >= 200.0 && cx.north_max_m <= 700.0);
        assert!(cx.east_min_m >= 100.0 && cx.east_max_m <= 600.0);
        let p = (400.0, 300.0);
        assert!((c.sample(p.0, p.1).f - ter.sample(p.0, p.1).f).abs() < 1e-9);
        let tiny = Extent {
            north_min_m: 0.0,
            north_max_m: 150.0,
            east_min_m: 0.0,
            east_max_m: 150.0,
        };
        assert!(matches!(
            GridTerrain::new(
                &g,
                geo,
                &GridOptions {
                    crop: Some(tiny),
                    ..GridOptions::default()
                }
            ),
            Err(GridError::CropTooSmall { .. })
        ));
    }

    /// Random edits of a small grid (values replaced by extremes, tokens dropped, lines
    /// broken): no input may panic, and any grid that builds into terrain gives finite
    /// heights and slopes everywhere.
    #[test]
    fn random_edits_are_refused_or_give_finite_terrain() {
        use rand::{RngExt, SeedableRng};
        let base = grid_text(5, 6, |r, c| 100.0 + 7.0 * r as f64 + 3.0 * c as f64);
        let tokens = [
            "0",
            "-1",
            "1e308",
            "-1e308",
            "1",
            "2",
            "3",
            "nan",
            "inf",
            "1e-300",
            "1e-9",
            "-9999",
            "99999999999999999999",
            "100001",
            "\n",
            "ncols",
            "cellsize",
        ];
        let geos = [
            GeoReference::Projected {
                origin_north_m: 0.0,
                origin_east_m: 0.0,
            },
            GeoReference::Geographic {
                origin_lat_deg: 36.0,
                origin_lon_deg: -84.0,
            },
        ];
        let opts = [
            GridOptions::default(),
            GridOptions {
                smoothing_sigma_m: 20.0,
                ..Default::default()
            },
            GridOptions {
                value_unit_m: 1e300,
                ..Default::default()
            },
        ];
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        let (mut built, mut refused) = (0, 0);
        for _ in 0..20_000 {
            let mut t: Vec<String> = base.split(' ').map(str::to_owned).collect();
            for _ in 0..rng.random_range(1..4) {
                let i = rng.random_range(0..t.len());
                let tok = tokens[rng.random_range(0..tokens.len())].replace("\\n", "\n");
                if rng.random_bool(0.2) {
                    t.remove(i);
                } else {
                    let nl = if t[i].ends_with('\n') { "\n" } else { "" };
                    t[i] = format!("{tok}{nl}");
                }
            }
            let text = t.join(" ");
            let Ok(g) = AsciiGrid::parse(&text) else {
                refused += 1;
                continue;
            };
            for geo in geos {
                for opt in &opts {
                    let Ok(ter) = GridTerrain::new(&g, geo, opt) else {
                        refused += 1;
                        continue;
                    };
                    built += 1;
                    for (n, e) in [(0.0, 0.0), (50.0, 60.0), (1e9, -1e9)] {
                        let s = ter.sample(n, e);
                        let all = [s.f, s.fx, s.fy, s.fxx, s.fxy, s.fyy];
                        assert!(
                            all.iter().all(|v| v.is_finite()),
                            "{s:?} at {n}, {e}:\n{text}"
                        );
                    }
                }
            }
        }
        assert!(
            built > 1000 && refused > 1000,
            "{built} built, {refused} refused"
        );
        // The extremes are refused by where they are.
        let t = grid_text(5, 6, |r, c| if (r, c) == (2, 3) { -1e308 } else { 1.0 });
        let g = AsciiGrid::parse(&t).expect("finite numbers parse");
        let e = GridTerrain::new(&g, geos[0], &GridOptions::default()).expect_err("refused");
        assert_eq!(
            e,
            GridError::HeightOutOfRange {
                row: 3,
                column: 4,
                metres: -1e308
            }
        );
        assert!(
            e.to_string()
                .starts_with("data row 3, value 4: height -1e308 m"),
            "{e}"
        );
        // A smoothing many cells wide (here 2e301 cells) is the plain mean, not a kernel
        // the size of memory.
        let t =
            grid_text(4, 4, |r, c| (r * 4 + c) as f64).replace("cellsize 0.001", "cellsize 1e-300");
        let g = AsciiGrid::parse(&t).expect("parses");
        let opt = GridOptions {
            smoothing_sigma_m: 20.0,
            ..Default::default()
        };
        let ter = GridTerrain::new(&g, geos[0], &opt).expect("builds");
        for (i, j) in [(0, 0), (1, 2), (3, 3)] {
            let h = ter.node_height_m(i, j).expect("a node");
            assert!((h - 7.5).abs() < 1e-9, "node ({i}, {j}): {h}");
        }
    }

    /// Grids built in code (as the planner builds one from an altitude map) that no file
    /// could give are refused, not a panic.
    #[test]
    fn grids_built_in_code_are_checked() {
        let good = AsciiGrid {
            ncols: 4,
            nrows: 4,
            xll_corner: 0.0,
            yll_corner: 0.0,
            cellsize: 30.0,
            values: vec![1.0; 16],
        };
        let geo = GeoReference::Projected {
            origin_north_m: 0.0,
            origin_east_m: 0.0,
        };
        let opt = GridOptions::default();
        assert!(GridTerrain::new(&good, geo, &opt).is_ok());
        let bad = [
            AsciiGrid {
                nrows: 0,
                values: vec![],
                ..good.clone()
            },
            AsciiGrid {
                ncols: 1,
                values: vec![1.0; 4],
                ..good.clone()
            },
            AsciiGrid {
                values: vec![1.0; 15],
                ..good.clone()
            },
            AsciiGrid {
                cellsize: 0.0,
                ..good.clone()
            },
            AsciiGrid {
                cellsize: f64::NAN,
                ..good.clone()
            },
            AsciiGrid {
                xll_corner: f64::INFINITY,
                ..good.clone()
            },
        ];
        for g in &bad {
            let e = GridTerrain::new(g, geo, &opt).expect_err("refused");
            assert!(matches!(e, GridError::Malformed(_)), "{e}");
        }
    }
}
