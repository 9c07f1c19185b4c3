//! [`ObjectSet`]: the objects an engine can simulate, registered by name. Each is a set of convex pieces
//! (a CoACD decomposition, in the normalised mesh frame) plus surface samples (for the spawn height,
//! task-spec §5.3). Hulls are built and simplified once, at registration; an episode only scales them.

use std::collections::HashMap;
use std::sync::Arc;

use nalgebra::{Matrix3, Point3, Vector3};
use rapier3d::parry::shape::ConvexPolyhedron;

use crate::error::{Error, Result};
use crate::mesh::ConvexHull;

/// Volume-weighted mass properties of a solid at density 1 and unit scale: volume, centre of mass and
/// inertia about it (mesh frame). Scaling by `s` multiplies them by s³, s and s⁵.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct UnitMassProperties {
    pub volume: f64,
    pub com: Point3<f64>,
    pub inertia: Matrix3<f64>,
}

impl UnitMassProperties {
    /// Mass properties at scale `scale` and density `density`: (mass, com, inertia about the com).
    pub fn scaled(&self, scale: f64, density: f64) -> (f64, Point3<f64>, Matrix3<f64>) {
        (
            density * self.volume * scale.powi(3),
            self.com * scale,
            self.inertia * (density * scale.powi(5)),
        )
    }

    /// The combined properties of several solids (parallel-axis theorem).
    pub fn combine(parts: &[UnitMassProperties]) -> UnitMassProperties {
        let volume: f64 = parts.iter().map(|p| p.volume).sum();
        let com = Point3::from(parts.iter().map(|p| p.com.coords * p.volume).sum::<Vector3<f64>>() / volume);
        let inertia = parts
            .iter()
            .map(|p| {
                let d = p.com - com;
                p.inertia + p.volume * (Matrix3::identity() * d.norm_squared() - d * d.transpose())
            })
            .sum();
        UnitMassProperties { volume, com, inertia }
    }
}

/// One convex piece: the (simplified) hull as rapier collides with it, at unit scale, and its mass
/// properties (computed from the hull actually simulated).
#[derive(Clone, Debug)]
pub struct ObjectPiece {
    pub hull: ConvexHull,
    pub shape: ConvexPolyhedron,
    pub mass: UnitMassProperties,
}

/// A registered object (normalised mesh frame: the challenge scales it by `obj_scale`, §5.1).
#[derive(Clone, Debug)]
pub struct ObjectShape {
    pub name: String,
    pub pieces: Vec<ObjectPiece>,
    /// Mass properties of the whole object (all pieces) at density 1, unit scale.
    pub mass: UnitMassProperties,
    /// Surface samples (`decomposed.obj` points in the challenge, §5.3).
    pub surface_points: Vec<Point3<f64>>,
}

impl ObjectShape {
    /// Lowest z of the surface samples rotated by `rotation` and scaled by `scale` (§5.3:
    /// p ↦ (obj_rotmat · p) · obj_scale).
    pub fn min_z(&self, scale: f64, rotation: &Matrix3<f64>) -> f64 {
        let row = rotation.row(2);
        self.surface_points
            .iter()
            .map(|p| row.dot(&p.coords.transpose()) * scale)
            .fold(f64::INFINITY, f64::min)
    }
}

/// Objects by name; ids are registration order.
#[derive(Clone, Debug, Default)]
pub struct ObjectSet {
    objects: Vec<Arc<ObjectShape>>,
    by_name: HashMap<String, usize>,
}

fn to_parry(points: &[Point3<f64>]) -> Vec<rapier3d::math::Vector> {
    points
        .iter()
        .map(|p| rapier3d::math::Vector::new(p.x as f32, p.y as f32, p.z as f32))
        .collect()
}

impl ObjectSet {
    pub fn new() -> Self {
        Self::default()
    }

    /// Registers an object; returns its id. `pieces` are the vertex lists of its convex pieces (each is
    /// hulled, then simplified to `hull_budget` vertices), `surface_points` its surface samples. Errors
    /// name the object and the piece.
    pub fn register(
        &mut self,
        name: &str,
        pieces: &[Vec<Point3<f64>>],
        surface_points: &[Point3<f64>],
        hull_budget: usize,
    ) -> Result<usize> {
        if name.is_empty() {
            return Err(Error::arg("name", "object name must not be empty"));
        }
        if self.by_name.contains_key(name) {
            return Err(Error::arg("name", format!("object '{name}' is already registered")));
        }
        if pieces.is_empty() {
            return Err(Error::arg(
                "pieces",
                format!("object '{name}': needs at least one convex piece"),
            ));
        }
        let mut built = Vec::with_capacity(pieces.len());
        for (i, points) in pieces.iter().enumerate() {
            let piece_err =
                |msg: String| Error::arg(format!("pieces[{i}]"), format!("object '{name}', piece {i}: {msg}"));
            let hull = ConvexHull::new(points)
                .and_then(|h| h.simplified(hull_budget))
                .map_err(|e| piece_err(e.to_string()))?;
            let (volume, com, inertia) = hull.mass_properties(1.0).map_err(|e| piece_err(e.to_string()))?;
            let shape = ConvexPolyhedron::from_convex_hull(&to_parry(hull.points()))
                .ok_or_else(|| piece_err("rapier could not build a convex polyhedron from its hull".into()))?;
            built.push(ObjectPiece {
                hull,
                shape,
                mass: UnitMassProperties { volume, com, inertia },
            });
        }
        if surface_points.is_empty() {
            return Err(Error::arg(
                "surface_points",
                format!("object '{name}': needs at least one surface sample"),
            ));
        }
        if let Some(i) = surface_points
            .iter()
            .position(|p| !p.coords.iter().all(|c| c.is_finite()))
        {
            return Err(Error::arg(
                format!("surface_points[{i}]"),
                format!(
                    "object '{name}': surface sample {i} is not finite: {:?}",
                    surface_points[i]
                ),
            ));
        }
        let mass = UnitMassProperties::combine(&built.iter().map(|p| p.mass).collect::<Vec<_>>());
        let id = self.objects.len();
        self.objects.push(Arc::new(ObjectShape {
            name: name.to_string(),
            pieces: built,
            mass,
            surface_points: surface_points.to_vec(),
        }));
        self.by_name.insert(name.to_string(), id);
        Ok(id)
    }

    pub fn len(&self) -> usize {
        self.objects.len()
    }

    pub fn is_empty(&self) -> bool {
        self.objects.is_empty()
    }

    /// Names in id order.
    pub fn names(&self) -> Vec<String> {
        self.objects.iter().map(|o| o.name.clone()).collect()
    }

    pub fn id(&self, name: &str) -> Option<usize> {
        self.by_name.get(name).copied()
    }

    /// The object with id `id`, or an error naming `arg`.
    pub fn get(&self, id: usize, arg: &str) -> Result<&Arc<ObjectShape>> {
        self.objects.get(id).ok_or_else(|| {
            Error::arg(
                arg,
                format!("object id {id} is not registered ({} objects)", self.objects.len()),
            )
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cube(c: [f64; 3], h: f64) -> Vec<Point3<f64>> {
        let mut v = Vec::new();
        for sx in [-1.0, 1.0] {
            for sy in [-1.0, 1.0] {
                for sz in [-1.0, 1.0] {
                    v.push(Point3::new(c[0] + sx * h, c[1] + sy * h, c[2] + sz * h));
                }
            }
        }
        v
    }

    #[test]
    fn two_cubes_combine_like_one_box() {
        // Two unit cubes side by side along x = one 2×1×1 box: I = V/12·(b²+c², a²+c², a²+b²).
        let mut set = ObjectSet::new();
        let id = set
            .register(
                "bar",
                &[cube([-0.5, 0.0, 0.0], 0.5), cube([0.5, 0.0, 0.0], 0.5)],
                &cube([0.0; 3], 0.5),
                64,
            )
            .unwrap();
        let o = set.get(id, "object_id").unwrap();
        assert!((o.mass.volume - 2.0).abs() < 1e-12);
        assert!(o.mass.com.coords.norm() < 1e-12);
        let expect = Matrix3::from_diagonal(&Vector3::new(2.0 / 12.0 * 2.0, 2.0 / 12.0 * 5.0, 2.0 / 12.0 * 5.0));
        assert!((o.mass.inertia - expect).abs().max() < 1e-12, "{}", o.mass.inertia);
        // Scaled by s at density ρ: mass ρ·V·s³, inertia ρ·s⁵·I.
        let (m, com, i) = o.mass.scaled(0.1, 1000.0);
        assert!((m - 2.0).abs() < 1e-12 && com.coords.norm() < 1e-12);
        assert!((i - expect * 1e-2).abs().max() < 1e-15);
    }

    #[test]
    fn min_z_of_rotated_scaled_samples() {
        let mut set = ObjectSet::new();
        let samples = vec![Point3::new(0.0, 0.0, -1.0), Point3::new(2.0, 0.0, 0.0)];
        let id = set.register("a", &[cube([0.0; 3], 1.0)], &samples, 64).unwrap();
        let o = set.get(id, "object_id").unwrap();
        assert_eq!(o.min_z(0.1, &Matrix3::identity()), -0.1);
        // Rotating +x onto −z (a rotation about y by +90°) puts the sample at x = 2 lowest.
        let r = *nalgebra::Rotation3::from_axis_angle(&Vector3::y_axis(), std::f64::consts::FRAC_PI_2).matrix();
        assert!((o.min_z(0.1, &r) + 0.2).abs() < 1e-12);
    }

    #[test]
    fn errors_name_the_object_and_piece() {
        let mut set = ObjectSet::new();
        let flat = vec![
            Point3::new(0.0, 0.0, 0.0),
            Point3::new(1.0, 0.0, 0.0),
            Point3::new(0.0, 1.0, 0.0),
            Point3::new(1.0, 1.0, 0.0),
        ];
        let e = set
            .register("mug", &[cube([0.0; 3], 1.0), flat], &cube([0.0; 3], 1.0), 64)
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("mug") && e.contains("piece 1") && e.starts_with("pieces[1]"),
            "{e}"
        );
        let e = set
            .register("mug", &[], &cube([0.0; 3], 1.0), 64)
            .unwrap_err()
            .to_string();
        assert!(e.contains("mug") && e.contains("at least one"), "{e}");
        let e = set
            .register("mug", &[cube([0.0; 3], 1.0)], &[Point3::new(f64::NAN, 0.0, 0.0)], 64)
            .unwrap_err()
            .to_string();
        assert!(e.starts_with("surface_points[0]"), "{e}");
        set.register("mug", &[cube([0.0; 3], 1.0)], &cube([0.0; 3], 1.0), 64)
            .unwrap();
        let e = set
            .register("mug", &[cube([0.0; 3], 1.0)], &cube([0.0; 3], 1.0), 64)
            .unwrap_err()
            .to_string();
        assert!(e.contains("already registered"), "{e}");
        assert_eq!(set.names(), vec!["mug".to_string()]);
        assert!(
            set.get(3, "object_id")
                .unwrap_err()
                .to_string()
                .starts_with("object_id")
        );
    }

    #[test]
    fn pieces_are_simplified_to_the_budget() {
        // A fine sphere sample (≈400 points) simplified to 32 vertices stays inside and close.
        let mut pts = Vec::new();
        for i in 0..20 {
            for j in 0..20 {
                let th = std::f64::consts::PI * (i as f64 + 0.5) / 20.0;
                let ph = 2.0 * std::f64::consts::PI * j as f64 / 20.0;
                pts.push(Point3::new(th.sin() * ph.cos(), th.sin() * ph.sin(), th.cos()));
            }
        }
        let mut set = ObjectSet::new();
        let id = set.register("ball", &[pts.clone()], &pts, 32).unwrap();
        let o = set.get(id, "object_id").unwrap();
        assert!(o.pieces[0].hull.points().len() <= 32);
        assert_eq!(o.pieces[0].shape.points().len(), o.pieces[0].hull.points().len());
        let v = o.mass.volume;
        assert!(
            v < 4.0 / 3.0 * std::f64::consts::PI && v > 0.8 * 4.0 / 3.0 * std::f64::consts::PI,
            "{v}"
        );
    }
}
