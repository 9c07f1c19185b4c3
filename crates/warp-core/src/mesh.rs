//! Collision geometry from mesh files: reading STL / OBJ vertices, convex hulls, simplifying a hull to a
//! vertex budget, and the mass properties of a convex solid.
//!
//! Everything here is f64 (`nalgebra`). The quickhull itself is parry's (f32, glam types); its output
//! vertices are mapped back to the caller's exact f64 input points, so a hull's vertices are always a
//! subset of its input.
//!
//! **Hull simplification** ([`ConvexHull::simplified`]) keeps at most `budget` of the hull's own vertices:
//! it starts from the quickhull initial simplex and greedily adds the vertex farthest outside the current
//! sub-hull (largest facet-plane distance), then re-hulls. The result is contained in the full hull, so
//! its only error is shrinkage, measured by the Hausdorff distance [`hausdorff_distance`] (for convex
//! polytopes it is attained at a vertex and computed exactly here). Measured on the 11 O6 finger-link
//! meshes (test `mesh_o6_link_hull_simplification_report`; full hulls of 610–1500 vertices), the worst
//! shrink and the least volume kept are:
//!
//! | budget | worst Hausdorff (link) | volume kept |
//! |---|---|---|
//! | 32 | 1.46 mm (thumb_metacarpals) | ≥ 87.8 % |
//! | 48 (default) | 0.92 mm (thumb_metacarpals) | ≥ 92.3 % |
//! | 64 | 0.57 mm (thumb_metacarpals) | ≥ 94.7 % |
//! | 255 (PhysX cap) | 0.12 mm (thumb_metacarpals) | ≥ 99.2 % |
//!
//! Choosing by exact point-to-hull distance instead of plane distance was tried once, in Python, on two
//! links: it gave the same shrink at 48 vertices and a slightly worse one at 32, so the cheaper criterion
//! stays.

use std::collections::{HashMap, HashSet};
use std::path::Path;

use nalgebra::{Matrix3, Point3, Vector3};

use crate::error::{Error, Result};

/// Default vertex budget of a simplified collision hull. Far cheaper than the full finger hulls
/// (597–1516 vertices, o6-hand.md) and well under PhysX's cap.
pub const DEFAULT_HULL_BUDGET: usize = 48;
/// PhysX caps a convex hull at 255 vertices (task-spec §3.1); what Isaac Gym effectively collided with.
pub const PHYSX_MAX_HULL_VERTICES: usize = 255;
/// The smallest budget that can hold a solid (a tetrahedron).
pub const MIN_HULL_BUDGET: usize = 4;

/// Relative volume below which a point set is treated as flat (coplanar / collinear): volume / diag³.
const FLAT_RELATIVE_VOLUME: f64 = 1e-9;
/// Geometric tolerance of a hull, relative to its bounding-box diagonal. parry's quickhull works in f32, so
/// its facets are exact only to about this (measured on the O6 link meshes: input points at most 5e−8 m
/// outside facet planes, ≈1e−6 of a 5 cm link); 1e−5 is 0.5 µm on a finger link, far below any contact
/// scale.
pub const HULL_RELATIVE_TOLERANCE: f64 = 1e-5;

// ------------------------------------------------------------------------------------------------
// Reading mesh files
// ------------------------------------------------------------------------------------------------

/// Reads the vertices of a mesh file, dispatching on its extension (`.stl` binary or ASCII, `.obj`),
/// case-insensitively. Errors name the file.
pub fn read_points(path: &Path) -> Result<Vec<Point3<f64>>> {
    let ext = path.extension().and_then(|e| e.to_str()).map(str::to_ascii_lowercase);
    match ext.as_deref() {
        Some("stl") => read_stl(path),
        Some("obj") => read_obj(path),
        _ => Err(Error::parse(
            path,
            "unsupported mesh format (expected a .stl or .obj file)",
        )),
    }
}

/// Reads the (deduplicated) vertices of a binary or ASCII STL file.
///
/// Binary is recognised by its size (84 + 50·n bytes for the n triangles its header declares), not by
/// the "solid" prefix, because CAD exporters often write "solid" into binary headers.
pub fn read_stl(path: &Path) -> Result<Vec<Point3<f64>>> {
    let bytes = std::fs::read(path).map_err(|e| Error::io(path, format!("cannot read STL: {e}")))?;
    parse_stl(&bytes, path)
}

fn parse_stl(bytes: &[u8], path: &Path) -> Result<Vec<Point3<f64>>> {
    const HEADER: usize = 84;
    const TRIANGLE: usize = 50;
    let binary_count = (bytes.len() >= HEADER)
        .then(|| u32::from_le_bytes([bytes[80], bytes[81], bytes[82], bytes[83]]) as usize)
        .filter(|&n| HEADER + TRIANGLE * n == bytes.len());
    let mut points = Vec::new();
    let mut seen: HashSet<[u32; 3]> = HashSet::new();
    let mut push = |v: [f32; 3], points: &mut Vec<Point3<f64>>| -> Result<()> {
        if !v.iter().all(|c| c.is_finite()) {
            return Err(Error::parse(path, format!("non-finite STL vertex {v:?}")));
        }
        if seen.insert(v.map(f32::to_bits)) {
            points.push(Point3::new(v[0] as f64, v[1] as f64, v[2] as f64));
        }
        Ok(())
    };
    if let Some(n) = binary_count {
        for t in 0..n {
            let tri = &bytes[HEADER + TRIANGLE * t..HEADER + TRIANGLE * (t + 1)];
            for k in 0..3 {
                let at = 12 + 12 * k; // skip the facet normal
                let c = |j: usize| f32::from_le_bytes(tri[at + 4 * j..at + 4 * j + 4].try_into().unwrap());
                push([c(0), c(1), c(2)], &mut points)?;
            }
        }
    } else if bytes.starts_with(b"solid") {
        let mesh = stl_io::read_stl(&mut std::io::Cursor::new(bytes))
            .map_err(|e| Error::parse(path, format!("malformed ASCII STL: {e}")))?;
        for v in mesh.vertices {
            push(v.0, &mut points)?;
        }
    } else {
        return Err(Error::parse(
            path,
            format!(
                "not an STL file: {} bytes is not 84 + 50·n for a binary STL, and it does not start with \"solid\"",
                bytes.len()
            ),
        ));
    }
    if points.is_empty() {
        return Err(Error::parse(path, "STL file has no triangles"));
    }
    Ok(points)
}

/// Reads the vertices (`v x y z [w]` lines) of a Wavefront OBJ file. Every other statement (faces,
/// normals, texture coordinates, groups, materials) is ignored: hulls need only the points.
pub fn read_obj(path: &Path) -> Result<Vec<Point3<f64>>> {
    let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, format!("cannot read OBJ: {e}")))?;
    parse_obj(&text, path)
}

fn parse_obj(text: &str, path: &Path) -> Result<Vec<Point3<f64>>> {
    let mut points = Vec::new();
    for (lineno, line) in text.lines().enumerate() {
        let line = line.split('#').next().unwrap_or("");
        let mut tokens = line.split_whitespace();
        if tokens.next() != Some("v") {
            continue;
        }
        let coords: Vec<&str> = tokens.collect();
        let bad = |why: &str| {
            Error::parse(
                path,
                format!("line {}: malformed vertex '{}': {why}", lineno + 1, line.trim()),
            )
        };
        // `v x y z`, optionally followed by w or by r g b vertex colours: the first three are the position.
        if coords.len() < 3 {
            return Err(bad("expected 3 coordinates"));
        }
        let mut p = [0.0; 3];
        for (k, c) in coords[..3].iter().enumerate() {
            p[k] = c.parse::<f64>().map_err(|_| bad(&format!("'{c}' is not a number")))?;
            if !p[k].is_finite() {
                return Err(bad("non-finite coordinate"));
            }
        }
        points.push(Point3::from(p));
    }
    if points.is_empty() {
        return Err(Error::parse(path, "OBJ file has no vertices ('v x y z' lines)"));
    }
    Ok(points)
}

/// Scales points component-wise about the origin (URDF `<mesh scale="sx sy sz">`).
pub fn scale_points(points: &[Point3<f64>], scale: &Vector3<f64>) -> Vec<Point3<f64>> {
    points
        .iter()
        .map(|p| Point3::from(p.coords.component_mul(scale)))
        .collect()
}

// ------------------------------------------------------------------------------------------------
// Convex hulls
// ------------------------------------------------------------------------------------------------

/// A convex polytope: its vertices (a subset of the points it was built from, exact f64 copies) and
/// outward-facing triangles indexing them.
#[derive(Clone, Debug)]
pub struct ConvexHull {
    points: Vec<Point3<f64>>,
    triangles: Vec<[u32; 3]>,
}

impl ConvexHull {
    /// The convex hull of `points` (at least 4 finite points spanning a volume), by parry's quickhull.
    pub fn new(points: &[Point3<f64>]) -> Result<Self> {
        if points.len() < MIN_HULL_BUDGET {
            return Err(Error::arg(
                "points",
                format!("a convex hull needs at least 4 points, got {}", points.len()),
            ));
        }
        if let Some(i) = points.iter().position(|p| !p.coords.iter().all(|c| c.is_finite())) {
            return Err(Error::arg(
                "points",
                format!("point {i} is not finite: {:?}", points[i]),
            ));
        }
        let f32_points: Vec<parry3d::math::Vector3> = points
            .iter()
            .map(|p| parry3d::math::Vector3::new(p.x as f32, p.y as f32, p.z as f32))
            .collect();
        // parry reports most failures as errors, but its quickhull has asserted on pathological inputs in
        // the past; this is a boundary to Python, so a panic there must become an error here.
        let hull = std::panic::catch_unwind(|| parry3d::transformation::try_convex_hull(&f32_points))
            .map_err(|_| Error::arg("points", "convex hull computation failed (degenerate point set)"))?
            .map_err(|e| Error::arg("points", format!("convex hull computation failed: {e}")))?;
        let (hull_f32, tris) = hull;
        // Map parry's f32 vertices back to the first input point with the same f32 image.
        let mut first_of: HashMap<[u32; 3], usize> = HashMap::with_capacity(points.len());
        for (i, p) in f32_points.iter().enumerate() {
            first_of
                .entry([p.x.to_bits(), p.y.to_bits(), p.z.to_bits()])
                .or_insert(i);
        }
        let hull_points: Vec<Point3<f64>> = hull_f32
            .iter()
            .map(|v| points[first_of[&[v.x.to_bits(), v.y.to_bits(), v.z.to_bits()]]])
            .collect();
        let mut hull = ConvexHull {
            points: hull_points,
            triangles: tris,
        };
        hull.orient_outward();
        let diag = hull.diagonal();
        let volume = hull.volume();
        if hull.triangles.len() < 4 || volume.is_nan() || volume <= FLAT_RELATIVE_VOLUME * diag.powi(3) {
            return Err(Error::arg(
                "points",
                format!("the points span no volume (coplanar or collinear; bounding-box diagonal {diag:.3e})"),
            ));
        }
        Ok(hull)
    }

    /// The hull's vertices.
    pub fn points(&self) -> &[Point3<f64>] {
        &self.points
    }

    /// The hull's triangles (indices into [`Self::points`]), counter-clockwise seen from outside.
    pub fn triangles(&self) -> &[[u32; 3]] {
        &self.triangles
    }

    fn corners(&self, t: &[u32; 3]) -> [Point3<f64>; 3] {
        t.map(|i| self.points[i as usize])
    }

    /// Mean of the vertices: strictly inside any hull with volume.
    fn vertex_mean(&self) -> Point3<f64> {
        let sum = self.points.iter().fold(Vector3::zeros(), |s, p| s + p.coords);
        Point3::from(sum / self.points.len() as f64)
    }

    fn orient_outward(&mut self) {
        let inside = self.vertex_mean();
        let points = &self.points;
        for t in &mut self.triangles {
            let [a, b, c] = t.map(|i| points[i as usize]);
            if (b - a).cross(&(c - a)).dot(&(a - inside)) < 0.0 {
                t.swap(1, 2);
            }
        }
    }

    /// Length of the bounding-box diagonal.
    pub fn diagonal(&self) -> f64 {
        let (lo, hi) = bounding_box(&self.points);
        (hi - lo).norm()
    }

    /// Absolute geometric tolerance of this hull: [`HULL_RELATIVE_TOLERANCE`] × its diagonal.
    pub fn tolerance(&self) -> f64 {
        HULL_RELATIVE_TOLERANCE * self.diagonal()
    }

    /// Outward unit normals n and offsets d of the facet planes n·x = d (degenerate slivers skipped).
    pub fn planes(&self) -> Vec<(Vector3<f64>, f64)> {
        self.triangles
            .iter()
            .filter_map(|t| {
                let [a, b, c] = self.corners(t);
                let n = (b - a).cross(&(c - a));
                let len = n.norm();
                (len > 0.0).then(|| {
                    let n = n / len;
                    (n, n.dot(&a.coords))
                })
            })
            .collect()
    }

    /// Enclosed volume.
    pub fn volume(&self) -> f64 {
        let r = self.vertex_mean();
        self.triangles
            .iter()
            .map(|t| {
                let [a, b, c] = self.corners(t);
                (a - r).dot(&(b - r).cross(&(c - r))) / 6.0
            })
            .sum()
    }

    /// Whether `p` is inside the hull or within `tolerance` outside every facet plane.
    pub fn contains(&self, p: &Point3<f64>, tolerance: f64) -> bool {
        self.planes().iter().all(|(n, d)| n.dot(&p.coords) - d <= tolerance)
    }

    /// Euclidean distance from `p` to the solid hull (0 inside).
    pub fn distance(&self, p: &Point3<f64>) -> f64 {
        self.distance_with(&self.planes(), p)
    }

    fn distance_with(&self, planes: &[(Vector3<f64>, f64)], p: &Point3<f64>) -> f64 {
        if planes.iter().all(|(n, d)| n.dot(&p.coords) - d <= 0.0) {
            return 0.0;
        }
        // Outside: the nearest point of the solid is on its boundary, the union of the triangles.
        self.triangles
            .iter()
            .map(|t| {
                let [a, b, c] = self.corners(t);
                (p - closest_point_on_triangle(p, &a, &b, &c)).norm()
            })
            .fold(f64::INFINITY, f64::min)
    }

    /// Largest distance from one of `points` to this hull (0 when all are inside).
    pub fn max_distance_from(&self, points: &[Point3<f64>]) -> f64 {
        let planes = self.planes();
        points
            .iter()
            .map(|p| self.distance_with(&planes, p))
            .fold(0.0, f64::max)
    }

    /// A hull of at most `budget` of this hull's vertices that keeps its shape (see the module docs):
    /// greedy farthest-outside-vertex insertion from the quickhull initial simplex. Returns a copy when the
    /// hull already fits the budget. The result is contained in `self`.
    ///
    /// Cost: O(budget × vertices × facets). Loading the whole official O6 hand, reading the STLs included,
    /// takes 0.24 s at budget 48 and 3.2 s at 255 (release build, this 2-core machine).
    pub fn simplified(&self, budget: usize) -> Result<ConvexHull> {
        if budget < MIN_HULL_BUDGET {
            return Err(Error::arg(
                "budget",
                format!("a hull vertex budget must be at least {MIN_HULL_BUDGET}, got {budget}"),
            ));
        }
        if self.points.len() <= budget {
            return Ok(self.clone());
        }
        let pts = &self.points;
        let tolerance = self.tolerance();
        let mut chosen = initial_simplex(pts);
        let mut is_chosen = vec![false; pts.len()];
        for &i in &chosen {
            is_chosen[i] = true;
        }
        loop {
            let sub = ConvexHull::new(&chosen.iter().map(|&i| pts[i]).collect::<Vec<_>>())?;
            if chosen.len() >= budget {
                return Ok(sub);
            }
            let planes = sub.planes();
            let farthest = (0..pts.len())
                .filter(|&i| !is_chosen[i])
                .map(|i| {
                    (
                        i,
                        planes
                            .iter()
                            .map(|(n, d)| n.dot(&pts[i].coords) - d)
                            .fold(f64::NEG_INFINITY, f64::max),
                    )
                })
                .max_by(|a, b| a.1.total_cmp(&b.1));
            match farthest {
                Some((i, outside)) if outside > tolerance => {
                    chosen.push(i);
                    is_chosen[i] = true;
                }
                _ => return Ok(sub), // every remaining vertex is inside already, up to the hull tolerance
            }
        }
    }

    /// Volume, centre of mass and inertia (about the centre of mass, in the points' frame) of the solid
    /// hull at uniform `density`. Returns (mass, com, inertia).
    pub fn mass_properties(&self, density: f64) -> Result<(f64, Point3<f64>, Matrix3<f64>)> {
        if !(density.is_finite() && density > 0.0) {
            return Err(Error::arg("density", format!("must be finite and > 0, got {density}")));
        }
        // Sum over tetrahedra (r, a, b, c) with r inside; for a tetrahedron with vertices v_i (relative to r,
        // v_0 = 0): ∫ x xᵀ dV = V/20 · (Σ v_i v_iᵀ + (Σ v_i)(Σ v_i)ᵀ).
        let r = self.vertex_mean();
        let mut volume = 0.0;
        let mut first = Vector3::zeros();
        let mut second = Matrix3::zeros();
        for t in &self.triangles {
            let [a, b, c] = self.corners(t).map(|p| p - r);
            let v = a.dot(&b.cross(&c)) / 6.0;
            let s = a + b + c;
            volume += v;
            first += v * s / 4.0;
            second += v / 20.0 * (a * a.transpose() + b * b.transpose() + c * c.transpose() + s * s.transpose());
        }
        let com = first / volume;
        let second_com = second - volume * com * com.transpose();
        let inertia = density * (Matrix3::identity() * second_com.trace() - second_com);
        Ok((density * volume, r + com, inertia))
    }
}

/// Convex hull of `points` (convenience for [`ConvexHull::new`]).
pub fn convex_hull(points: &[Point3<f64>]) -> Result<ConvexHull> {
    ConvexHull::new(points)
}

/// Mass, centre of mass and inertia about the centre of mass (in the points' frame) of the convex hull of
/// `points` at uniform `density` (kg/m³). Used for density-1000 object pieces (task-spec §5.2).
pub fn convex_mass_properties(points: &[Point3<f64>], density: f64) -> Result<(f64, Point3<f64>, Matrix3<f64>)> {
    ConvexHull::new(points)?.mass_properties(density)
}

/// Symmetric Hausdorff distance between two convex polytopes. For convex sets the farthest point of one
/// from the other is one of its vertices (distance to a convex set is a convex function), so checking the
/// vertices is exact.
pub fn hausdorff_distance(a: &ConvexHull, b: &ConvexHull) -> f64 {
    b.max_distance_from(a.points()).max(a.max_distance_from(b.points()))
}

/// Axis-aligned bounding box (min, max) of a non-empty point set.
pub fn bounding_box(points: &[Point3<f64>]) -> (Point3<f64>, Point3<f64>) {
    let mut lo = Point3::from([f64::INFINITY; 3]);
    let mut hi = Point3::from([f64::NEG_INFINITY; 3]);
    for p in points {
        lo = lo.inf(p);
        hi = hi.sup(p);
    }
    (lo, hi)
}

/// Indices of a large tetrahedron of `pts` (quickhull's initial simplex): the lowest-x point, the point
/// farthest from it, the point farthest from their line, the point farthest from their plane.
fn initial_simplex(pts: &[Point3<f64>]) -> Vec<usize> {
    let argmax = |f: &dyn Fn(&Point3<f64>) -> f64| {
        (0..pts.len())
            .max_by(|&i, &j| f(&pts[i]).total_cmp(&f(&pts[j])))
            .unwrap()
    };
    let i0 = argmax(&|p| -p.x);
    let a = pts[i0];
    let i1 = argmax(&|p| (p - a).norm_squared());
    let dir = (pts[i1] - a).normalize();
    let i2 = argmax(&|p| {
        let v = p - a;
        (v - dir * v.dot(&dir)).norm_squared()
    });
    let normal = (pts[i1] - a).cross(&(pts[i2] - a));
    let i3 = argmax(&|p| (p - a).dot(&normal).abs());
    vec![i0, i1, i2, i3]
}

/// Closest point to `p` on triangle abc (Ericson, Real-Time Collision Detection §5.1.5).
fn closest_point_on_triangle(p: &Point3<f64>, a: &Point3<f64>, b: &Point3<f64>, c: &Point3<f64>) -> Point3<f64> {
    let ab = b - a;
    let ac = c - a;
    let ap = p - a;
    let d1 = ab.dot(&ap);
    let d2 = ac.dot(&ap);
    if d1 <= 0.0 && d2 <= 0.0 {
        return *a;
    }
    let bp = p - b;
    let d3 = ab.dot(&bp);
    let d4 = ac.dot(&bp);
    if d3 >= 0.0 && d4 <= d3 {
        return *b;
    }
    let vc = d1 * d4 - d3 * d2;
    if vc <= 0.0 && d1 >= 0.0 && d3 <= 0.0 {
        return a + ab * (d1 / (d1 - d3));
    }
    let cp = p - c;
    let d5 = ab.dot(&cp);
    let d6 = ac.dot(&cp);
    if d6 >= 0.0 && d5 <= d6 {
        return *c;
    }
    let vb = d5 * d2 - d1 * d6;
    if vb <= 0.0 && d2 >= 0.0 && d6 <= 0.0 {
        return a + ac * (d2 / (d2 - d6));
    }
    let va = d3 * d6 - d5 * d4;
    if va <= 0.0 && (d4 - d3) >= 0.0 && (d5 - d6) >= 0.0 {
        return b + (c - b) * ((d4 - d3) / ((d4 - d3) + (d5 - d6)));
    }
    let denom = va + vb + vc;
    if denom == 0.0 || !denom.is_finite() {
        // Degenerate (zero-area) triangle: fall back to the nearest of its edges' endpoints.
        return *[a, b, c]
            .into_iter()
            .min_by(|x, y| (p - **x).norm().total_cmp(&(p - **y).norm()))
            .unwrap();
    }
    a + ab * (vb / denom) + ac * (vc / denom)
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use nalgebra::Rotation3;
    use proptest::prelude::*;
    use std::path::PathBuf;

    /// A file or folder of the read-only reference data (`DEXWARP_DATA`, default `<workspace>/../shared/data`).
    /// `None` (with the reason printed) when it is absent, unless `DEXWARP_REQUIRE_DATA` is set: then the
    /// test fails, so CI with the data cannot skip silently.
    pub(crate) fn reference_data(rel: &str) -> Option<PathBuf> {
        let root = std::env::var_os("DEXWARP_DATA")
            .map(PathBuf::from)
            .unwrap_or_else(|| Path::new(env!("CARGO_MANIFEST_DIR")).join("../../../shared/data"));
        let path = root.join(rel);
        if path.exists() {
            return Some(path);
        }
        let reason = format!("reference data {} is absent (set DEXWARP_DATA)", path.display());
        assert!(std::env::var_os("DEXWARP_REQUIRE_DATA").is_none(), "{reason}");
        eprintln!("SKIPPED: {reason}");
        None
    }

    /// A fresh scratch folder under the system temp dir.
    pub(crate) fn scratch_dir(tag: &str) -> PathBuf {
        use std::sync::atomic::{AtomicUsize, Ordering};
        static COUNTER: AtomicUsize = AtomicUsize::new(0);
        let dir = std::env::temp_dir().join(format!(
            "dexwarp-test-{}-{tag}-{}",
            std::process::id(),
            COUNTER.fetch_add(1, Ordering::Relaxed)
        ));
        std::fs::create_dir_all(&dir).unwrap();
        dir
    }

    fn cube_corners(lo: f64, hi: f64) -> Vec<Point3<f64>> {
        let mut v = Vec::new();
        for x in [lo, hi] {
            for y in [lo, hi] {
                for z in [lo, hi] {
                    v.push(Point3::new(x, y, z));
                }
            }
        }
        v
    }

    fn fibonacci_sphere(n: usize, radius: f64) -> Vec<Point3<f64>> {
        let golden = std::f64::consts::PI * (3.0 - 5f64.sqrt());
        (0..n)
            .map(|i| {
                let z = 1.0 - 2.0 * (i as f64 + 0.5) / n as f64;
                let r = (1.0 - z * z).sqrt();
                let a = golden * i as f64;
                Point3::new(radius * r * a.cos(), radius * r * a.sin(), radius * z)
            })
            .collect()
    }

    fn binary_stl(triangles: &[[[f32; 3]; 3]], header: &[u8]) -> Vec<u8> {
        let mut bytes = vec![0u8; 80];
        bytes[..header.len()].copy_from_slice(header);
        bytes.extend((triangles.len() as u32).to_le_bytes());
        for t in triangles {
            bytes.extend([0u8; 12]);
            for v in t {
                for c in v {
                    bytes.extend(c.to_le_bytes());
                }
            }
            bytes.extend([0u8; 2]);
        }
        bytes
    }

    const TETRA: [[[f32; 3]; 3]; 4] = [
        [[0., 0., 0.], [1., 0., 0.], [0., 1., 0.]],
        [[0., 0., 0.], [0., 0., 1.], [1., 0., 0.]],
        [[0., 0., 0.], [0., 1., 0.], [0., 0., 1.]],
        [[1., 0., 0.], [0., 0., 1.], [0., 1., 0.]],
    ];

    #[test]
    fn mesh_obj_reads_vertices_and_ignores_everything_else() {
        let text = "# comment\nmtllib x.mtl\no piece\nv 1 2 3\nvn 0 0 1\nvt 0.5 0.5\nv -1.5e-3 2 3 1.0 # w\n\
                    v\t4 5 6 0.1 0.2 0.3\nf 1 2 3\ng g\nusemtl m\n";
        let pts = parse_obj(text, Path::new("a.obj")).unwrap();
        assert_eq!(
            pts,
            vec![
                Point3::new(1., 2., 3.),
                Point3::new(-1.5e-3, 2., 3.),
                Point3::new(4., 5., 6.)
            ]
        );
    }

    #[test]
    fn mesh_obj_errors_name_file_and_line() {
        let e = parse_obj("v 1 2 3\nv 1 2\n", Path::new("dir/piece.obj"))
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("dir/piece.obj") && e.contains("line 2") && e.contains("3 coordinates"),
            "{e}"
        );
        let e = parse_obj("v 1 x 3\n", Path::new("p.obj")).unwrap_err().to_string();
        assert!(e.contains("p.obj") && e.contains("line 1") && e.contains("'x'"), "{e}");
        let e = parse_obj("v 1 nan 3\n", Path::new("p.obj")).unwrap_err().to_string();
        assert!(e.contains("non-finite"), "{e}");
        let e = parse_obj("f 1 2 3\n", Path::new("empty.obj")).unwrap_err().to_string();
        assert!(e.contains("empty.obj") && e.contains("no vertices"), "{e}");
        let e = read_obj(Path::new("/nonexistent/x.obj")).unwrap_err();
        assert!(
            matches!(e, Error::Io { .. }) && e.to_string().contains("/nonexistent/x.obj"),
            "{e}"
        );
    }

    #[test]
    fn mesh_stl_binary_ascii_and_solid_header() {
        let expected = vec![
            Point3::new(0., 0., 0.),
            Point3::new(1., 0., 0.),
            Point3::new(0., 1., 0.),
            Point3::new(0., 0., 1.),
        ];
        // Binary, deduplicated in first-seen order.
        let pts = parse_stl(&binary_stl(&TETRA, b""), Path::new("t.stl")).unwrap();
        assert_eq!(pts, expected);
        // A binary file whose header starts with "solid" (as SolidWorks writes) is still binary.
        let pts = parse_stl(&binary_stl(&TETRA, b"solid exported by CAD"), Path::new("t.stl")).unwrap();
        assert_eq!(pts, expected);
        // ASCII.
        let mut ascii = String::from("solid t\n");
        for t in TETRA {
            ascii += "facet normal 0 0 0\nouter loop\n";
            for v in t {
                ascii += &format!("vertex {} {} {}\n", v[0], v[1], v[2]);
            }
            ascii += "endloop\nendfacet\n";
        }
        ascii += "endsolid t\n";
        let mut pts = parse_stl(ascii.as_bytes(), Path::new("t.stl")).unwrap();
        pts.sort_by(|a, b| a.coords.as_slice().partial_cmp(b.coords.as_slice()).unwrap());
        let mut want = expected.clone();
        want.sort_by(|a, b| a.coords.as_slice().partial_cmp(b.coords.as_slice()).unwrap());
        assert_eq!(pts, want);
    }

    #[test]
    fn mesh_stl_errors_name_the_file() {
        let e = parse_stl(b"garbage that is no stl", Path::new("m/bad.stl"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("m/bad.stl") && e.contains("not an STL"), "{e}");
        let mut truncated = binary_stl(&TETRA, b"");
        truncated.truncate(truncated.len() - 10);
        let e = parse_stl(&truncated, Path::new("m/trunc.stl")).unwrap_err().to_string();
        assert!(e.contains("m/trunc.stl"), "{e}");
        let e = parse_stl(
            b"solid x\nfacet normal 0 0 0\nouter loop\nvertex 1 2\n",
            Path::new("m/a.stl"),
        )
        .unwrap_err()
        .to_string();
        assert!(e.contains("m/a.stl") && e.contains("ASCII"), "{e}");
        let e = read_points(Path::new("m/shape.ply")).unwrap_err().to_string();
        assert!(e.contains("m/shape.ply") && e.contains("unsupported"), "{e}");
        let dir = scratch_dir("stl");
        let file = dir.join("t.STL"); // extension matched case-insensitively
        std::fs::write(&file, binary_stl(&TETRA, b"")).unwrap();
        assert_eq!(read_points(&file).unwrap().len(), 4);
    }

    #[test]
    fn mesh_scale_points_is_componentwise() {
        let s = scale_points(&[Point3::new(1., 2., 3.)], &Vector3::new(2., -1., 0.5));
        assert_eq!(s, vec![Point3::new(2., -2., 1.5)]);
    }

    #[test]
    fn mesh_hull_of_cube_with_interior_points() {
        let mut pts = cube_corners(-1., 2.);
        pts.extend([
            Point3::new(0., 0., 0.),
            Point3::new(1., 1.5, -0.5),
            Point3::new(0.5, 0.5, 0.5),
        ]);
        let hull = ConvexHull::new(&pts).unwrap();
        assert_eq!(hull.points().len(), 8);
        assert!(hull.points().iter().all(|p| cube_corners(-1., 2.).contains(p)));
        assert!((hull.volume() - 27.0).abs() < 1e-12);
        assert_eq!(hull.triangles().len(), 12);
        assert!(hull.contains(&Point3::new(0.3, 1.9, -0.9), 0.0));
        assert!(!hull.contains(&Point3::new(0.3, 2.1, 0.0), 1e-9));
        assert_eq!(hull.distance(&Point3::new(0.0, 0.5, 0.5)), 0.0);
        assert!((hull.distance(&Point3::new(3.0, 0.5, 0.5)) - 1.0).abs() < 1e-12);
        assert!((hull.distance(&Point3::new(3.0, 3.0, 3.0)) - 3f64.sqrt()).abs() < 1e-12);
        assert!((hull.distance(&Point3::new(3.0, 3.0, 0.0)) - 2f64.sqrt()).abs() < 1e-12);
    }

    #[test]
    fn mesh_hull_rejects_bad_point_sets() {
        let e = ConvexHull::new(&cube_corners(0., 1.)[..3]).unwrap_err().to_string();
        assert!(e.starts_with("points:") && e.contains("at least 4"), "{e}");
        let flat: Vec<_> = (0..20)
            .map(|i| Point3::new(i as f64 % 5.0, (i / 5) as f64, 0.0))
            .collect();
        let e = ConvexHull::new(&flat).unwrap_err().to_string();
        assert!(e.starts_with("points:") && e.contains("no volume"), "{e}");
        let mut nan = cube_corners(0., 1.);
        nan[3].y = f64::NAN;
        let e = ConvexHull::new(&nan).unwrap_err().to_string();
        assert!(e.contains("point 3") && e.contains("not finite"), "{e}");
    }

    #[test]
    fn mesh_mass_properties_of_rotated_box() {
        let (a, b, c, rho) = (0.3, 0.1, 0.05, 1000.0);
        let rot = Rotation3::from_euler_angles(0.3, -0.7, 1.1);
        let centre = Vector3::new(0.2, -0.4, 1.0);
        let pts: Vec<_> = cube_corners(-0.5, 0.5)
            .iter()
            .map(|p| Point3::from(rot * Vector3::new(p.x * a, p.y * b, p.z * c) + centre))
            .collect();
        let (m, com, inertia) = convex_mass_properties(&pts, rho).unwrap();
        let mass = rho * a * b * c;
        assert!((m - mass).abs() < 1e-12 * mass);
        assert!((com.coords - centre).norm() < 1e-12);
        let diag = Matrix3::from_diagonal(&Vector3::new(b * b + c * c, a * a + c * c, a * a + b * b)) * (mass / 12.0);
        let expected = rot.matrix() * diag * rot.matrix().transpose();
        assert!(
            (inertia - expected).norm() < 1e-12 * expected.norm(),
            "{inertia} vs {expected}"
        );
    }

    #[test]
    fn mesh_mass_properties_of_sphere_and_against_parry() {
        let (r, rho) = (0.04, 1000.0);
        let centre = Vector3::new(0.01, 0.02, -0.03);
        let pts: Vec<_> = fibonacci_sphere(4000, r).iter().map(|p| p + centre).collect();
        let (m, com, inertia) = convex_mass_properties(&pts, rho).unwrap();
        let mass = rho * 4.0 / 3.0 * std::f64::consts::PI * r.powi(3);
        // An inscribed polytope of 4000 vertices: volume within 0.2 %, inertia within 0.5 %.
        assert!((m / mass - 1.0).abs() < 2e-3, "mass {m} vs {mass}");
        assert!((com.coords - centre).norm() < 1e-5 * r);
        let i_sphere = 0.4 * mass * r * r;
        for k in 0..3 {
            assert!(
                (inertia[(k, k)] / i_sphere - 1.0).abs() < 5e-3,
                "I[{k}{k}] {} vs {i_sphere}",
                inertia[(k, k)]
            );
        }
        assert!((inertia - Matrix3::from_diagonal(&inertia.diagonal())).norm() < 1e-3 * i_sphere);

        // Independent implementation: parry's trimesh mass properties on the same hull (f32).
        let hull = ConvexHull::new(
            &fibonacci_sphere(300, 1.0)
                .iter()
                .map(|p| Point3::new(p.x * 0.02, p.y * 0.05, p.z * 0.03 + 0.01))
                .collect::<Vec<_>>(),
        )
        .unwrap();
        let (m, com, inertia) = hull.mass_properties(rho).unwrap();
        let verts: Vec<_> = hull
            .points()
            .iter()
            .map(|p| parry3d::math::Vector3::new(p.x as f32, p.y as f32, p.z as f32))
            .collect();
        let parry =
            parry3d::mass_properties::MassProperties::from_convex_polyhedron(rho as f32, &verts, hull.triangles());
        assert!((parry.mass() as f64 / m - 1.0).abs() < 1e-4, "{} vs {m}", parry.mass());
        let pc = parry.local_com;
        assert!((Vector3::new(pc.x as f64, pc.y as f64, pc.z as f64) - com.coords).norm() < 1e-6);
        let pi = parry.reconstruct_inertia_matrix();
        let pi = Matrix3::from_fn(|r, c| pi.col(c)[r] as f64);
        assert!((pi - inertia).norm() < 1e-3 * inertia.norm(), "{pi} vs {inertia}");
    }

    #[test]
    fn mesh_mass_properties_reject_bad_density() {
        for d in [0.0, -1.0, f64::NAN, f64::INFINITY] {
            let e = convex_mass_properties(&cube_corners(0., 1.), d)
                .unwrap_err()
                .to_string();
            assert!(e.starts_with("density:"), "{e}");
        }
    }

    #[test]
    fn mesh_simplified_sphere_is_nested_and_converges() {
        let full = ConvexHull::new(&fibonacci_sphere(600, 1.0)).unwrap();
        assert_eq!(full.points().len(), 600);
        let mut last = f64::INFINITY;
        for budget in [4, 8, 16, 32, 64, 128, 255] {
            let s = full.simplified(budget).unwrap();
            assert!(s.points().len() <= budget && s.points().len() >= 4);
            let h = hausdorff_distance(&full, &s);
            // Nested greedy insertion: a larger budget never shrinks the hull more.
            assert!(h <= last + full.tolerance(), "budget {budget}: {h} > {last}");
            last = h;
        }
        // 255 well-spread vertices of a unit sphere: within 4 % of the radius.
        assert!(last < 0.04, "{last}");
        assert!(full.simplified(3).unwrap_err().to_string().starts_with("budget:"));
        assert_eq!(full.simplified(600).unwrap().points().len(), 600);
    }

    #[test]
    fn mesh_simplified_box_keeps_its_corners() {
        // A densely sampled box surface: its hull is the 8 corners (+ coplanar face points parry may keep);
        // any budget ≥ 8 reproduces it exactly.
        let mut pts = cube_corners(0.0, 1.0);
        for i in 0..30 {
            let t = i as f64 / 29.0;
            pts.extend([
                Point3::new(t, 0.3, 0.0),
                Point3::new(1.0, t, 0.7),
                Point3::new(0.2, 1.0, t),
            ]);
        }
        let full = ConvexHull::new(&pts).unwrap();
        let s = full.simplified(8).unwrap();
        assert!(hausdorff_distance(&full, &s) < 1e-12);
        assert!((s.volume() - 1.0).abs() < 1e-12);
    }

    /// The simplified-hull numbers for each O6 link mesh (the report's table).
    #[test]
    fn mesh_o6_link_hull_simplification_report() {
        let Some(dir) = reference_data("linkerhand_o6/right/meshes") else {
            return;
        };
        let mut files: Vec<_> = std::fs::read_dir(&dir).unwrap().map(|e| e.unwrap().path()).collect();
        files.sort();
        assert_eq!(files.len(), 11);
        eprintln!(
            "{:<28} {:>5}  Hausdorff mm (volume kept %) at budget 32 / 48 / 64 / 255",
            "mesh", "hull"
        );
        let mut worst = [0.0f64; 4];
        for file in &files {
            let full = ConvexHull::new(&read_points(file).unwrap()).unwrap();
            let mut row = format!(
                "{:<28} {:>5}",
                file.file_name().unwrap().to_string_lossy(),
                full.points().len()
            );
            for (k, budget) in [32, 48, 64, 255].into_iter().enumerate() {
                let s = full.simplified(budget).unwrap();
                assert!(s.points().len() <= budget);
                assert!(
                    s.points()
                        .iter()
                        .all(|p| full.contains(p, full.tolerance()) && full.points().contains(p))
                );
                let h = hausdorff_distance(&full, &s);
                worst[k] = worst[k].max(h);
                row += &format!("  {:.3} ({:.1})", h * 1e3, 100.0 * s.volume() / full.volume());
            }
            eprintln!("{row}");
        }
        eprintln!("worst Hausdorff mm: {:?}", worst.map(|h| (h * 1e6).round() / 1e3));
        // The documented worst cases (module docs): 1.46 / 0.92 / 0.57 / 0.12 mm.
        assert!(
            worst[0] < 1.5e-3 && worst[1] < 0.95e-3 && worst[2] < 0.6e-3 && worst[3] < 0.125e-3,
            "{worst:?}"
        );
    }

    fn cloud() -> impl Strategy<Value = Vec<Point3<f64>>> {
        prop::collection::vec((-1.0f64..1.0, -1.0f64..1.0, -1.0f64..1.0), 5..150).prop_map(|v| {
            v.into_iter()
                .map(|(x, y, z)| Point3::new(x, y * 0.5, z * 2.0))
                .collect()
        })
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(200))]

        /// The simplifier on random clouds: within budget, vertices taken from the full hull, contained in
        /// it, and containing the input centroid whenever the centroid is deeper inside the full hull than
        /// the simplification's Hausdorff shrink (a convex subset within Hausdorff h of a convex set
        /// contains every point of depth > h).
        #[test]
        fn mesh_simplified_hull_invariants(points in cloud(), budget in 4usize..40) {
            let full = match ConvexHull::new(&points) {
                Ok(h) => h,
                Err(e) => { prop_assert!(e.to_string().starts_with("points:")); return Ok(()); }
            };
            let s = full.simplified(budget).unwrap();
            prop_assert!(s.points().len() <= budget);
            prop_assert!(s.points().len() >= 4);
            for p in s.points() {
                prop_assert!(full.points().contains(p), "{p} is not a vertex of the full hull");
                prop_assert!(full.contains(p, full.tolerance()));
            }
            prop_assert!(s.volume() <= full.volume() * (1.0 + 1e-5));
            let centroid = Point3::from(points.iter().fold(Vector3::zeros(), |a, p| a + p.coords) / points.len() as f64);
            let depth = full.planes().iter().map(|(n, d)| d - n.dot(&centroid.coords)).fold(f64::INFINITY, f64::min);
            let h = hausdorff_distance(&full, &s);
            if depth > h + full.tolerance() {
                prop_assert!(s.contains(&centroid, s.tolerance()), "depth {depth}, shrink {h}");
            }
            if full.points().len() <= budget {
                prop_assert!(h == 0.0 && s.points().len() == full.points().len());
            }
        }

        /// Mass properties move with the points: translating and rotating the points transforms com and
        /// inertia accordingly (I' = R I Rᵀ), up to the hull's tolerance: a point within `tolerance()` of a
        /// facet may be a vertex in one frame and not in the other, which changes the mass by at most the
        /// tolerance-thick skin over the surface (≤ ρ · tol · π · diagonal², the bounding sphere's area).
        #[test]
        fn mesh_mass_properties_are_frame_covariant(points in cloud(), angles in (-3.0f64..3.0, -1.5f64..1.5, -3.0f64..3.0), t in (-1.0f64..1.0, -1.0f64..1.0, -1.0f64..1.0)) {
            let Ok((m, com, inertia)) = convex_mass_properties(&points, 500.0) else { return Ok(()) };
            let hull = ConvexHull::new(&points).unwrap();
            let diag = hull.diagonal();
            let skin = 500.0 * hull.tolerance() * std::f64::consts::PI * diag * diag;
            let rot = Rotation3::from_euler_angles(angles.0, angles.1, angles.2);
            let shift = Vector3::new(t.0, t.1, t.2);
            let moved: Vec<_> = points.iter().map(|p| rot * p + shift).collect();
            let (m2, com2, inertia2) = convex_mass_properties(&moved, 500.0).unwrap();
            prop_assert!((m2 - m).abs() <= skin + 1e-9 * m, "mass {m} vs {m2}, skin {skin}");
            prop_assert!((com2 - (rot * com + shift)).norm() <= skin * diag / m + 1e-9);
            let expected = rot.matrix() * inertia * rot.matrix().transpose();
            prop_assert!((inertia2 - expected).norm() <= skin * diag * diag + 1e-9 * expected.norm());
        }
    }
}
