//! Hard object contacts at the position level: a pass of the project's own after each rapier step
//! (`contact.surface_projection`).
//!
//! Why: rapier's contacts are soft and their spring scales with the pair's effective mass, so a finger
//! driven at its 500 N·m effort limit sinks ≈ 1 cm into a 20 g object and carries it wedged, and a squeezed
//! object sinks into the table (isaac-physx.md §5 (c)). PhysX's contacts are hard: the fingers stop at the
//! surface and saturate, 0.13 rad short of their targets (§3, §4). Neither rapier's parameters nor a
//! contact hook reach its contact softness (§5), so the hard contact is enforced here, around rapier's
//! step, on rapier's public API, as position-based dynamics projects contacts.
//!
//! After a step, every point of the step's contact manifolds (rapier's narrow phase: up to 4 points per
//! convex pair, found at the start of the step within the prediction distance) is carried to the bodies'
//! poses after the step; each that penetrates is a row: hand collider–object piece, or object piece–fixed
//! collider (table, ground). The unknowns are the hand's joint displacement `Δq` and the object's
//! displacement `Δx = (Δc, Δθ)` (its centre of mass and a rotation vector). Along a direction `d` at the
//! contact, the hand part of a row is `J_h = dᵀ (J_v + [r]ᵀ_× J_ω)` (the link's body Jacobian at its centre
//! of mass, `r = p − com`) and the object part `J_o = (dᵀ, (r_o × d)ᵀ)`; the displacements are
//! `Δq = M⁻¹ J_hᵀ λ` and `Δx = ∓M_o⁻¹ J_oᵀ λ`, the inverse-mass weighting of position-based dynamics, with
//! `M` the multibody's augmented mass matrix as rapier factorised it for the step and `M_o` the object's
//! mass and world inertia. Projected Gauss–Seidel brings every normal back to depth `slop` (λ ≥ 0) and,
//! along the two tangents, keeps the pass from sliding the contacts (positional static friction,
//! |λ_t| ≤ μ λ_n with the pair's combined μ): a light object pushed by a finger moves away, a squeezed one
//! (between fingers, or onto the table) stays and the fingers stall at its surface.
//!
//! Positions only by default, as a split-impulse or non-linear Gauss–Seidel position pass does: velocities
//! stay rapier's, so its contacts (at the now shallow depth) still carry the drives' squeeze and the
//! friction it buys. `projection_velocity` first solves the same rows at the velocity level (no approach,
//! Coulomb friction): a hard, inelastic contact. The drives are untouched, with their effort limits.
//!
//! Measured (docs/fidelity.md): the pass holds the fingers at the surface and stops a 500 N push sinking the
//! object into the table, but on the labelled GraspM3 replays it does not yet predict Isaac's outcomes
//! better than rapier's soft contacts: it is an option, off by default.

use rapier3d::math::{Pose, Rotation, Vector};
use rapier3d::na::DVector;
use rapier3d::prelude::*;

use crate::task::{FrictionCombine, TaskConfig};

/// The pass's settings (`contact.surface_projection`, `projection_slop`, `projection_iterations`).
#[derive(Clone, Copy, Debug)]
pub struct SurfaceProjection {
    /// Penetration left in place, m: rows deeper than this are projected back to it. A contact a little
    /// inside keeps rapier's contact (and its friction) alive through the next step.
    pub slop: f32,
    /// Projected Gauss–Seidel sweeps over the rows.
    pub iterations: usize,
    /// How a pair's friction coefficient is made of its colliders' (the scene's rule).
    pub combine: FrictionCombine,
    /// Also make the contacts hard at the velocity level: remove every in-contact approach velocity, with
    /// Coulomb friction, before the positions are projected.
    pub velocity: bool,
}

/// What one pass did.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Projected {
    /// Hand–object rows (pairs deeper than `slop`).
    pub hand_rows: usize,
    /// Object–fixed rows.
    pub fixed_rows: usize,
    /// Deepest hand–object penetration before the pass, m.
    pub deepest_hand: f32,
    /// Deepest object–fixed penetration before the pass, m.
    pub deepest_fixed: f32,
}

/// The bodies one pass works on.
pub struct Bodies<'a> {
    pub multibody: MultibodyIndex,
    /// Hand colliders (attached to links of `multibody`).
    pub hand: &'a [ColliderHandle],
    pub object: RigidBodyHandle,
    pub object_pieces: &'a [ColliderHandle],
    /// Colliders of fixed bodies the object must not sink into.
    pub fixed: &'a [ColliderHandle],
}

/// One direction of a contact: the relative displacement of the two contact points along `d`.
struct Axis {
    /// Hand part: ∂/∂q and M⁻¹ of it (none for object–fixed contacts).
    hand: Option<(DVector<Real>, DVector<Real>)>,
    /// Object part: ∂/∂x, its weighted form M_o⁻¹ J_o, and the sign of the object's motion (−1: the object
    /// is the first body, pushed away by the hand; +1: it is the moving second body).
    object: ([Real; 6], [Real; 6], Real),
    /// J W Jᵀ summed over both parts.
    response: Real,
}

impl Axis {
    fn gain(&self, dq: &DVector<Real>, dx: &[Real; 6]) -> Real {
        let (jo, _, sign) = &self.object;
        let mut g = sign * dot6(jo, dx);
        if let Some((jh, _)) = &self.hand {
            g += jh.dot(dq);
        }
        g
    }

    fn push(&self, d: Real, dq: &mut DVector<Real>, dx: &mut [Real; 6]) {
        if let Some((_, wh)) = &self.hand {
            dq.axpy(d, wh, 1.0);
        }
        let (_, wo, sign) = &self.object;
        for (x, w) in dx.iter_mut().zip(wo) {
            *x += sign * d * w;
        }
    }
}

/// A penetrating contact: its normal and two tangent directions, the friction coefficient.
struct Row {
    normal: Axis,
    tangents: [Axis; 2],
    mu: Real,
    /// Depth to remove, m (depth − slop).
    excess: Real,
}

/// World pose of a collider, from its parent body's current pose (rapier refreshes a collider's own pose
/// from its body only inside a step, as `parent pose · pose w.r.t. parent`).
pub fn collider_pose(world: &PhysicsWorld, c: &Collider) -> Pose {
    match (c.parent(), c.position_wrt_parent()) {
        (Some(b), Some(rel)) => *world.bodies[b].position() * *rel,
        _ => *c.position(),
    }
}

fn dot6(a: &[Real; 6], b: &[Real; 6]) -> Real {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

impl SurfaceProjection {
    /// The pass `config` asks for, if any.
    pub fn of(config: &TaskConfig) -> Option<SurfaceProjection> {
        let contact = &config.contact;
        contact.surface_projection.then_some(SurfaceProjection {
            slop: contact.projection_slop as f32,
            iterations: contact.projection_iterations,
            combine: contact.friction_combine,
            velocity: contact.projection_velocity,
        })
    }

    /// Projects the hand and the object out of each other and the object out of the fixed colliders
    /// (module docs). A multibody whose mass matrix does not match its DoFs (kinematic DoFs) is left out.
    pub fn apply(&self, world: &mut PhysicsWorld, b: &Bodies) -> Projected {
        let mut out = Projected::default();
        let obj = &world.bodies[b.object];
        let mp = obj.mass_properties();
        let obj_com = obj.center_of_mass();
        let inv_mass = mp.effective_inv_mass;
        let inv_inertia = mp.effective_world_inv_inertia;
        // The object's part of an axis `d` at its point `p`.
        let object_part = |p: Vector, d: Vector, sign: Real| {
            let rxd = (p - obj_com).cross(d);
            let wl = inv_mass * d;
            let wa = inv_inertia * rxd;
            (
                [d.x, d.y, d.z, rxd.x, rxd.y, rxd.z],
                [wl.x, wl.y, wl.z, wa.x, wa.y, wa.z],
                sign,
            )
        };
        let mu = |a: &Collider, b: &Collider| self.combine.combine(a.friction() as f64, b.friction() as f64) as Real;

        // Every contact point of the step's manifolds (rapier's narrow phase, up to 4 points per convex pair),
        // carried to the bodies' poses after the step: (object piece, other collider, is it the hand, point on the object,
        // point on the other body, the object's outward normal, depth).
        let mut points = Vec::new();
        for &oc in b.object_pieces {
            for pair in world.contact_pairs_with(oc) {
                let object_first = pair.collider1 == oc;
                let other = if object_first { pair.collider2 } else { pair.collider1 };
                let is_hand = b.hand.contains(&other);
                if !is_hand && !b.fixed.contains(&other) {
                    continue;
                }
                let (pose1, pose2) = (
                    collider_pose(world, &world.colliders[pair.collider1]),
                    collider_pose(world, &world.colliders[pair.collider2]),
                );
                for m in pair.manifolds() {
                    let n1 = pose1.rotation * m.local_n1;
                    for pt in &m.points {
                        let (p1, p2) = (pose1 * pt.local_p1, pose2 * pt.local_p2);
                        let depth = -(p2 - p1).dot(n1);
                        if depth <= 0.0 {
                            continue;
                        }
                        let (po, ph, n) = if object_first { (p1, p2, n1) } else { (p2, p1, -n1) };
                        points.push((oc, other, is_hand, po, ph, n, depth));
                    }
                }
            }
        }

        let mut rows: Vec<Row> = Vec::new();
        // Object–fixed contacts: the object moves out along the fixed body's normal (−n).
        for &(oc, other, _, po, _, n, depth) in points.iter().filter(|p| !p.2) {
            out.deepest_fixed = out.deepest_fixed.max(depth);
            let axis = |d: Vector| {
                let object = object_part(po, d, 1.0);
                let response = dot6(&object.0, &object.1);
                Axis {
                    hand: None,
                    object,
                    response,
                }
            };
            let (t1, t2) = n.any_orthonormal_pair();
            rows.push(Row {
                normal: axis(-n),
                tangents: [axis(t1), axis(t2)],
                mu: mu(&world.colliders[other], &world.colliders[oc]),
                excess: (depth - self.slop).max(0.0),
            });
        }
        out.fixed_rows = rows.len();

        let mb = world.multibody_joints.get_multibody(b.multibody);
        let ndofs = mb.map_or(0, |mb| mb.ndofs());
        if let Some(mb) = mb.filter(|mb| ndofs > 0 && mb.inv_augmented_mass().l().nrows() == ndofs) {
            let lu = mb.inv_augmented_mass();
            for &(oc, other, _, po, ph, n, depth) in points.iter().filter(|p| p.2) {
                let hc = &world.colliders[other];
                let Some(body) = hc.parent() else { continue };
                let Some(link) = world.multibody_joints.rigid_body_link(body) else {
                    continue;
                };
                if link.multibody != b.multibody {
                    continue;
                }
                out.deepest_hand = out.deepest_hand.max(depth);
                let com = world.bodies[body].center_of_mass();
                let bj = mb.body_jacobian(link.id);
                // Along `d`: the hand point moves with +d, the object point with −d.
                let axis = |d: Vector| -> Option<Axis> {
                    let rxd = (ph - com).cross(d);
                    let jac = DVector::from_fn(ndofs, |k, _| {
                        d.x * bj[(0, k)]
                            + d.y * bj[(1, k)]
                            + d.z * bj[(2, k)]
                            + rxd.x * bj[(3, k)]
                            + rxd.y * bj[(4, k)]
                            + rxd.z * bj[(5, k)]
                    });
                    let mut weighted = jac.clone();
                    if !lu.solve_mut(&mut weighted) {
                        return None;
                    }
                    let object = object_part(po, d, -1.0);
                    let response = jac.dot(&weighted) + dot6(&object.0, &object.1);
                    (response.is_finite() && response > 0.0).then_some(Axis {
                        hand: Some((jac, weighted)),
                        object,
                        response,
                    })
                };
                let (t1, t2) = n.any_orthonormal_pair();
                if let (Some(normal), Some(a1), Some(a2)) = (axis(n), axis(t1), axis(t2)) {
                    rows.push(Row {
                        normal,
                        tangents: [a1, a2],
                        mu: mu(hc, &world.colliders[oc]),
                        excess: (depth - self.slop).max(0.0),
                    });
                }
            }
        }
        out.hand_rows = rows.len() - out.fixed_rows;
        if rows.is_empty() {
            return out;
        }

        // Velocities first, on the step's result: no approach, friction inside its cone (a hard, inelastic
        // contact). Then positions: back to the slop, and positional static friction (the displacement adds
        // no relative tangential motion at a contact as far as |λ_t| ≤ μ λ_n allows).
        if self.velocity {
            let mut v = DVector::from_iterator(
                ndofs,
                world
                    .multibody_joints
                    .get_multibody(b.multibody)
                    .map_or(Vec::new(), |mb| mb.generalized_velocity().iter().copied().collect()),
            );
            let o = &world.bodies[b.object];
            let (lin, ang) = (o.linvel(), o.angvel());
            let mut w = [lin.x, lin.y, lin.z, ang.x, ang.y, ang.z];
            pgs(&rows, self.iterations, &mut v, &mut w, |_| 0.0);
            if let Some(mb) = world.multibody_joints.get_multibody_mut(b.multibody)
                && out.hand_rows > 0
            {
                mb.generalized_velocity_mut().copy_from(&v);
            }
            let o = &mut world.bodies[b.object];
            o.set_linvel(Vector::new(w[0], w[1], w[2]), true);
            o.set_angvel(Vector::new(w[3], w[4], w[5]), true);
        }
        let mut dq = DVector::<Real>::zeros(ndofs);
        let mut dx: [Real; 6] = [0.0; 6];
        pgs(&rows, self.iterations, &mut dq, &mut dx, |row| row.excess);
        if out.hand_rows > 0 {
            let mb = world
                .multibody_joints
                .get_multibody_mut(b.multibody)
                .expect("checked above");
            mb.apply_displacements(dq.as_slice());
            mb.forward_kinematics(&world.bodies, false);
            mb.update_rigid_bodies(&mut world.bodies, true);
        }
        let rb = &mut world.bodies[b.object];
        let pose = *rb.position();
        let rotation: Rotation =
            (Rotation::from_scaled_axis(Vector::new(dx[3], dx[4], dx[5])) * pose.rotation).normalize();
        let com = obj_com + Vector::new(dx[0], dx[1], dx[2]);
        let translation = com - rotation * rb.local_center_of_mass();
        rb.set_position(Pose::from_parts(translation, rotation), true);
        // Rapier moves attached colliders with their bodies only inside the next step; queries made before
        // it (the task's touch test) must see the projected poses.
        for &h in b.hand.iter().chain(b.object_pieces) {
            let pose = collider_pose(world, &world.colliders[h]);
            world.colliders[h].set_position(pose);
        }
        out
    }
}

/// Projected Gauss–Seidel over the contacts, accumulating from the state (`q`, `x`) (hand generalized
/// coordinates, object (centre, rotation)): every normal axis reaches `normal_target` (λ ≥ 0), every tangent
/// axis 0, with the tangential λ clamped to the disc μ λ_n.
fn pgs(
    rows: &[Row],
    iterations: usize,
    q: &mut DVector<Real>,
    x: &mut [Real; 6],
    normal_target: impl Fn(&Row) -> Real,
) {
    let mut lambda: Vec<[Real; 3]> = vec![[0.0; 3]; rows.len()];
    for _ in 0..iterations {
        for (row, l) in rows.iter().zip(lambda.iter_mut()) {
            let new = (l[0] + (normal_target(row) - row.normal.gain(q, x)) / row.normal.response).max(0.0);
            row.normal.push(new - l[0], q, x);
            l[0] = new;
            let t = [
                l[1] - row.tangents[0].gain(q, x) / row.tangents[0].response,
                l[2] - row.tangents[1].gain(q, x) / row.tangents[1].response,
            ];
            let (norm, limit) = ((t[0] * t[0] + t[1] * t[1]).sqrt(), row.mu * l[0]);
            let scale = if norm > limit { limit / norm } else { 1.0 };
            for (k, axis) in row.tangents.iter().enumerate() {
                let new = t[k] * scale;
                axis.push(new - l[k + 1], q, x);
                l[k + 1] = new;
            }
        }
    }
}
