//! Bindings of the rollout engine (`warp_core::rollout::Engine`): the `Engine` class and
//! `default_task_config()`.
//!
//! Conversion only: the batch dict's arrays (any float dtype; integer dtypes for ids and lengths) are
//! shape-checked against N (errors name the key: "batch['plans']: expected (N, L, 12) with N = 3, got
//! (3, 70)"), copied into `Episode`s, run with the GIL released, and the results returned as NumPy
//! arrays. Value checks (NaN, ranges, rotations) are the core's.

use std::sync::RwLock;

use nalgebra::{Matrix3, Point3};
use numpy::ndarray::{ArrayD, IxDyn};
use numpy::{AllowTypeChange, IntoPyArray, PyArrayLikeDyn};
use pyo3::exceptions::PyRuntimeError;
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList};

use warp_core::Error;
use warp_core::hand::{NUM_COMMANDS, NUM_JOINTS, NUM_WRIST_COMMANDS};
use warp_core::rollout::{self, Episode, EpisodeResult, RolloutOptions, Status};
use warp_core::task::{Profile, TaskConfig};

use crate::errors::{guard, to_py};

const BATCH_KEYS: [&str; 8] = [
    "object_id",
    "scale",
    "rotation",
    "reset_command",
    "plans",
    "lengths",
    "mass",
    "friction",
];

fn arg(name: impl Into<String>, msg: impl Into<String>) -> PyErr {
    to_py(Error::arg(name, msg))
}

/// A non-finite value in `data` → a ValueError naming `name` and the flat index.
fn finite(name: &str, data: &[f64]) -> PyResult<()> {
    match data.iter().position(|v| !v.is_finite()) {
        None => Ok(()),
        Some(i) => Err(arg(name, format!("element {i} is {} (must be finite)", data[i]))),
    }
}

fn tuple(dims: &[usize]) -> String {
    match dims.len() {
        1 => format!("({},)", dims[0]),
        _ => format!("({})", dims.iter().map(usize::to_string).collect::<Vec<_>>().join(", ")),
    }
}

/// A NumPy array read out of the batch: its shape and C-order data.
struct Read<T> {
    shape: Vec<usize>,
    data: Vec<T>,
}

/// `np.asarray(value)` with its dtype kind checked against `kinds` ("f", "i", "u", "b").
fn as_array<'py>(name: &str, value: &Bound<'py, PyAny>, kinds: &str, what: &str) -> PyResult<Bound<'py, PyAny>> {
    let a = value.py().import("numpy")?.call_method1("asarray", (value,))?;
    let kind: String = a.getattr("dtype")?.getattr("kind")?.extract()?;
    if !kinds.contains(kind.as_str()) {
        let dtype = a.getattr("dtype")?.str()?.to_string();
        return Err(arg(name, format!("expected {what}, got dtype {dtype}")));
    }
    Ok(a)
}

fn read_f64(name: &str, value: &Bound<'_, PyAny>) -> PyResult<Read<f64>> {
    let a = as_array(name, value, "fiu", "a float array")?;
    let a: PyArrayLikeDyn<f64, AllowTypeChange> = a.extract()?;
    let v = a.as_array();
    Ok(Read {
        shape: v.shape().to_vec(),
        data: v.iter().copied().collect(),
    })
}

fn read_i64(name: &str, value: &Bound<'_, PyAny>) -> PyResult<Read<i64>> {
    let a = as_array(name, value, "iu", "an integer array")?;
    let a: PyArrayLikeDyn<i64, AllowTypeChange> = a.extract()?;
    let v = a.as_array();
    Ok(Read {
        shape: v.shape().to_vec(),
        data: v.iter().copied().collect(),
    })
}

fn read_bool(name: &str, value: &Bound<'_, PyAny>) -> PyResult<Read<bool>> {
    let a = as_array(name, value, "b", "a bool array")?;
    let a: PyArrayLikeDyn<bool, AllowTypeChange> = a.extract()?;
    let v = a.as_array();
    Ok(Read {
        shape: v.shape().to_vec(),
        data: v.iter().copied().collect(),
    })
}

/// Checks `shape` against `expect` (None = any size, named by `names`).
fn check_shape(name: &str, shape: &[usize], expect: &[Option<usize>], names: &[&str], n: usize) -> PyResult<()> {
    let ok = shape.len() == expect.len() && shape.iter().zip(expect).all(|(s, e)| e.is_none_or(|e| *s == e));
    if ok {
        return Ok(());
    }
    Err(arg(
        name,
        format!("expected ({}) with N = {n}, got {}", names.join(", "), tuple(shape)),
    ))
}

/// The batch dict → episodes. `with_plans = false` (observe) makes `plans` / `lengths` optional.
fn read_batch(batch: &Bound<'_, PyDict>, with_plans: bool) -> PyResult<Vec<Episode>> {
    for key in batch.keys() {
        let key: String = key.extract().map_err(|_| arg("batch", "keys must be strings"))?;
        if !BATCH_KEYS.contains(&key.as_str()) {
            return Err(arg(
                "batch",
                format!("unknown key '{key}' (expected {})", BATCH_KEYS.join(", ")),
            ));
        }
    }
    let get = |key: &str, required: bool| -> PyResult<Option<Bound<'_, PyAny>>> {
        match batch.get_item(key)? {
            Some(v) => Ok(Some(v)),
            None if required => Err(arg("batch", format!("missing key '{key}'"))),
            None => Ok(None),
        }
    };
    let name = |k: &str| format!("batch['{k}']");
    let ids = read_i64(&name("object_id"), &get("object_id", true)?.unwrap())?;
    if ids.shape.len() != 1 {
        return Err(arg(
            name("object_id"),
            format!("expected (N,), got {}", tuple(&ids.shape)),
        ));
    }
    let n = ids.shape[0];
    let vector = |k: &str| -> PyResult<Vec<f64>> {
        let r = read_f64(&name(k), &get(k, true)?.unwrap())?;
        check_shape(&name(k), &r.shape, &[Some(n)], &["N"], n)?;
        Ok(r.data)
    };
    let scale = vector("scale")?;
    let mass = vector("mass")?;
    let friction = vector("friction")?;
    let rotation = read_f64(&name("rotation"), &get("rotation", true)?.unwrap())?;
    check_shape(
        &name("rotation"),
        &rotation.shape,
        &[Some(n), Some(3), Some(3)],
        &["N", "3", "3"],
        n,
    )?;
    let reset = read_f64(&name("reset_command"), &get("reset_command", true)?.unwrap())?;
    check_shape(
        &name("reset_command"),
        &reset.shape,
        &[Some(n), Some(12)],
        &["N", "12"],
        n,
    )?;

    let mut plans: Vec<Vec<[f64; 12]>> = vec![Vec::new(); n];
    let plans_in = get("plans", with_plans)?;
    let lengths_in = get("lengths", with_plans)?;
    if let (Some(p), Some(l)) = (&plans_in, &lengths_in) {
        let p = read_f64(&name("plans"), p)?;
        check_shape(
            &name("plans"),
            &p.shape,
            &[Some(n), None, Some(12)],
            &["N", "L", "12"],
            n,
        )?;
        let l = read_i64(&name("lengths"), l)?;
        check_shape(&name("lengths"), &l.shape, &[Some(n)], &["N"], n)?;
        let max_len = p.shape[1];
        for (i, plan) in plans.iter_mut().enumerate() {
            let len = l.data[i];
            if len < 0 || len as usize > max_len {
                return Err(arg(
                    format!("{}[{i}]", name("lengths")),
                    format!("must be in [0, L = {max_len}], got {len}"),
                ));
            }
            let rows = &p.data[i * max_len * 12..(i * max_len + len as usize) * 12];
            *plan = rows
                .chunks_exact(12)
                .map(|c| c.try_into().expect("12 columns"))
                .collect();
        }
    } else if plans_in.is_some() != lengths_in.is_some() {
        return Err(arg("batch", "'plans' and 'lengths' go together: give both or neither"));
    }

    let mut episodes = Vec::with_capacity(n);
    for i in 0..n {
        let id = ids.data[i];
        if id < 0 {
            return Err(arg(
                format!("{}[{i}]", name("object_id")),
                format!("must be ≥ 0, got {id}"),
            ));
        }
        let r = &rotation.data[i * 9..i * 9 + 9];
        episodes.push(Episode {
            object_id: id as usize,
            scale: scale[i],
            rotation: Matrix3::from_row_slice(r),
            reset_command: reset.data[i * 12..i * 12 + 12].try_into().expect("12 columns"),
            plan: std::mem::take(&mut plans[i]),
            mass: mass[i],
            friction: friction[i],
        });
    }
    Ok(episodes)
}

fn array<'py, T: numpy::Element>(py: Python<'py>, shape: &[usize], data: Vec<T>) -> PyResult<Bound<'py, PyAny>> {
    let a = ArrayD::from_shape_vec(IxDyn(shape), data).map_err(|e| PyRuntimeError::new_err(e.to_string()))?;
    Ok(a.into_pyarray(py).into_any())
}

fn flat<const W: usize>(rows: impl Iterator<Item = [f64; W]>) -> Vec<f64> {
    rows.flat_map(|r| r.into_iter()).collect()
}

fn status_arrays<'py>(py: Python<'py>, d: &Bound<'py, PyDict>, results: &[EpisodeResult]) -> PyResult<()> {
    let n = results.len();
    d.set_item(
        "steps",
        array(py, &[n], results.iter().map(|r| r.steps as i64).collect())?,
    )?;
    d.set_item(
        "status",
        array(py, &[n], results.iter().map(|r| r.status as u8).collect())?,
    )?;
    d.set_item(
        "status_reason",
        PyList::new(py, results.iter().map(|r| r.status_reason.clone()))?,
    )?;
    Ok(())
}

/// The dexwarp rollout engine: one hand, one task configuration, registered objects.
#[pyclass(name = "Engine", module = "dexwarp_rs._native", frozen)]
struct PyEngine {
    inner: RwLock<rollout::Engine>,
}

impl PyEngine {
    fn read(&self) -> std::sync::RwLockReadGuard<'_, rollout::Engine> {
        self.inner.read().unwrap_or_else(|e| e.into_inner())
    }
}

#[pymethods]
impl PyEngine {
    /// `Engine(hand_urdf, config_json="{}", warmup_cache=512)`: the hand URDF, TaskConfig overrides as JSON
    /// (see `default_task_config()`; e.g. '{"profile": "challenge"}') and the capacity of the warm-up cache
    /// in entries (worlds after warm-up that `observe` keeps for the rollouts of the same episodes; 0 = off).
    #[new]
    #[pyo3(signature = (hand_urdf, config_json = "{}", warmup_cache = rollout::DEFAULT_WARMUP_CACHE))]
    fn new(py: Python<'_>, hand_urdf: &str, config_json: &str, warmup_cache: usize) -> PyResult<Self> {
        let (path, json) = (hand_urdf.to_string(), config_json.to_string());
        let engine = py.detach(|| {
            guard("Engine()", || {
                rollout::Engine::from_urdf(&path, TaskConfig::from_json(&json)?)
            })
        })?;
        engine.set_warmup_cache(warmup_cache);
        Ok(PyEngine {
            inner: RwLock::new(engine),
        })
    }

    /// Sets the warm-up cache's capacity in entries (0 = every episode from scratch), dropping the least
    /// recently used entries beyond it.
    fn set_warmup_cache(&self, py: Python<'_>, capacity: usize) {
        py.detach(|| self.read().set_warmup_cache(capacity))
    }

    /// Drops every cached warm-up.
    fn clear_warmup_cache(&self, py: Python<'_>) {
        py.detach(|| self.read().clear_warmup_cache())
    }

    /// The warm-up cache: `capacity`, `entries`, and since the engine was made `hits` / `misses` (distinct
    /// warm-ups of a call found cached / simulated).
    fn warmup_cache_stats<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let s = self.read().warmup_cache_stats();
        let d = PyDict::new(py);
        d.set_item("capacity", s.capacity)?;
        d.set_item("entries", s.entries)?;
        d.set_item("hits", s.hits)?;
        d.set_item("misses", s.misses)?;
        Ok(d)
    }

    /// Registers an object: `pieces` is a list of (V_i, 3) vertex arrays (its convex pieces, normalised
    /// mesh frame), `surface_points` an (M, 3) array of surface samples. Returns its id.
    fn register_object(
        &self,
        py: Python<'_>,
        name: &str,
        pieces: &Bound<'_, PyAny>,
        surface_points: &Bound<'_, PyAny>,
    ) -> PyResult<usize> {
        let points = |label: String, v: &Bound<'_, PyAny>| -> PyResult<Vec<Point3<f64>>> {
            let r = read_f64(&label, v)?;
            if r.shape.len() != 2 || r.shape[1] != 3 {
                return Err(arg(label, format!("expected (V, 3), got {}", tuple(&r.shape))));
            }
            Ok(r.data.chunks_exact(3).map(|c| Point3::new(c[0], c[1], c[2])).collect())
        };
        let mut piece_points = Vec::new();
        for (i, p) in pieces
            .try_iter()
            .map_err(|_| arg("pieces", "expected a list of (V, 3) arrays"))?
            .enumerate()
        {
            piece_points.push(points(format!("pieces[{i}]"), &p?)?);
        }
        let surface = points("surface_points".into(), surface_points)?;
        let name = name.to_string();
        py.detach(|| {
            let mut e = self.inner.write().unwrap_or_else(|e| e.into_inner());
            guard("register_object", || e.register_object(&name, &piece_points, &surface))
        })
    }

    /// Registered object names, in id order.
    fn object_names(&self) -> Vec<String> {
        self.read().objects().names()
    }

    /// The convex pieces of object `object_id` as simulated: a list of (V_i, 3) hull-vertex arrays
    /// (simplified to `object.hull_budget`, normalised mesh frame).
    fn object_hulls<'py>(&self, py: Python<'py>, object_id: i64) -> PyResult<Bound<'py, PyList>> {
        let id = usize::try_from(object_id).map_err(|_| arg("object_id", format!("must be ≥ 0, got {object_id}")))?;
        let hulls = guard("object_hulls", || self.read().object_hulls(id))?;
        let arrays = hulls
            .into_iter()
            .map(|h| array(py, &[h.len(), 3], h.iter().flat_map(|p| [p.x, p.y, p.z]).collect()))
            .collect::<PyResult<Vec<_>>>()?;
        PyList::new(py, arrays)
    }

    /// The hand exactly as simulated (links, joints, colliders; docs/architecture.md).
    fn describe_hand<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        let json =
            serde_json::to_string(&self.read().describe_hand()).map_err(|e| PyRuntimeError::new_err(e.to_string()))?;
        py.import("json")?.call_method1("loads", (json,))
    }

    /// The effective TaskConfig (defaults + overrides) as a dict.
    fn task_config<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        py.import("json")?
            .call_method1("loads", (self.read().config().to_json(),))
    }

    /// The task's joint-target rule (task-spec §4): 12-D commands (..., 12) → the 17 PD targets (..., 17) in
    /// Isaac DOF order, exactly as the episodes apply them (wrist offset, couplings, clamps).
    fn joint_targets<'py>(&self, py: Python<'py>, commands: &Bound<'py, PyAny>) -> PyResult<Bound<'py, PyAny>> {
        let c = read_f64("commands", commands)?;
        if c.shape.last() != Some(&NUM_COMMANDS) {
            return Err(arg(
                "commands",
                format!("expected shape (..., {NUM_COMMANDS}), got {}", tuple(&c.shape)),
            ));
        }
        finite("commands", &c.data)?;
        let rows: Vec<[f64; NUM_COMMANDS]> = c
            .data
            .chunks_exact(NUM_COMMANDS)
            .map(|r| r.try_into().unwrap())
            .collect();
        let out = py.detach(|| {
            let e = self.read();
            flat(rows.iter().map(|r| e.template().joint_targets(r)))
        });
        let mut shape = c.shape.clone();
        *shape.last_mut().unwrap() = NUM_JOINTS;
        array(py, &shape, out)
    }

    /// One update of the challenge's latched success flag (task-spec §8) for N episodes: `latched` (N,) bool
    /// and the object positions `pos` (N, 3) after a control step → the new flags (N,).
    fn update_success<'py>(
        &self,
        py: Python<'py>,
        latched: &Bound<'py, PyAny>,
        pos: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyAny>> {
        let l = read_bool("latched", latched)?;
        let p = read_f64("pos", pos)?;
        let n = l.data.len();
        check_shape("latched", &l.shape, &[None], &["N"], n)?;
        check_shape("pos", &p.shape, &[Some(n), Some(3)], &["N", "3"], n)?;
        let engine = self.read();
        let crit = &engine.config().criteria;
        let out = l
            .data
            .iter()
            .zip(p.data.chunks_exact(3))
            .map(|(&f, x)| crit.update_latch(f, &Point3::new(x[0], x[1], x[2])))
            .collect();
        array(py, &[n], out)
    }

    /// The task's `held` rule at plan end (method.md §3) for N episodes: `lift` (N,) m, `touching` (N,) bool.
    fn held<'py>(
        &self,
        py: Python<'py>,
        lift: &Bound<'py, PyAny>,
        touching: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyAny>> {
        let l = read_f64("lift", lift)?;
        let t = read_bool("touching", touching)?;
        let n = l.data.len();
        check_shape("lift", &l.shape, &[None], &["N"], n)?;
        check_shape("touching", &t.shape, &[Some(n)], &["N"], n)?;
        let engine = self.read();
        let crit = &engine.config().criteria;
        let out = l
            .data
            .iter()
            .zip(&t.data)
            .map(|(&x, &touch)| crit.held(x, touch))
            .collect();
        array(py, &[n], out)
    }

    /// Where the object is placed after the reset steps (task-spec §5.3), given `min_z`, the lowest z of its
    /// rotated, scaled surface samples: (3,).
    fn spawn_position<'py>(&self, py: Python<'py>, min_z: f64) -> PyResult<Bound<'py, PyAny>> {
        finite("min_z", &[min_z])?;
        let p = self.read().config().spawn_position(min_z);
        array(py, &[3], vec![p.x, p.y, p.z])
    }

    /// The friction coefficient of a pair of colliders with coefficients `a` and `b` under the engine's
    /// `contact.friction_combine` rule.
    fn combine_friction(&self, a: f64, b: f64) -> PyResult<f64> {
        finite("a", &[a])?;
        finite("b", &[b])?;
        Ok(self.read().config().contact.friction_combine.combine(a, b))
    }

    /// Physics steps of an episode whose plan has `plan_len` frames, without early stop: reset, warm-up and
    /// `steps_per_control` per frame (the `steps` an episode reports).
    fn episode_steps(&self, plan_len: usize) -> usize {
        self.read().config().episode_steps(plan_len)
    }

    /// Reset + warm-up only: `palm_pose0` (N, 7), `obj_pose0` (N, 7), `settled_height` (N,), plus
    /// `status`, `status_reason`, `steps`. `plans` / `lengths` may be omitted and are ignored. The worlds
    /// after warm-up are cached: a `rollout` of the same episodes continues from them (bitwise identical).
    #[pyo3(signature = (batch, num_threads = None))]
    fn observe<'py>(
        &self,
        py: Python<'py>,
        batch: &Bound<'py, PyDict>,
        num_threads: Option<usize>,
    ) -> PyResult<Bound<'py, PyDict>> {
        let episodes = read_batch(batch, false)?;
        let results = py.detach(|| guard("observe", || self.read().observe(&episodes, num_threads)))?;
        let n = results.len();
        let d = PyDict::new(py);
        d.set_item(
            "palm_pose0",
            array(py, &[n, 7], flat(results.iter().map(|r| r.palm_pose0)))?,
        )?;
        d.set_item(
            "obj_pose0",
            array(py, &[n, 7], flat(results.iter().map(|r| r.obj_pose0)))?,
        )?;
        d.set_item(
            "settled_height",
            array(py, &[n], results.iter().map(|r| r.settled_pos[2]).collect())?,
        )?;
        status_arrays(py, &d, &results)?;
        Ok(d)
    }

    /// Rolls out the batch (docs/architecture.md "rollout result keys"). `record`: (N,) bool, episodes whose
    /// per-control-step trace is returned; `early_stop`: stop once the outcome is decided; `num_threads`:
    /// rayon threads (None = all cores; results do not depend on it).
    #[pyo3(signature = (batch, record = None, early_stop = false, num_threads = None))]
    fn rollout<'py>(
        &self,
        py: Python<'py>,
        batch: &Bound<'py, PyDict>,
        record: Option<&Bound<'py, PyAny>>,
        early_stop: bool,
        num_threads: Option<usize>,
    ) -> PyResult<Bound<'py, PyDict>> {
        let episodes = read_batch(batch, true)?;
        let n = episodes.len();
        let record = match record {
            None => Vec::new(),
            Some(r) if r.is_none() => Vec::new(),
            Some(r) => {
                let r = read_bool("record", r)?;
                if r.shape != [n] {
                    return Err(arg(
                        "record",
                        format!("expected (N,) with N = {n}, got {}", tuple(&r.shape)),
                    ));
                }
                r.data
            }
        };
        let options = RolloutOptions {
            record,
            early_stop,
            num_threads,
        };
        let results = py.detach(|| guard("rollout", || self.read().rollout(&episodes, &options)))?;

        let d = PyDict::new(py);
        d.set_item("success", array(py, &[n], results.iter().map(|r| r.success).collect())?)?;
        d.set_item("held", array(py, &[n], results.iter().map(|r| r.held).collect())?)?;
        d.set_item(
            "success_step",
            array(py, &[n], results.iter().map(|r| r.success_step).collect())?,
        )?;
        d.set_item(
            "max_lift",
            array(py, &[n], results.iter().map(|r| r.max_lift).collect())?,
        )?;
        d.set_item(
            "final_lift",
            array(py, &[n], results.iter().map(|r| r.final_lift).collect())?,
        )?;
        d.set_item(
            "settled_pos",
            array(py, &[n, 3], flat(results.iter().map(|r| r.settled_pos)))?,
        )?;
        d.set_item(
            "final_obj_pos",
            array(py, &[n, 3], flat(results.iter().map(|r| r.final_obj_pos)))?,
        )?;
        d.set_item(
            "final_obj_quat",
            array(py, &[n, 4], flat(results.iter().map(|r| r.final_obj_quat)))?,
        )?;
        d.set_item(
            "palm_pose0",
            array(py, &[n, 7], flat(results.iter().map(|r| r.palm_pose0)))?,
        )?;
        d.set_item(
            "obj_pose0",
            array(py, &[n, 7], flat(results.iter().map(|r| r.obj_pose0)))?,
        )?;
        status_arrays(py, &d, &results)?;
        if !options.record.is_empty() {
            let t = rollout::stack_traces(&results);
            let r = t.index.len();
            d.set_item(
                "trace_index",
                array(py, &[r], t.index.iter().map(|&i| i as i64).collect())?,
            )?;
            d.set_item("trace_palm_pose", array(py, &[r, t.steps, 7], t.palm_pose)?)?;
            d.set_item("trace_obj_pose", array(py, &[r, t.steps, 7], t.obj_pose)?)?;
            d.set_item("trace_joint_pos", array(py, &[r, t.steps, 17], t.joint_pos)?)?;
            d.set_item("trace_contact", array(py, &[r, t.steps, 2], t.contact)?)?;
        }
        debug_assert!(
            results
                .iter()
                .all(|r| r.status == Status::Ok || !r.status_reason.is_empty())
        );
        Ok(d)
    }
}

/// Every field of TaskConfig with its default, for `profile` ("physical" or "challenge").
#[pyfunction]
#[pyo3(signature = (profile = "physical"))]
fn default_task_config<'py>(py: Python<'py>, profile: &str) -> PyResult<Bound<'py, PyAny>> {
    let profile: Profile = serde_json::from_value(serde_json::Value::String(profile.to_string()))
        .map_err(|e| arg("profile", e.to_string()))?;
    py.import("json")?
        .call_method1("loads", (TaskConfig::for_profile(profile).to_json(),))
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    // The task's sizes, named once (warp_core::hand): every Python tool reads them from here.
    m.add("NUM_COMMANDS", NUM_COMMANDS)?;
    m.add("NUM_WRIST_COMMANDS", NUM_WRIST_COMMANDS)?;
    m.add("NUM_JOINTS", NUM_JOINTS)?;
    m.add("PROFILES", Profile::ALL.map(Profile::name).to_vec())?;
    m.add_class::<PyEngine>()?;
    m.add_function(wrap_pyfunction!(default_task_config, m)?)?;
    Ok(())
}
