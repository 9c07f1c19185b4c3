//! Bindings of the pure-math kernels (`warp_core::{euler, demo, warp, plan}`): Euler conversions, the
//! warped plan of one action and the padded batch of N plans.
//!
//! Each function only converts: it accepts any array-like of any float dtype (GraspM3 is float32; NumPy
//! casts it to float64), checks shapes, copies into Rust buffers, releases the GIL around the core call
//! and maps `warp_core::Error` to `ValueError`. Errors name the Python argument.

use numpy::ndarray::{ArrayD, IxDyn};
use numpy::{AllowTypeChange, IntoPyArray, PyArray1, PyArrayDyn, PyArrayLikeDyn};
use pyo3::prelude::*;

use warp_core::Error;
use warp_core::demo::{COMMAND_DIM, Command, Demo};
use warp_core::{euler, plan};

use crate::errors::{guard, to_py};

/// Any array-like, cast to float64 by NumPy.
type ArrayIn<'py> = PyArrayLikeDyn<'py, f64, AllowTypeChange>;

/// An input array copied out of NumPy (C order), with its shape.
struct Input {
    shape: Vec<usize>,
    data: Vec<f64>,
}

impl Input {
    /// Copies `a`, checking that its trailing dimensions are `trailing`, that it has exactly `ndim`
    /// dimensions when given, and that every value is finite.
    fn read(name: &str, a: &ArrayIn<'_>, trailing: &[usize], ndim: Option<usize>) -> PyResult<Input> {
        let view = a.as_array();
        let shape = view.shape().to_vec();
        let bad_shape = match ndim {
            Some(n) => shape.len() != n,
            None => shape.len() < trailing.len(),
        } || !shape.ends_with(trailing);
        if bad_shape {
            return Err(arg(
                name,
                format!("expected shape {}, got {}", pattern(trailing, ndim), tuple(&shape)),
            ));
        }
        let data: Vec<f64> = match view.as_slice() {
            Some(s) => s.to_vec(),
            None => view.iter().copied().collect(),
        };
        if let Some(i) = data.iter().position(|v| !v.is_finite()) {
            return Err(arg(
                name,
                format!("element {} is {} (must be finite)", tuple(&unravel(i, &shape)), data[i]),
            ));
        }
        Ok(Input { shape, data })
    }

    /// The leading (batch) dimensions, before the `trailing` ones.
    fn batch_shape(&self, trailing: usize) -> &[usize] {
        &self.shape[..self.shape.len() - trailing]
    }

    fn rows<const N: usize>(&self) -> Vec<[f64; N]> {
        self.data
            .chunks_exact(N)
            .map(|c| c.try_into().expect("chunks of N"))
            .collect()
    }
}

fn arg(name: &str, msg: impl Into<String>) -> PyErr {
    to_py(Error::arg(name, msg))
}

/// `(…, 3, 3)` or `(T, 12)` style description of an expected shape.
fn pattern(trailing: &[usize], ndim: Option<usize>) -> String {
    let mut dims: Vec<String> = Vec::new();
    match ndim {
        Some(n) => dims.extend((0..n - trailing.len()).map(|i| ["N", "M", "K"][i.min(2)].to_string())),
        None => dims.push("...".into()),
    }
    dims.extend(trailing.iter().map(usize::to_string));
    if dims.len() == 1 {
        format!("({},)", dims[0])
    } else {
        format!("({})", dims.join(", "))
    }
}

fn tuple(dims: &[usize]) -> String {
    match dims.len() {
        1 => format!("({},)", dims[0]),
        _ => format!("({})", dims.iter().map(usize::to_string).collect::<Vec<_>>().join(", ")),
    }
}

fn unravel(mut flat: usize, shape: &[usize]) -> Vec<usize> {
    let mut idx = vec![0; shape.len()];
    for (k, &d) in shape.iter().enumerate().rev() {
        idx[k] = flat % d;
        flat /= d;
    }
    idx
}

fn output<'py>(py: Python<'py>, shape: Vec<usize>, data: Vec<f64>) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
    let a = ArrayD::from_shape_vec(IxDyn(&shape), data).map_err(|e| to_py(Error::arg("output", e.to_string())))?;
    Ok(a.into_pyarray(py))
}

fn with_trailing(batch: &[usize], trailing: &[usize]) -> Vec<usize> {
    batch.iter().chain(trailing).copied().collect()
}

/// R = Rx(a)·Ry(b)·Rz(c) for intrinsic-XYZ angles `[..., 3]` (scipy `from_euler('XYZ')`) → `[..., 3, 3]`.
#[pyfunction]
fn euler_xyz_to_matrix<'py>(py: Python<'py>, angles: ArrayIn<'py>) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
    let a = Input::read("angles", &angles, &[3], None)?;
    let rows = a.rows::<3>();
    let data = py.detach(|| {
        rows.iter()
            .flat_map(|&e| {
                let m = euler::euler_xyz_to_matrix(e);
                (0..3).flat_map(move |i| (0..3).map(move |j| m[(i, j)]))
            })
            .collect::<Vec<f64>>()
    });
    output(py, with_trailing(a.batch_shape(1), &[3, 3]), data)
}

/// Intrinsic-XYZ angles `[..., 3]` of rotation matrices `[..., 3, 3]`: roll and yaw in (−π, π], pitch in
/// [−π/2, π/2] (scipy's `as_euler('XYZ')` range); at gimbal lock yaw = 0 like scipy. Each matrix must be
/// orthonormal with det +1 to 1e-6.
#[pyfunction]
#[allow(non_snake_case)]
fn matrix_to_euler_xyz<'py>(py: Python<'py>, R: ArrayIn<'py>) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
    let r = Input::read("R", &R, &[3, 3], None)?;
    let batch = r.batch_shape(2).to_vec();
    let mats: Vec<_> = r.rows::<9>().into_iter().map(euler::matrix_from_rows).collect();
    let data = py.detach(|| {
        guard("matrix_to_euler_xyz", || {
            let mut out = Vec::with_capacity(mats.len() * 3);
            for (i, m) in mats.iter().enumerate() {
                euler::check_rotation_matrix("R", m)
                    .map_err(|e| Error::arg("R", format!("matrix {}: {}", tuple(&unravel(i, &batch)), message(e))))?;
                out.extend(euler::matrix_to_euler_xyz(m));
            }
            Ok(out)
        })
    })?;
    output(py, with_trailing(&batch, &[3]), data)
}

/// The message of an argument error without its name (the caller re-names it with an index).
fn message(e: Error) -> String {
    match e {
        Error::InvalidArgument { msg, .. } => msg,
        other => other.to_string(),
    }
}

/// Of the Euler triples equivalent to `angles[..., 3]`, the one nearest `previous[..., 3]` (same shape):
/// Euclidean distance over 2π shifts and the (a+π, π−b, c+π) family; at gimbal lock the roll/yaw split
/// nearest `previous`.
#[pyfunction]
fn nearest_euler_xyz<'py>(
    py: Python<'py>,
    angles: ArrayIn<'py>,
    previous: ArrayIn<'py>,
) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
    let a = Input::read("angles", &angles, &[3], None)?;
    let p = Input::read("previous", &previous, &[3], None)?;
    if p.shape != a.shape {
        return Err(arg(
            "previous",
            format!("shape {} differs from angles' {}", tuple(&p.shape), tuple(&a.shape)),
        ));
    }
    let (ra, rp) = (a.rows::<3>(), p.rows::<3>());
    let data = py.detach(|| {
        ra.iter()
            .zip(&rp)
            .flat_map(|(&e, &q)| euler::nearest_equivalent_euler_xyz(e, q))
            .collect::<Vec<f64>>()
    });
    output(py, a.shape.clone(), data)
}

/// Unit quaternions `[..., 4]` (**xyzw**, w ≥ 0) of intrinsic-XYZ angles `[..., 3]`.
#[pyfunction]
fn euler_xyz_to_quat<'py>(py: Python<'py>, angles: ArrayIn<'py>) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
    let a = Input::read("angles", &angles, &[3], None)?;
    let rows = a.rows::<3>();
    let data = py.detach(|| {
        rows.iter()
            .flat_map(|&e| euler::quat_to_xyzw(&euler::euler_xyz_to_quat(e)))
            .collect::<Vec<f64>>()
    });
    output(py, with_trailing(a.batch_shape(1), &[4]), data)
}

/// Intrinsic-XYZ angles `[..., 3]` of quaternions `[..., 4]` (**xyzw**; normalised first, as scipy does).
#[pyfunction]
fn quat_to_euler_xyz<'py>(py: Python<'py>, quat: ArrayIn<'py>) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
    let q = Input::read("quat", &quat, &[4], None)?;
    let batch = q.batch_shape(1).to_vec();
    let rows = q.rows::<4>();
    let data = py.detach(|| {
        guard("quat_to_euler_xyz", || {
            let mut out = Vec::with_capacity(rows.len() * 3);
            for (i, &xyzw) in rows.iter().enumerate() {
                let unit = euler::quat_from_xyzw("quat", xyzw).map_err(|e| {
                    Error::arg(
                        "quat",
                        format!("quaternion {}: {}", tuple(&unravel(i, &batch)), message(e)),
                    )
                })?;
                out.extend(euler::quat_to_euler_xyz(&unit));
            }
            Ok(out)
        })
    })?;
    output(py, with_trailing(&batch, &[3]), data)
}

/// The demo arguments shared by `warp_plan` and `warp_plans`, checked and built into a [`Demo`].
fn demo_from(
    demo_actions: &ArrayIn<'_>,
    demo_object_pos: &ArrayIn<'_>,
    lift_onset: i64,
    wrist_offset: &ArrayIn<'_>,
) -> PyResult<Demo> {
    let actions = Input::read("demo_actions", demo_actions, &[COMMAND_DIM], Some(2))?;
    let object = Input::read("demo_object_pos", demo_object_pos, &[3], Some(1))?;
    let offset = Input::read("wrist_offset", wrist_offset, &[3], Some(1))?;
    let t = actions.shape[0];
    let lift_onset = usize::try_from(lift_onset).map_err(|_| {
        arg(
            "lift_onset",
            format!("must be in 2..={t} (1-based frame of the demo's {t} actions), got {lift_onset}"),
        )
    })?;
    Demo::new(
        actions.rows::<COMMAND_DIM>(),
        object.rows::<3>()[0].into(),
        lift_onset,
        offset.rows::<3>()[0].into(),
    )
    .map_err(to_py)
}

/// The warped plan `[L, 12]` of one action (reach ‖ track ‖ settle, `method.md` §2–3).
///
/// `demo_actions[T, 12]` are the demo's commanded frames 1..T, `lift_onset` t_ℓ is 1-based (GraspM3: 34),
/// `wrist_offset` is c (GraspM3: (0, 0, 0.6025)), `action[12]` ∈ [−1, 1], `object_pos[3]` the new episode's
/// object position and `reset_command[12]` the hand's reset command (the reach starts from it).
#[pyfunction]
#[allow(clippy::too_many_arguments)]
fn warp_plan<'py>(
    py: Python<'py>,
    demo_actions: ArrayIn<'py>,
    demo_object_pos: ArrayIn<'py>,
    lift_onset: i64,
    wrist_offset: ArrayIn<'py>,
    action: ArrayIn<'py>,
    object_pos: ArrayIn<'py>,
    reset_command: ArrayIn<'py>,
) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
    let demo = demo_from(&demo_actions, &demo_object_pos, lift_onset, &wrist_offset)?;
    let action: Command = read_command("action", &action)?;
    let object_pos = Input::read("object_pos", &object_pos, &[3], Some(1))?;
    let reset: Command = read_command("reset_command", &reset_command)?;
    let object_pos = object_pos.rows::<3>()[0];
    let frames = py.detach(|| guard("warp_plan", || plan::plan(&demo, &action, object_pos.into(), &reset)))?;
    let len = frames.len();
    output(py, vec![len, COMMAND_DIM], frames.into_iter().flatten().collect())
}

/// Reads a finite 1-D array of 12 (range checks are the core's).
fn read_command(name: &str, a: &ArrayIn<'_>) -> PyResult<Command> {
    let c = Input::read(name, a, &[COMMAND_DIM], Some(1))?;
    Ok(c.rows::<COMMAND_DIM>()[0])
}

/// The warped plans of N actions, padded: `(plans[N, L_max, 12] float64, lengths[N] int64)`; padding rows
/// repeat each plan's last frame. Equal, bit for bit, to N `warp_plan` calls. `actions[N, 12]`,
/// `object_pos[N, 3]`, `reset_command[N, 12]`; `num_threads` = None uses all cores. The GIL is released
/// while planning.
#[pyfunction]
#[pyo3(signature = (demo_actions, demo_object_pos, lift_onset, wrist_offset, actions, object_pos, reset_command, num_threads = None))]
#[allow(clippy::too_many_arguments, clippy::type_complexity)]
fn warp_plans<'py>(
    py: Python<'py>,
    demo_actions: ArrayIn<'py>,
    demo_object_pos: ArrayIn<'py>,
    lift_onset: i64,
    wrist_offset: ArrayIn<'py>,
    actions: ArrayIn<'py>,
    object_pos: ArrayIn<'py>,
    reset_command: ArrayIn<'py>,
    num_threads: Option<i64>,
) -> PyResult<(Bound<'py, PyArrayDyn<f64>>, Bound<'py, PyArray1<i64>>)> {
    let demo = demo_from(&demo_actions, &demo_object_pos, lift_onset, &wrist_offset)?;
    let actions = Input::read("actions", &actions, &[COMMAND_DIM], Some(2))?;
    let object_pos = Input::read("object_pos", &object_pos, &[3], Some(2))?;
    let reset = Input::read("reset_command", &reset_command, &[COMMAND_DIM], Some(2))?;
    let n = actions.shape[0];
    for (name, rows) in [("object_pos", object_pos.shape[0]), ("reset_command", reset.shape[0])] {
        if rows != n {
            return Err(arg(name, format!("has {rows} rows but actions has {n}")));
        }
    }
    let num_threads = num_threads
        .map(|k| {
            usize::try_from(k).map_err(|_| {
                arg(
                    "num_threads",
                    format!("must be at least 1 (or None for all cores), got {k}"),
                )
            })
        })
        .transpose()?;
    let (actions, object_pos, reset) = (
        actions.rows::<COMMAND_DIM>(),
        object_pos.rows::<3>(),
        reset.rows::<COMMAND_DIM>(),
    );
    let batch = py.detach(|| {
        guard("warp_plans", || {
            plan::plans(&demo, &actions, &object_pos, &reset, num_threads)
        })
    })?;
    let lengths: Vec<i64> = batch.lengths.iter().map(|&l| l as i64).collect();
    let plans = output(py, vec![n, batch.max_len, COMMAND_DIM], batch.plans)?;
    Ok((plans, lengths.into_pyarray(py)))
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(euler_xyz_to_matrix, m)?)?;
    m.add_function(wrap_pyfunction!(matrix_to_euler_xyz, m)?)?;
    m.add_function(wrap_pyfunction!(nearest_euler_xyz, m)?)?;
    m.add_function(wrap_pyfunction!(euler_xyz_to_quat, m)?)?;
    m.add_function(wrap_pyfunction!(quat_to_euler_xyz, m)?)?;
    m.add_function(wrap_pyfunction!(warp_plan, m)?)?;
    m.add_function(wrap_pyfunction!(warp_plans, m)?)?;
    Ok(())
}
