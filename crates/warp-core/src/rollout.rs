//! Episodes of the grasp-and-lift task: [`Episode`] in, [`EpisodeResult`] out, thousands at a time.
//!
//! **Protocol** (task-spec §6, §12.5–6; docs/architecture.md): a fresh world with the hand joints at the
//! reset targets (wrist z + 0.0025) and zero velocity → `timing.steps_before_object` physics steps (one
//! Isaac `simulate`) → the object placed at (0, 0, 0.6 − min_z + 0.005) with its rotation →
//! `timing.warmup_steps` steps holding the reset targets → **control step 0**: the observation (palm pose,
//! object pose, settled position) and the first success-latch update → for each plan frame k = 1..L: the
//! frame's 17 PD targets for `timing.steps_per_control` physics steps, then the latch update (§8) and the
//! lift statistics → at plan end, `held` (lift ≥ 0.20 m and touching the hand).
//!
//! - `success` is the latch after the last control step (what the challenge's demo filter checks, §7.3);
//!   `success_step` the first control step at which it was set (0 = already after the warm-up).
//! - Lifts are object-origin z minus the settled z (control step 0).
//! - **Divergence**: a non-finite state, a speed beyond `config.divergence`, or a panic inside rapier (each
//!   episode runs under `catch_unwind`) ends that episode only, with status [`Status::Diverged`] and a
//!   reason; its outcome fields are false / NaN (a diverged world says nothing about the grasp), what was
//!   measured before (the warm-up observation, the trace so far) is kept.
//! - **Early stop** (optional): the rule of [`crate::task::EarlyStop`] (the object at rest out of the hand's
//!   reach for the rest of the plan, so `success` and `held` cannot change); `steps` tells how far an
//!   episode ran, and the final fields describe the state where it stopped.
//! - **Determinism**: each episode is one single-threaded world built from the same template, so results
//!   are bitwise identical for any thread count and across runs; rayon runs episodes, not steps.
//! - **Warm-up reuse**: the reset and warm-up do not depend on the plan, only on the episode's object id,
//!   scale, rotation, reset command, mass and friction (the config and hand are fixed per engine).
//!   `observe` keeps the world after each warm-up ([`crate::scene::SceneSnapshot`]) in an LRU cache
//!   ([`Engine::set_warmup_cache`], [`DEFAULT_WARMUP_CACHE`] entries), and `observe` or `rollout` of an
//!   episode whose warm-up is cached continues from a copy of that world: observe-then-rollout, episodes
//!   repeated across training iterations and a policy and a baseline rollout of the same observation warm
//!   up once. Within one call, episodes sharing a warm-up simulate it once. `rollout` alone does not fill
//!   the cache (a replay of many distinct episodes would only fill it with worlds never asked for again).
//!   Results are bitwise identical to simulating from scratch, `steps` still counting from the reset
//!   (`tests/engine_snapshot.rs`); capacity 0 simulates every episode from scratch.
//! - **Memory**: each world is dropped at the end of its episode; a batch keeps only its results; the
//!   warm-up cache holds at most its capacity of worlds after warm-up (at most [`WARMUP_ENTRY_BYTES`] each
//!   with the built-in hand and objects, `tests/engine_cache_memory.rs`; collider shapes are shared).

use std::collections::{BTreeMap, HashMap};
use std::sync::{Arc, Mutex};

use nalgebra::{Isometry3, Matrix3, Point3};
use rayon::prelude::*;

use crate::error::{Error, Result};
use crate::euler::{check_rotation_matrix, quat_to_xyzw};
use crate::hand::{HandContext, HandDescription, HandModel, NUM_COMMANDS, NUM_JOINTS};
use crate::object::ObjectSet;
use crate::parallel;
use crate::scene::{ObjectParams, Scene, SceneSnapshot, SceneTemplate};
use crate::task::TaskConfig;

/// One episode: which object, how it is scaled, rotated and weighted, where the hand starts, and the
/// plan (absolute 12-D commands, one per control step).
#[derive(Clone, Debug, PartialEq)]
pub struct Episode {
    /// Id from [`Engine::register_object`].
    pub object_id: usize,
    /// Uniform scale of the normalised mesh (`obj_scale`, §5.1).
    pub scale: f64,
    /// Object rotation, mesh frame → world (`obj_rotmat`, §5.3).
    pub rotation: Matrix3<f64>,
    /// The reset pose as a 12-D command (frame 0 of a trajectory, §6).
    pub reset_command: [f64; NUM_COMMANDS],
    /// One 12-D command per control step.
    pub plan: Vec<[f64; NUM_COMMANDS]>,
    /// Object mass, kg.
    pub mass: f64,
    /// Object friction coefficient.
    pub friction: f64,
}

/// Outcome class of an episode.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[repr(u8)]
pub enum Status {
    Ok = 0,
    Diverged = 1,
}

/// Per-control-step record of one episode (rows 0..=L: after the warm-up, then after each plan frame).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Trace {
    /// Hand base link pose: position, quaternion xyzw.
    pub palm_pose: Vec<[f64; 7]>,
    /// Object root pose: position, quaternion xyzw.
    pub obj_pose: Vec<[f64; 7]>,
    /// The 17 joint positions (Isaac order).
    pub joint_pos: Vec<[f64; NUM_JOINTS]>,
    /// Hand–object contact after the step: total normal force (N), deepest penetration (m)
    /// ([`Scene::hand_object_contact`]).
    pub contact: Vec<[f64; 2]>,
}

/// What an episode did (docs/architecture.md "rollout result keys").
#[derive(Clone, Debug, PartialEq)]
pub struct EpisodeResult {
    /// The challenge's latched success flag after the last control step (§8).
    pub success: bool,
    /// At plan end the object is ≥ `criteria.held_min_lift` above its settled height and touches the hand.
    pub held: bool,
    /// First control step at which the latch was set, −1 if never.
    pub success_step: i64,
    /// Largest object lift over the control steps.
    pub max_lift: f64,
    /// Object lift after the last control step.
    pub final_lift: f64,
    /// Object position after the warm-up.
    pub settled_pos: [f64; 3],
    pub final_obj_pos: [f64; 3],
    /// xyzw.
    pub final_obj_quat: [f64; 4],
    /// Hand base link pose after the warm-up (position, quaternion xyzw).
    pub palm_pose0: [f64; 7],
    /// Object pose after the warm-up (position, quaternion xyzw).
    pub obj_pose0: [f64; 7],
    /// Physics steps simulated.
    pub steps: u64,
    pub status: Status,
    /// Why the episode diverged ("" when ok).
    pub status_reason: String,
    /// Present for recorded episodes.
    pub trace: Option<Trace>,
}

impl EpisodeResult {
    fn pending() -> EpisodeResult {
        EpisodeResult {
            success: false,
            held: false,
            success_step: -1,
            max_lift: f64::NAN,
            final_lift: f64::NAN,
            settled_pos: [f64::NAN; 3],
            final_obj_pos: [f64::NAN; 3],
            final_obj_quat: [f64::NAN; 4],
            palm_pose0: [f64::NAN; 7],
            obj_pose0: [f64::NAN; 7],
            steps: 0,
            status: Status::Ok,
            status_reason: String::new(),
            trace: None,
        }
    }

    /// Marks the episode diverged: outcomes false / NaN, observations and trace kept.
    fn diverge(&mut self, reason: String) {
        self.status = Status::Diverged;
        self.status_reason = reason;
        self.success = false;
        self.held = false;
        self.success_step = -1;
        self.max_lift = f64::NAN;
        self.final_lift = f64::NAN;
        self.final_obj_pos = [f64::NAN; 3];
        self.final_obj_quat = [f64::NAN; 4];
    }
}

/// Position and xyzw quaternion of a pose.
pub fn pose7(p: &Isometry3<f64>) -> [f64; 7] {
    let t = p.translation.vector;
    let q = quat_to_xyzw(&p.rotation);
    [t.x, t.y, t.z, q[0], q[1], q[2], q[3]]
}

/// How a batch is rolled out.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct RolloutOptions {
    /// Per episode: record its trace. Empty = record none; otherwise one flag per episode.
    pub record: Vec<bool>,
    /// Stop an episode once its outcome is decided ([`crate::task::EarlyStop`]).
    pub early_stop: bool,
    /// Rayon threads (None = all cores); results do not depend on it.
    pub num_threads: Option<usize>,
}

/// The traces of a batch stacked into dense row-major arrays (for the Python bindings).
#[derive(Clone, Debug, PartialEq)]
pub struct TraceBatch {
    /// Episode index of each recorded trace (R).
    pub index: Vec<usize>,
    /// S = the longest trace (control steps including step 0); shorter ones are padded with NaN rows.
    pub steps: usize,
    /// R × S × 7.
    pub palm_pose: Vec<f64>,
    /// R × S × 7.
    pub obj_pose: Vec<f64>,
    /// R × S × 17.
    pub joint_pos: Vec<f64>,
    /// R × S × 2: hand–object normal force (N), deepest penetration (m).
    pub contact: Vec<f64>,
}

/// Stacks the traces of `results` (module docs of [`TraceBatch`]).
pub fn stack_traces(results: &[EpisodeResult]) -> TraceBatch {
    let traced: Vec<(usize, &Trace)> = results
        .iter()
        .enumerate()
        .filter_map(|(i, r)| r.trace.as_ref().map(|t| (i, t)))
        .collect();
    let steps = traced.iter().map(|(_, t)| t.palm_pose.len()).max().unwrap_or(0);
    fn pad<const W: usize>(rows: &[[f64; W]], steps: usize, out: &mut Vec<f64>) {
        for r in rows {
            out.extend_from_slice(r);
        }
        out.extend(std::iter::repeat_n(f64::NAN, (steps - rows.len()) * W));
    }
    let mut b = TraceBatch {
        index: Vec::new(),
        steps,
        palm_pose: Vec::new(),
        obj_pose: Vec::new(),
        joint_pos: Vec::new(),
        contact: Vec::new(),
    };
    for (i, t) in traced {
        b.index.push(i);
        pad(&t.palm_pose, steps, &mut b.palm_pose);
        pad(&t.obj_pose, steps, &mut b.obj_pose);
        pad(&t.joint_pos, steps, &mut b.joint_pos);
        pad(&t.contact, steps, &mut b.contact);
    }
    b
}

/// Default capacity of the warm-up cache (entries, module docs): two rotation windows of the GraspM3 training
/// config (192 episodes per iteration), at most ≈ 100 MB with the built-in objects ([`WARMUP_ENTRY_BYTES`]).
pub const DEFAULT_WARMUP_CACHE: usize = 512;

/// Upper bound of the heap size of one warm-up cache entry with the built-in hand and a built-in object:
/// ≈ 85 kB for the hand's world plus ≈ 5 kB per convex piece of the object (87 kB for a box, 125 kB for
/// the 4-piece bottle, 197 kB for the 22-piece mug; `tests/engine_cache_memory.rs`).
pub const WARMUP_ENTRY_BYTES: usize = 220_000;

/// What a warm-up depends on (module docs "Warm-up reuse"): the episode fields except the plan, bit for bit.
#[derive(Clone, Debug, PartialEq, Eq, Hash)]
struct WarmupKey {
    object_id: usize,
    /// scale, rotation (row-major), reset command, mass, friction as `f64::to_bits`.
    bits: [u64; 24],
}

impl WarmupKey {
    fn of(e: &Episode) -> WarmupKey {
        let mut bits = [0u64; 24];
        let values = std::iter::once(e.scale)
            .chain((0..9).map(|k| e.rotation[(k / 3, k % 3)]))
            .chain(e.reset_command)
            .chain([e.mass, e.friction]);
        for (b, v) in bits.iter_mut().zip(values) {
            *b = v.to_bits();
        }
        WarmupKey {
            object_id: e.object_id,
            bits,
        }
    }
}

/// An episode after its warm-up.
struct Warmed {
    /// Its result so far: the observation and `steps`, or the divergence (status, reason).
    result: EpisodeResult,
    /// The world after the warm-up; `None` when the warm-up diverged.
    scene: Option<SceneSnapshot>,
}

/// Counters of the warm-up cache since the engine was made.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct WarmupCacheStats {
    /// Maximum entries.
    pub capacity: usize,
    /// Entries held now.
    pub entries: usize,
    /// Distinct warm-ups of a call found in the cache.
    pub hits: u64,
    /// Distinct warm-ups of a call not found (simulated).
    pub misses: u64,
}

/// The LRU cache of warm-ups (module docs).
#[derive(Default)]
struct WarmupCache {
    capacity: usize,
    tick: u64,
    /// Each entry with the tick of its last use.
    entries: HashMap<WarmupKey, (Arc<Warmed>, u64)>,
    /// Last-use tick → key, oldest first.
    order: BTreeMap<u64, WarmupKey>,
    hits: u64,
    misses: u64,
}

impl WarmupCache {
    fn get(&mut self, key: &WarmupKey) -> Option<Arc<Warmed>> {
        self.tick += 1;
        let (warm, used) = self.entries.get_mut(key)?;
        self.order.remove(used);
        *used = self.tick;
        self.order.insert(self.tick, key.clone());
        self.hits += 1;
        Some(warm.clone())
    }

    fn insert(&mut self, key: WarmupKey, warm: Arc<Warmed>) {
        self.tick += 1;
        if let Some((_, used)) = self.entries.insert(key.clone(), (warm, self.tick)) {
            self.order.remove(&used);
        }
        self.order.insert(self.tick, key);
        self.shrink();
    }

    fn shrink(&mut self) {
        while self.entries.len() > self.capacity {
            let (_, oldest) = self.order.pop_first().expect("order lists every entry");
            self.entries.remove(&oldest);
        }
    }
}

/// The rollout engine: one hand, one task configuration, the registered objects, the warm-up cache.
pub struct Engine {
    template: SceneTemplate,
    objects: ObjectSet,
    warmups: Mutex<WarmupCache>,
}

impl Engine {
    /// An engine for `hand` under `config`, with a warm-up cache of [`DEFAULT_WARMUP_CACHE`] entries.
    pub fn new(hand: HandModel, config: TaskConfig) -> Result<Engine> {
        Ok(Engine {
            template: SceneTemplate::new(Arc::new(hand), &config)?,
            objects: ObjectSet::new(),
            warmups: Mutex::new(WarmupCache {
                capacity: DEFAULT_WARMUP_CACHE,
                ..Default::default()
            }),
        })
    }

    fn cache(&self) -> std::sync::MutexGuard<'_, WarmupCache> {
        // Nothing panics while holding the lock (map operations only).
        self.warmups.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// Sets the warm-up cache's capacity in entries (module docs; 0 = no reuse: every episode from
    /// scratch), dropping the least recently used entries beyond it.
    pub fn set_warmup_cache(&self, capacity: usize) {
        let mut c = self.cache();
        c.capacity = capacity;
        c.shrink();
    }

    /// Drops every cached warm-up (the counters stay).
    pub fn clear_warmup_cache(&self) {
        let mut c = self.cache();
        c.entries.clear();
        c.order.clear();
    }

    pub fn warmup_cache_stats(&self) -> WarmupCacheStats {
        let c = self.cache();
        WarmupCacheStats {
            capacity: c.capacity,
            entries: c.entries.len(),
            hits: c.hits,
            misses: c.misses,
        }
    }

    /// An engine for the hand URDF at `path`, built with `config.hand_model`.
    pub fn from_urdf(path: impl AsRef<std::path::Path>, config: TaskConfig) -> Result<Engine> {
        config.validate()?;
        let hand = HandModel::from_urdf(path, &config.hand_model)?;
        Engine::new(hand, config)
    }

    pub fn config(&self) -> &TaskConfig {
        self.template.config()
    }

    pub fn hand(&self) -> &HandModel {
        self.template.hand()
    }

    pub fn template(&self) -> &SceneTemplate {
        &self.template
    }

    pub fn objects(&self) -> &ObjectSet {
        &self.objects
    }

    /// Registers an object (see [`ObjectSet::register`]; pieces simplified to `config.object.hull_budget`).
    pub fn register_object(
        &mut self,
        name: &str,
        pieces: &[Vec<nalgebra::Point3<f64>>],
        surface_points: &[nalgebra::Point3<f64>],
    ) -> Result<usize> {
        let budget = self.config().object.hull_budget;
        self.objects.register(name, pieces, surface_points, budget)
    }

    /// The convex pieces of object `id` exactly as simulated: each piece's hull vertices after simplification
    /// to `config.object.hull_budget` (normalised mesh frame, unscaled), so another engine can collide with
    /// the same geometry and sum the same mass properties.
    pub fn object_hulls(&self, id: usize) -> Result<Vec<Vec<nalgebra::Point3<f64>>>> {
        Ok(self
            .objects
            .get(id, "object_id")?
            .pieces
            .iter()
            .map(|p| p.hull.points().to_vec())
            .collect())
    }

    /// The hand exactly as simulated (docs/architecture.md `describe_hand()`).
    pub fn describe_hand(&self) -> HandDescription {
        let s = &self.config().scene;
        let h = &self.config().hand;
        let mut description = self.hand().describe(&HandContext {
            root_pos: s.hand_root.into(),
            wrist_offset: s.wrist_offset(),
            link_linear_damping: h.link_linear_damping,
            link_angular_damping: h.link_angular_damping,
            wrist_angle_limits: self.config().quirks.wrist_angle_limits,
        });
        if !self.config().quirks.drive_effort_limits {
            for j in &mut description.joints {
                j.max_force = f64::MAX;
            }
        }
        description
    }

    fn validate(&self, episodes: &[Episode], with_plans: bool) -> Result<()> {
        let finite = |name: String, v: &[f64]| -> Result<()> {
            match v.iter().position(|x| !x.is_finite()) {
                None => Ok(()),
                Some(c) => Err(Error::arg(name, format!("column {c} is not finite ({})", v[c]))),
            }
        };
        for (i, e) in episodes.iter().enumerate() {
            self.objects.get(e.object_id, &format!("object_id[{i}]"))?;
            if !(e.scale.is_finite() && e.scale > 0.0) {
                return Err(Error::arg(
                    format!("scale[{i}]"),
                    format!("must be finite and > 0, got {}", e.scale),
                ));
            }
            check_rotation_matrix(&format!("rotation[{i}]"), &e.rotation)?;
            finite(format!("reset_command[{i}]"), &e.reset_command)?;
            if !(e.mass.is_finite() && e.mass > 0.0) {
                return Err(Error::arg(
                    format!("mass[{i}]"),
                    format!("must be finite and > 0, got {}", e.mass),
                ));
            }
            if !(e.friction.is_finite() && e.friction >= 0.0) {
                return Err(Error::arg(
                    format!("friction[{i}]"),
                    format!("must be finite and ≥ 0, got {}", e.friction),
                ));
            }
            if with_plans {
                for (k, frame) in e.plan.iter().enumerate() {
                    finite(format!("plans[{i}][{k}]"), frame)?;
                }
            }
        }
        Ok(())
    }

    /// Reset + warm-up only (plans ignored): the observation fields of each result (`palm_pose0`,
    /// `obj_pose0`, `settled_pos`), its `status` and `steps`. Keeps each world after warm-up in the warm-up
    /// cache, for the rollouts of the same episodes (module docs).
    pub fn observe(&self, episodes: &[Episode], num_threads: Option<usize>) -> Result<Vec<EpisodeResult>> {
        self.validate(episodes, false)?;
        parallel::install(num_threads, || self.run_batch(episodes, true, |_| (0, false, false)))
    }

    /// Rolls out every episode (module docs). Errors (bad input) come before any simulation; divergence is
    /// a per-episode status, never an error.
    pub fn rollout(&self, episodes: &[Episode], options: &RolloutOptions) -> Result<Vec<EpisodeResult>> {
        self.validate(episodes, true)?;
        if !options.record.is_empty() && options.record.len() != episodes.len() {
            return Err(Error::arg(
                "record",
                format!(
                    "expected one flag per episode ({}), got {}",
                    episodes.len(),
                    options.record.len()
                ),
            ));
        }
        let record = |i: usize| options.record.get(i).copied().unwrap_or(false);
        parallel::install(options.num_threads, || {
            self.run_batch(episodes, false, |i| {
                (episodes[i].plan.len(), record(i), options.early_stop)
            })
        })
    }

    /// Runs every episode; `how(i)` = (plan frames, record, early stop) of episode i. Without a cache,
    /// each from scratch; with one, each distinct warm-up once (cached, or simulated and, with `insert`,
    /// cached), then every episode sharing it from a copy of its world. Only `observe` inserts: it announces
    /// the rollout of the same episodes, while a rollout without it (a replay) would fill the cache with
    /// worlds nobody asks for again.
    fn run_batch(
        &self,
        episodes: &[Episode],
        insert: bool,
        how: impl Fn(usize) -> (usize, bool, bool) + Sync,
    ) -> Vec<EpisodeResult> {
        if self.cache().capacity == 0 {
            return episodes
                .par_iter()
                .enumerate()
                .map(|(i, e)| {
                    let (plan_len, record, early_stop) = how(i);
                    self.run_guarded(e, plan_len, record, early_stop)
                })
                .collect();
        }
        let mut group_of: HashMap<WarmupKey, usize> = HashMap::new();
        let mut groups: Vec<(WarmupKey, Vec<usize>)> = Vec::new();
        for (i, e) in episodes.iter().enumerate() {
            let key = WarmupKey::of(e);
            match group_of.get(&key) {
                Some(&g) => groups[g].1.push(i),
                None => {
                    group_of.insert(key.clone(), groups.len());
                    groups.push((key, vec![i]));
                }
            }
        }
        let done: Vec<(usize, EpisodeResult)> = groups
            .into_par_iter()
            .flat_map(|(key, members)| {
                let Some(warm) = self.warmed(key, &episodes[members[0]], insert, insert || members.len() > 1) else {
                    // A lone episode not to cache: from scratch, sparing the copies.
                    let (i, (plan_len, record, early_stop)) = (members[0], how(members[0]));
                    return vec![(i, self.run_guarded(&episodes[i], plan_len, record, early_stop))];
                };
                members
                    .into_par_iter()
                    .map(|i| {
                        let (plan_len, record, early_stop) = how(i);
                        (
                            i,
                            self.continue_guarded(&warm, &episodes[i], plan_len, record, early_stop),
                        )
                    })
                    .collect::<Vec<_>>()
            })
            .collect();
        let mut out: Vec<Option<EpisodeResult>> = vec![None; episodes.len()];
        for (i, r) in done {
            out[i] = Some(r);
        }
        out.into_iter()
            .map(|r| r.expect("every episode is in one group"))
            .collect()
    }

    /// The warm-up of `key` (= the key of `e`): cached; else, with `simulate`, simulated (and cached
    /// with `insert`); else `None`.
    fn warmed(&self, key: WarmupKey, e: &Episode, insert: bool, simulate: bool) -> Option<Arc<Warmed>> {
        {
            let mut c = self.cache();
            if let Some(w) = c.get(&key) {
                return Some(w);
            }
            c.misses += 1;
        }
        if !simulate {
            return None;
        }
        let mut result = EpisodeResult::pending();
        let run = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
            self.warm_up(e, &mut result).map(|s| s.snapshot())
        }));
        let scene = match run {
            Ok(Ok(snapshot)) => Some(snapshot),
            Ok(Err(reason)) => {
                result.diverge(reason);
                None
            }
            Err(panic) => {
                result.diverge(format!(
                    "panic inside the physics engine: {}",
                    crate::error::panic_message(panic.as_ref())
                ));
                None
            }
        };
        let warm = Arc::new(Warmed { result, scene });
        if insert {
            self.cache().insert(key, warm.clone());
        }
        Some(warm)
    }

    /// Episode `e` from its warm-up `warm`, as [`Self::run_guarded`] would have run it from scratch.
    fn continue_guarded(
        &self,
        warm: &Warmed,
        e: &Episode,
        plan_len: usize,
        record: bool,
        early_stop: bool,
    ) -> EpisodeResult {
        let mut out = warm.result.clone();
        let Some(snapshot) = &warm.scene else { return out };
        guarded(&mut out, |out| {
            let mut scene = Scene::restore(&self.template, snapshot);
            self.play(&mut scene, e, plan_len, record, early_stop, out)
        });
        out
    }

    /// One episode from scratch under `catch_unwind`: a panic inside rapier becomes status `diverged`.
    fn run_guarded(&self, e: &Episode, plan_len: usize, record: bool, early_stop: bool) -> EpisodeResult {
        let mut out = EpisodeResult::pending();
        guarded(&mut out, |out| {
            let mut scene = self.warm_up(e, out)?;
            self.play(&mut scene, e, plan_len, record, early_stop, out)
        });
        out
    }

    /// `n` physics steps, counted in `out.steps`. `Err` = diverged, with the reason.
    fn step(scene: &mut Scene, n: usize, out: &mut EpisodeResult) -> std::result::Result<(), String> {
        for _ in 0..n {
            // A step that diverged was still simulated: it counts.
            let stepped = scene.step();
            out.steps += 1;
            stepped.map_err(|d| format!("{} (physics step {})", d.0, out.steps))?;
        }
        Ok(())
    }

    /// The protocol of the module docs up to control step 0: reset, object placed, warm-up, the observation
    /// written into `out`. `Err` = diverged, with the reason.
    fn warm_up(&self, e: &Episode, out: &mut EpisodeResult) -> std::result::Result<Scene<'_>, String> {
        let tpl = &self.template;
        let cfg = tpl.config();
        let shape = self
            .objects
            .get(e.object_id, "object_id")
            .map_err(|err| err.to_string())?;
        let mut scene = Scene::new(tpl, &tpl.joint_targets(&e.reset_command));
        Self::step(&mut scene, cfg.timing.steps_before_object, out)?;
        scene.place_object(
            shape,
            &e.rotation,
            &ObjectParams {
                scale: e.scale,
                mass: e.mass,
                friction: e.friction,
            },
        );
        Self::step(&mut scene, cfg.timing.warmup_steps, out)?;

        // Control step 0: the observation.
        let obj0 = scene.object_pose();
        out.palm_pose0 = pose7(&scene.palm_pose());
        out.obj_pose0 = pose7(&obj0);
        out.settled_pos = obj0.translation.vector.into();
        Ok(scene)
    }

    /// The rest of the protocol from control step 0 (the scene just after [`Self::warm_up`]), writing into
    /// `out` as it goes (so a divergence keeps what was measured). `Err` = diverged, with the reason.
    fn play(
        &self,
        scene: &mut Scene,
        e: &Episode,
        plan_len: usize,
        record: bool,
        early_stop: bool,
        out: &mut EpisodeResult,
    ) -> std::result::Result<(), String> {
        let tpl = &self.template;
        let cfg = tpl.config();
        let crit = &cfg.criteria;
        let obj0 = scene.object_pose();
        let settled = obj0.translation.vector;
        let mut trace = record.then(Trace::default);
        let record_row = |scene: &Scene, obj: &Isometry3<f64>, trace: &mut Option<Trace>| {
            if let Some(t) = trace {
                t.palm_pose.push(pose7(&scene.palm_pose()));
                t.obj_pose.push(pose7(obj));
                t.joint_pos.push(scene.joint_positions());
                let (force, depth) = scene.hand_object_contact();
                t.contact.push([force, depth]);
            }
        };
        record_row(scene, &obj0, &mut trace);
        let mut latched = crit.update_latch(false, &obj0.translation.vector.into());
        let mut success_step = if latched { 0 } else { -1 };
        let mut max_lift: f64 = 0.0;
        let mut obj = obj0;
        let mut quiet = 0;
        // The links' positions under every frame's targets, for the early stop (computed when first needed).
        let mut reach: Option<Vec<Vec<Point3<f64>>>> = None;

        for (k, frame) in e.plan.iter().take(plan_len).enumerate() {
            scene.set_targets(&tpl.joint_targets(frame));
            let stepped = Self::step(scene, cfg.timing.steps_per_control, out);
            if let Err(reason) = stepped {
                out.trace = trace;
                return Err(reason);
            }
            obj = scene.object_pose();
            let lift = obj.translation.z - settled.z;
            max_lift = max_lift.max(lift);
            latched = crit.update_latch(latched, &obj.translation.vector.into());
            if latched && success_step < 0 {
                success_step = k as i64 + 1;
            }
            record_row(scene, &obj, &mut trace);
            if early_stop {
                let es = &cfg.early_stop;
                let at_rest =
                    scene.object_speed() < es.rest_speed && scene.object_angular_speed() < es.rest_angular_speed;
                let decided = at_rest && {
                    let path = reach
                        .get_or_insert_with(|| e.plan.iter().take(plan_len).map(|f| tpl.link_origins(f)).collect());
                    scene.out_of_reach(&path[k + 1..], es.reach_margin)
                };
                quiet = if decided { quiet + 1 } else { 0 };
                if quiet >= es.quiet_steps {
                    break;
                }
            }
        }

        let final_lift = obj.translation.z - settled.z;
        out.success = latched;
        out.success_step = success_step;
        out.max_lift = max_lift;
        out.final_lift = final_lift;
        out.final_obj_pos = obj.translation.vector.into();
        out.final_obj_quat = quat_to_xyzw(&obj.rotation);
        out.held = crit.held(final_lift, scene.object_touches_hand());
        out.trace = trace;
        Ok(())
    }
}

/// Runs `f` under `catch_unwind`: an `Err` (a divergence) or a panic inside rapier marks `out` diverged with
/// its reason; what `f` measured before is kept.
fn guarded(out: &mut EpisodeResult, f: impl FnOnce(&mut EpisodeResult) -> std::result::Result<(), String>) {
    let run = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| f(&mut *out)));
    match run {
        Ok(Ok(())) => {}
        Ok(Err(reason)) => out.diverge(reason),
        Err(panic) => {
            let msg = crate::error::panic_message(panic.as_ref());
            out.diverge(format!("panic inside the physics engine: {msg}"));
        }
    }
}
