//! Hand–object friction beyond rapier's own, built on its `PhysicsHooks::modify_solver_contacts`: the
//! one per-contact friction input a hook can set is the contact's tangent velocity (rapier's conveyor-belt
//! term: body 1's surface moves tangentially at that velocity, and friction carries body 2 with it).
//! Three uses, each a `contact` option:
//!
//! - **Persistent anchors** (`friction_anchors`): PhysX's sticking patch friction (isaac-physx.md §2
//!   "Persistence").
//! - **Creep** (`friction_creep`, m/s per N): regularised friction, the sticking contact slides at
//!   R × its friction force, as MuJoCo's soft friction does (isaac-physx.md §5 (b), lead H1: grasps that
//!   need large friction forces yield). The force is the contact's friction impulse of the last step over
//!   the step (one step of lag).
//! - **Patch reduction** (`patch_contacts`, `patch_merge_distance`): at most N solver contacts per
//!   manifold, the farthest apart, one when they lie within the merge distance, as a PhysX friction patch
//!   keeps ≤ 2 anchors (isaac-physx.md §2, lead H4). Rapier cannot separate a contact's friction from its
//!   normal row, so a removed contact carries neither.
//!
//! ## Anchors
//!
//! Rapier's friction rows carry a position-level bias `(p1 − p2)·t / dt`, but rapier freezes both lever
//! arms of a solver contact at the midpoint of its two points when the step's contacts are built, so the
//! bias only sees the drift *within* a step: a sticking contact forgets how far it has drifted since it
//! formed, and what a step's sweeps leave unbalanced accumulates as creep. PhysX instead keeps a patch's anchors in
//! both bodies' frames while the patch sticks, so its friction rows pull the two material points back
//! together, and re-anchors when the patch breaks (its friction impulse reached the limit) or the anchors
//! drift apart by more than `correlationDistance`.
//!
//! [`HandObjectFriction::anchors`] does the same per solver contact: the first time a contact (a pair of colliders and
//! the two shape features it joins) reaches the hook, its two points are stored in their bodies' frames;
//! at every later step in which it persists and stuck during the last step, the hook gives the contact a
//! tangent velocity equal to the stored material points' tangential drift divided by the step, so the friction rows
//! close the drift within one step as far as the friction cone allows. A contact re-anchors when it
//! slipped (its last tangential impulse reached `slip_ratio` × μ × its normal impulse), when the drift
//! exceeds `break_distance`, or when it was absent in the previous step. Only pairs of two dynamic bodies
//! (hand link – object) are touched.

use std::collections::HashMap;
use std::sync::Mutex;

use rapier3d::math::{Pose, Vector};
use rapier3d::prelude::*;

/// Identity of one contact across steps: the collider pair and the two shape features it joins.
type Key = (ColliderHandle, ColliderHandle, u32, u32);

#[derive(Clone, Copy, Debug)]
struct Anchor {
    /// The contact's point on body 1 when it was anchored, in body 1's frame.
    local1: Vector,
    /// The same on body 2, in body 2's frame.
    local2: Vector,
    /// The last step in which the contact reached the hook.
    seen: u64,
}

#[derive(Clone, Default)]
struct State {
    step: u64,
    anchors: HashMap<Key, Anchor>,
    /// Contacts that kept their anchor this step (for tests and diagnostics).
    kept: usize,
    /// Contacts anchored afresh this step.
    renewed: usize,
}

/// The hook (module docs). One per world: it holds that world's anchors.
pub struct HandObjectFriction {
    anchors: bool,
    creep: f32,
    inv_dt: f32,
    break_distance: f32,
    slip_ratio: f32,
    /// Patch reduction: at most this many solver contacts per hand–object manifold (0: all), one when
    /// they all lie within `patch_merge_distance` of each other.
    patch_contacts: usize,
    patch_merge_distance: f32,
    state: Mutex<State>,
}

impl HandObjectFriction {
    /// Anchors only. `break_distance`: largest tangential drift, m, before a contact re-anchors (PhysX's
    /// `correlation_distance`); `slip_ratio`: a contact whose last friction impulse reached this fraction of
    /// its Coulomb limit counts as slipping and re-anchors; `dt`: the world's step, s.
    pub fn anchors(break_distance: f64, slip_ratio: f64, dt: f64) -> HandObjectFriction {
        HandObjectFriction {
            anchors: true,
            ..HandObjectFriction::new(break_distance, slip_ratio, 0.0, dt)
        }
    }

    /// Creep only, `creep` m/s per N of friction force.
    pub fn creep(creep: f64, dt: f64) -> HandObjectFriction {
        HandObjectFriction::new(1.0, 1.0, creep, dt)
    }

    fn new(break_distance: f64, slip_ratio: f64, creep: f64, dt: f64) -> HandObjectFriction {
        HandObjectFriction {
            anchors: false,
            creep: creep as f32,
            inv_dt: (1.0 / dt) as f32,
            break_distance: break_distance as f32,
            slip_ratio: slip_ratio as f32,
            patch_contacts: 0,
            patch_merge_distance: 0.0,
            state: Mutex::new(State::default()),
        }
    }

    /// No friction mechanism of its own (a hook that only reduces patches, [`Self::with_patches`]).
    pub fn plain(dt: f64) -> HandObjectFriction {
        HandObjectFriction::new(1.0, 1.0, 0.0, dt)
    }

    /// Keeps at most `contacts` solver contacts per hand–object manifold, the farthest apart, and one
    /// (the deepest) when the farthest pair is closer than `merge_distance`: PhysX's friction patch has
    /// ≤ 2 anchors and one when they are within its correlation distance (isaac-physx.md §2, lead H4).
    /// `contacts` = 0 keeps them all.
    pub fn with_patches(mut self, contacts: usize, merge_distance: f64) -> HandObjectFriction {
        self.patch_contacts = contacts;
        self.patch_merge_distance = merge_distance as f32;
        self
    }

    /// Call once before each `step_with_events`: starts a new step and forgets contacts that were absent
    /// from the last one.
    pub fn begin_step(&self) {
        let mut st = self
            .state
            .lock()
            .expect("anchor state is never poisoned: the hook does not panic while holding it");
        let last = st.step;
        st.anchors.retain(|_, a| a.seen == last);
        st.step += 1;
        st.kept = 0;
        st.renewed = 0;
    }

    /// (contacts that kept their anchor, contacts anchored afresh) during the last step.
    pub fn last_step_counts(&self) -> (usize, usize) {
        let st = self.state.lock().expect("anchor state");
        (st.kept, st.renewed)
    }
}

/// A copy with the same anchors (for [`crate::scene::SceneSnapshot`]).
impl Clone for HandObjectFriction {
    fn clone(&self) -> Self {
        let state = self.state.lock().expect("anchor state").clone();
        HandObjectFriction {
            anchors: self.anchors,
            creep: self.creep,
            inv_dt: self.inv_dt,
            break_distance: self.break_distance,
            slip_ratio: self.slip_ratio,
            patch_contacts: self.patch_contacts,
            patch_merge_distance: self.patch_merge_distance,
            state: Mutex::new(state),
        }
    }
}

fn inverse_point(pose: &Pose, world: Vector) -> Vector {
    pose.inverse() * world
}

impl PhysicsHooks for HandObjectFriction {
    fn modify_solver_contacts(&self, ctx: &mut ContactModificationContext) {
        let (Some(b1), Some(b2)) = (ctx.rigid_body1, ctx.rigid_body2) else {
            return;
        };
        let (r1, r2) = (&ctx.bodies[b1], &ctx.bodies[b2]);
        if !r1.is_dynamic() || !r2.is_dynamic() {
            return;
        }
        let (pose1, pose2) = (*r1.position(), *r2.position());
        let (c1, c2) = (ctx.collider1, ctx.collider2);
        let Some(m) = ctx.rigid_mut() else { return };
        if self.patch_contacts > 0 {
            reduce_patch(m.solver_contacts, self.patch_contacts, self.patch_merge_distance);
        }
        if self.creep > 0.0 {
            for sc in m.solver_contacts.iter_mut() {
                let Some(pt) = m.manifold.points.get(sc.contact_indices()[0] as usize) else {
                    continue;
                };
                // Direction: the last substep's friction impulse on body 1 (world); size: the step's total.
                let dir = pt.data.warmstart_tangent_world.normalize_or_zero();
                let force = pt.data.tangent_impulse.norm() * self.inv_dt;
                sc.tangent_velocity = dir * (self.creep * force);
            }
        }
        if !self.anchors {
            return;
        }
        let n = *m.normal;
        let mu = *m.friction;
        let mut st = self.state.lock().expect("anchor state");
        let step = st.step;
        let (mut kept, mut renewed) = (0, 0);
        for sc in m.solver_contacts.iter_mut() {
            let Some(pt) = m.manifold.points.get(sc.contact_indices()[0] as usize) else {
                continue;
            };
            let key = (c1, c2, pt.fid1.0, pt.fid2.0);
            let fresh = Anchor {
                local1: inverse_point(&pose1, sc.anchor1),
                local2: inverse_point(&pose2, sc.anchor2),
                seen: step,
            };
            let limit = mu * pt.data.impulse;
            let slipped = pt.data.tangent_impulse.norm() >= self.slip_ratio * limit;
            let known = st.anchors.contains_key(&key);
            let a = st.anchors.entry(key).or_insert(fresh);
            // `begin_step` dropped every anchor not seen in the last step; one seen this step already is a
            // second solver contact of the same features (kept as is).
            let continuing = known;
            let drift = pose1 * a.local1 - pose2 * a.local2;
            let tangential = drift - n * drift.dot(n);
            if continuing && !slipped && tangential.length() <= self.break_distance {
                a.seen = step;
                // Body 1's surface "moves" so that body 2's material point is carried back onto body 1's.
                sc.tangent_velocity = tangential * self.inv_dt;
                kept += 1;
            } else {
                *a = fresh;
                renewed += 1;
            }
        }
        st.kept += kept;
        st.renewed += renewed;
    }
}

/// Keeps at most `max` of `contacts` (≥ 1): with `max` ≥ 2 the pair farthest apart (and, beyond 2, the
/// deepest of the rest), or only the deepest when that pair is closer than `merge`.
fn reduce_patch(contacts: &mut Vec<SolverContact>, max: usize, merge: f32) {
    if contacts.len() <= 1 {
        return;
    }
    let deepest = (0..contacts.len())
        .min_by(|&a, &b| contacts[a].dist.total_cmp(&contacts[b].dist))
        .expect("non-empty");
    let (mut far, mut far_d) = ((deepest, deepest), -1.0f32);
    for i in 0..contacts.len() {
        for j in i + 1..contacts.len() {
            let d = (contacts[i].anchor1 - contacts[j].anchor1).length();
            if d > far_d {
                (far, far_d) = ((i, j), d);
            }
        }
    }
    if far_d < merge || max == 1 {
        let keep = contacts[deepest];
        contacts.clear();
        contacts.push(keep);
        return;
    }
    if contacts.len() <= max {
        return;
    }
    let mut order: Vec<usize> = (0..contacts.len()).filter(|&k| k != far.0 && k != far.1).collect();
    order.sort_by(|&a, &b| contacts[a].dist.total_cmp(&contacts[b].dist));
    let kept: Vec<SolverContact> = [far.0, far.1]
        .into_iter()
        .chain(order.into_iter().take(max - 2))
        .map(|k| contacts[k])
        .collect();
    *contacts = kept;
}
