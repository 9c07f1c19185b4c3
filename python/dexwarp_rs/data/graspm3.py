"""GraspM3 files: trajectories (validated), meshdata (CoACD pieces and the merged surface), the Isaac replay
labels and success traces, and the challenge's canonicalisation of trajectories.

File formats are described in ``../shared/data/README.md`` and ``task-spec.md`` §5, §7. Every loader checks
what it reads and raises ``ValueError`` (bad content) or ``OSError`` (missing / unreadable file) with a message
that names the file and the field, so a broken download is diagnosed in one line.

Rotations use the project convention (docs/architecture.md): intrinsic XYZ Euler, R = Rx(roll)·Ry(pitch)·Rz(yaw).
"""

from __future__ import annotations

import json
import math
import os
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from .. import _native
from ..core.engine import COMMAND_DIM

# --- constants of the data (task-spec §7.1) -------------------------------------------------------------------
GRASPM3_FRAMES = 70  # T: frames per trajectory (frame 0 = reset pose, frames 1..69 replayed), task-spec §7.1
EULER_COLUMNS = slice(3, 6)  # roll, pitch, yaw columns of a 12-D command
REQUIRED_TRAJECTORY_KEYS = ("grasp_seqs", "obj_rotmat", "obj_scale")
# obj_rotmat is stored as float32; its measured orthonormality error is 0, so 1e-4 only absorbs float32 noise.
ROTATION_TOLERANCE = 1e-4
# The challenge's labels mark a ">π jump between consecutive frames" (isaac_replay_labels.json header).
EULER_JUMP_THRESHOLD = math.pi
REPLAY_LABEL_VALUES = ("success", "failure", "unknown")

PathLike = str | os.PathLike[str]


# --- Euler angles (intrinsic XYZ) -------------------------------------------------------------------------------
# R = Rx(a)·Ry(b)·Rz(c) for angles (..., 3) → (..., 3, 3): the Rust kernel (crates/warp-core/src/euler.rs).
euler_xyz_to_matrix = _native.euler_xyz_to_matrix


def matrix_to_euler_xyz(rotation: np.ndarray) -> np.ndarray:
    """The principal intrinsic-XYZ triple of rotations (..., 3, 3): pitch in [−π/2, π/2], roll and yaw in
    [−π, π]. Same formulas as pytorch3d's ``matrix_to_euler_angles(R, "XYZ")``, which the challenge uses when it
    re-wraps canonicalised trajectories (task-spec §6)."""
    rotation = np.asarray(rotation, dtype=np.float64)
    pitch = np.arcsin(np.clip(rotation[..., 0, 2], -1.0, 1.0))
    roll = np.arctan2(-rotation[..., 1, 2], rotation[..., 2, 2])
    yaw = np.arctan2(-rotation[..., 0, 1], rotation[..., 0, 0])
    return np.stack([roll, pitch, yaw], axis=-1)


def continuous_euler_xyz(angles: np.ndarray) -> np.ndarray:
    """Make Euler sequences (B, T, 3) continuous in time without changing the rotations.

    Frame 0 is kept; every later frame takes, of all triples describing its rotation — 2π shifts of each angle
    and the second family (a + π, π − b, c + π) — the one nearest to the previous frame's (the kernel
    ``nearest_euler_xyz``). This does what ``np.unwrap`` does for 2π wraps and also undoes the family switch that
    the principal form makes when a trajectory's pitch crosses ±π/2, which ``np.unwrap`` cannot (method.md §2)."""
    angles = np.asarray(angles, dtype=np.float64)
    if angles.ndim != 3 or angles.shape[-1] != 3:
        raise ValueError(f"angles: expected shape (B, T, 3), got {angles.shape}")
    out = angles.copy()
    for t in range(1, angles.shape[1]):
        out[:, t] = _native.nearest_euler_xyz(angles[:, t], out[:, t - 1])
    return out


def rotation_z(angle: np.ndarray | float) -> np.ndarray:
    """Rz(angle) for angles (...,) → (..., 3, 3)."""
    angle = np.asarray(angle, dtype=np.float64)
    c, s = np.cos(angle), np.sin(angle)
    out = np.zeros(angle.shape + (3, 3))
    out[..., 0, 0] = c
    out[..., 0, 1] = -s
    out[..., 1, 0] = s
    out[..., 1, 1] = c
    out[..., 2, 2] = 1.0
    return out


# --- trajectories ----------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Trajectories:
    """One GraspM3 trajectory file: B trajectories of one object (task-spec §7.1), as float64.

    ``grasp_seqs`` (B, 70, 12): absolute 12-D commands per control step (frame 0 = reset pose);
    ``obj_rotmat`` (B, 3, 3): object rotation in the trajectory frame; ``obj_scale`` (B,): uniform scale of the
    normalised mesh; ``object``: the object code; ``path``: the file read."""

    object: str
    grasp_seqs: np.ndarray
    obj_rotmat: np.ndarray
    obj_scale: np.ndarray
    path: Path | None = None

    def __len__(self) -> int:
        return int(self.grasp_seqs.shape[0])

    def canonicalised(self, rewrap: bool = True) -> Trajectories:
        """These trajectories as the challenge replays them (see ``canonicalise``)."""
        seqs, rot = canonicalise(self.grasp_seqs, self.obj_rotmat, rewrap=rewrap)
        return Trajectories(self.object, seqs, rot, self.obj_scale.copy(), self.path)


def load_trajectories(path: PathLike) -> Trajectories:
    """Load and validate ``trajectories/<object>.npy`` (a pickled dict, task-spec §7.1).

    Checks: the dict has ``grasp_seqs`` (B, 70, 12), ``obj_rotmat`` (B, 3, 3) orthonormal with det +1,
    ``obj_scale`` (B,) > 0, all finite; ``obj_code_idx`` (when present) is B copies of one code. The object code
    is that code, else the file name. The file is unpickled, so only load files you trust."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: trajectory file does not exist")
    try:
        raw = np.load(path, allow_pickle=True)
    except Exception as exc:  # truncated / not npy / bad pickle: numpy raises many types
        raise ValueError(f"{path}: not a readable .npy trajectory file ({type(exc).__name__}: {exc})") from exc
    if isinstance(raw, np.ndarray) and raw.dtype == object and raw.shape == ():
        raw = raw.item()
    if not isinstance(raw, dict):
        raise ValueError(f"{path}: expected a pickled dict of arrays, got {type(raw).__name__}")
    for key in REQUIRED_TRAJECTORY_KEYS:
        if key not in raw:
            raise ValueError(f"{path}: missing key {key!r} (has {sorted(map(str, raw))})")

    seqs = _float_array(raw["grasp_seqs"], path, "grasp_seqs")
    if seqs.ndim != 3 or seqs.shape[1:] != (GRASPM3_FRAMES, COMMAND_DIM) or seqs.shape[0] == 0:
        raise ValueError(
            f"{path}: 'grasp_seqs' must have shape (B >= 1, {GRASPM3_FRAMES}, {COMMAND_DIM}), got {seqs.shape}"
        )
    count = seqs.shape[0]
    rot = _float_array(raw["obj_rotmat"], path, "obj_rotmat")
    if rot.shape != (count, 3, 3):
        raise ValueError(f"{path}: 'obj_rotmat' must have shape ({count}, 3, 3), got {rot.shape}")
    _check_rotations(rot, f"{path}: 'obj_rotmat'")
    scale = _float_array(raw["obj_scale"], path, "obj_scale")
    if scale.shape != (count,):
        raise ValueError(f"{path}: 'obj_scale' must have shape ({count},), got {scale.shape}")
    bad = np.flatnonzero(scale <= 0)
    if bad.size:
        raise ValueError(f"{path}: 'obj_scale' must be > 0 (row {bad[0]} is {scale[bad[0]]})")

    code = path.stem
    if "obj_code_idx" in raw:
        codes = [str(c) for c in np.asarray(raw["obj_code_idx"], dtype=object).reshape(-1)]
        if len(codes) != count:
            raise ValueError(f"{path}: 'obj_code_idx' has {len(codes)} entries for {count} trajectories")
        if len(set(codes)) != 1:
            raise ValueError(f"{path}: 'obj_code_idx' names several objects {sorted(set(codes))}")
        code = codes[0]
    return Trajectories(code, seqs, rot, scale, path)


def list_objects(trajectories_dir: PathLike) -> list[str]:
    """Object codes with a trajectory file (``<code>.npy``) in ``trajectories_dir``, sorted."""
    folder = Path(trajectories_dir)
    if not folder.is_dir():
        raise FileNotFoundError(f"{folder}: trajectories folder does not exist")
    return sorted(p.stem for p in folder.glob("*.npy") if p.is_file())


def _float_array(value: Any, path: Path, key: str) -> np.ndarray:
    try:
        arr = np.array(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{path}: {key!r} is not a numeric array ({exc})") from exc
    if not np.all(np.isfinite(arr)):
        where = np.argwhere(~np.isfinite(arr))[0]
        raise ValueError(f"{path}: {key!r} has a non-finite value at index {tuple(int(i) for i in where)}")
    return arr


def _check_rotations(rot: np.ndarray, what: str) -> None:
    err = np.abs(np.einsum("...ij,...kj->...ik", rot, rot) - np.eye(3)).max(axis=(-1, -2))
    bad = np.flatnonzero(err > ROTATION_TOLERANCE)
    if bad.size:
        raise ValueError(f"{what}: row {bad[0]} is not orthonormal (|R·Rᵀ − I| = {err[bad[0]]:.3g})")
    det = np.linalg.det(rot)
    bad = np.flatnonzero(det < 0)
    if bad.size:
        raise ValueError(f"{what}: row {bad[0]} is a reflection (det = {det[bad[0]]:.3g}), expected det +1")


# --- canonicalisation (task-spec §6, §7.3) ---------------------------------------------------------------------
def canonical_yaw(grasp_seqs: np.ndarray) -> np.ndarray:
    """φ = atan2(x₀, y₀) per trajectory (B,): Rz(φ) takes each frame-0 wrist to x = 0, y = +√(x₀² + y₀²)."""
    seqs = _check_seqs(grasp_seqs)
    return np.arctan2(seqs[:, 0, 0], seqs[:, 0, 1])


def canonicalise(grasp_seqs: np.ndarray, obj_rotmat: np.ndarray, rewrap: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """Trajectories as the challenge's demo filter replays them (task-spec §6 and §7.3).

    1. ``np.unwrap`` of the Euler columns along time (``unwrap_euler_batch_vectorized``);
    2. rotate every trajectory about the world z axis through the object centre (the trajectory frame's
       origin) by φ = atan2(x₀, y₀), so frame 0 sits at x = 0, y > 0: positions p ← Rz(φ)·p, wrist rotations
       R ← Rz(φ)·R, ``obj_rotmat`` ← Rz(φ)·obj_rotmat; the fingers are unchanged;
    3. ``rewrap=True`` (the challenge): angles back to the principal intrinsic-XYZ triple (roll, yaw in
       [−π, π], pitch in [−π/2, π/2]). This creates the 2π jumps of task-spec §11.7.
       ``rewrap=False``: the same rotations made continuous in time (``continuous_euler_xyz``).

    A trajectory whose frame-0 wrist is at x = y = 0 keeps φ = 0. Returns new float64 arrays
    (grasp_seqs (B, T, 12), obj_rotmat (B, 3, 3))."""
    seqs = _check_seqs(grasp_seqs).copy()
    rot = np.array(obj_rotmat, dtype=np.float64)
    if rot.shape != (seqs.shape[0], 3, 3):
        raise ValueError(f"obj_rotmat: expected shape ({seqs.shape[0]}, 3, 3), got {rot.shape}")
    euler = np.unwrap(seqs[..., EULER_COLUMNS], axis=1)
    phi = canonical_yaw(seqs)
    rz = rotation_z(phi)
    seqs[..., 0:3] = np.einsum("bij,btj->bti", rz, seqs[..., 0:3])
    wrist = np.einsum("bij,btjk->btik", rz, euler_xyz_to_matrix(euler))
    angles = matrix_to_euler_xyz(wrist)
    if not rewrap:
        angles = continuous_euler_xyz(angles)
    seqs[..., EULER_COLUMNS] = angles
    return seqs, rz @ rot


def euler_jumps(grasp_seqs: np.ndarray, threshold: float = EULER_JUMP_THRESHOLD) -> np.ndarray:
    """(B, 3) bool: whether each trajectory's roll / pitch / yaw target changes by more than ``threshold``
    between two consecutive frames: a change of the angle representation, not of the rotation, when it comes
    from re-wrapping (task-spec §11.7)."""
    seqs = _check_seqs(grasp_seqs)
    delta = np.abs(np.diff(seqs[..., EULER_COLUMNS], axis=1))
    return np.any(delta > threshold, axis=1)


def count_euler_jumps(grasp_seqs: np.ndarray, threshold: float = EULER_JUMP_THRESHOLD) -> int:
    """Number of trajectories with at least one Euler jump (``euler_jumps``). On the challenge's canonicalised
    replays it is 197 of 2329 (8.5%, task-spec §11.7)."""
    return int(np.count_nonzero(euler_jumps(grasp_seqs, threshold).any(axis=1)))


def _check_seqs(grasp_seqs: np.ndarray) -> np.ndarray:
    seqs = np.asarray(grasp_seqs, dtype=np.float64)
    if seqs.ndim != 3 or seqs.shape[-1] != COMMAND_DIM or seqs.shape[1] < 1:
        raise ValueError(f"grasp_seqs: expected shape (B, T, {COMMAND_DIM}), got {seqs.shape}")
    if not np.all(np.isfinite(seqs)):
        raise ValueError("grasp_seqs: contains non-finite values")
    return seqs


# --- meshes ----------------------------------------------------------------------------------------------------
class SurfaceLike(Protocol):
    @property
    def vertices(self) -> np.ndarray: ...

    @property
    def faces(self) -> np.ndarray: ...


@dataclass(frozen=True)
class Surface:
    """A triangle mesh: vertices (V, 3) float64, faces (F, 3) int64."""

    vertices: np.ndarray
    faces: np.ndarray

    def area(self) -> float:
        return float(_face_areas(self.vertices, self.faces).sum())


@dataclass(frozen=True)
class MeshData:
    """One object's meshdata (normalised mesh frame): the CoACD convex pieces in the order the challenge's
    ``coacd_1.urdf`` lists them (piece 0 is the one that gets the object friction, task-spec §5.2) and the
    merged surface ``decomposed.obj`` (for surface samples and the spawn height, §5.3)."""

    object: str
    pieces: tuple[np.ndarray, ...]
    surface: Surface
    piece_files: tuple[Path, ...] = field(default=())


_PIECE_RE = re.compile(r"coacd_convex_piece_(\d+)\.obj$")


def load_meshdata(meshdata_dir: PathLike, code: str) -> MeshData:
    """Load ``<meshdata_dir>/<code>/coacd/``: pieces ``coacd_convex_piece_*.obj`` and ``decomposed.obj``.

    The piece order is the order of the ``<collision>`` meshes in ``coacd_1.urdf`` when that file exists (it
    is what the challenge loads); otherwise the numeric order of the file names. In the GraspM3 sample both
    orders agree."""
    folder = Path(meshdata_dir) / code / "coacd"
    if not folder.is_dir():
        raise FileNotFoundError(f"{folder}: meshdata folder of object {code!r} does not exist")
    piece_files = _piece_order(folder)
    pieces = []
    for piece_file in piece_files:
        surface = read_obj(piece_file)
        if surface.vertices.shape[0] < 4:
            raise ValueError(f"{piece_file}: a convex piece needs at least 4 vertices, got {surface.vertices.shape[0]}")
        pieces.append(surface.vertices)
    surface = read_obj(folder / "decomposed.obj")
    if surface.faces.shape[0] == 0:
        raise ValueError(f"{folder / 'decomposed.obj'}: surface has no faces")
    return MeshData(code, tuple(pieces), surface, tuple(piece_files))


def _piece_order(folder: Path) -> list[Path]:
    numbered = {}
    for p in folder.iterdir():
        m = _PIECE_RE.search(p.name)
        if m:
            numbered[int(m.group(1))] = p
    if not numbered:
        raise FileNotFoundError(f"{folder}: no coacd_convex_piece_*.obj files")
    urdf = folder / "coacd_1.urdf"
    if not urdf.is_file():
        return [numbered[i] for i in sorted(numbered)]
    text = urdf.read_text()
    names = re.findall(r"<collision>.*?<mesh\s+filename=\"([^\"]+)\"", text, flags=re.S)
    if not names:
        raise ValueError(f"{urdf}: no <collision> meshes")
    order = []
    for name in names:
        p = folder / name
        if not p.is_file():
            raise FileNotFoundError(f"{urdf}: collision mesh {name!r} does not exist")
        order.append(p)
    missing = sorted(set(numbered.values()) - set(order))
    if missing:
        raise ValueError(f"{urdf}: does not list piece files {[m.name for m in missing]}")
    return order


def read_obj(path: PathLike) -> Surface:
    """Vertices and triangles of a Wavefront OBJ file (``v`` and ``f`` lines; polygons are fan-triangulated;
    texture / normal indices and negative indices are handled; other lines are ignored)."""
    path = Path(path)
    try:
        text = path.read_text()
    except UnicodeDecodeError as exc:
        raise ValueError(f"{path}: not a text OBJ file ({exc})") from exc
    vertices: list[list[float]] = []
    faces: list[list[int]] = []
    for lineno, line in enumerate(text.splitlines(), start=1):
        parts = line.split()
        if not parts:
            continue
        try:
            if parts[0] == "v":
                vertices.append([float(x) for x in parts[1:4]])
                if len(vertices[-1]) != 3:
                    raise ValueError("a vertex needs 3 coordinates")
            elif parts[0] == "f":
                idx = []
                for tok in parts[1:]:
                    i = int(tok.split("/")[0])
                    idx.append(i - 1 if i > 0 else len(vertices) + i)
                if len(idx) < 3:
                    raise ValueError("a face needs at least 3 vertices")
                faces.extend([idx[0], idx[k], idx[k + 1]] for k in range(1, len(idx) - 1))
        except ValueError as exc:
            raise ValueError(f"{path}:{lineno}: malformed {parts[0]!r} line ({exc})") from exc
    if not vertices:
        raise ValueError(f"{path}: no vertices")
    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
    if not np.all(np.isfinite(v)):
        raise ValueError(f"{path}: non-finite vertex coordinates")
    if f.size and (f.min() < 0 or f.max() >= len(v)):
        raise ValueError(f"{path}: face index out of range (file has {len(v)} vertices)")
    return Surface(v, f)


def _face_areas(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    tri = vertices[faces]
    return 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)


def surface_samples(mesh: SurfaceLike, n: int, seed: int | np.random.SeedSequence) -> np.ndarray:
    """``n`` points (n, 3) drawn uniformly by area on a triangle mesh (anything with ``vertices`` and
    ``faces``: ``Surface``, ``trimesh.Trimesh``). Deterministic for a given seed.

    The challenge uses area-uniform random samples for the policy cloud (task-spec §10) and 2048 Poisson-disk
    samples for the spawn height (§5.3); this sampler serves both (the spawn height differs by well under a
    millimetre at the sample's density)."""
    if int(n) != n or n < 1:
        raise ValueError(f"n: expected a positive integer, got {n!r}")
    vertices = np.asarray(mesh.vertices, dtype=np.float64)
    faces = np.asarray(mesh.faces, dtype=np.int64)
    if vertices.ndim != 2 or vertices.shape[1] != 3 or faces.ndim != 2 or faces.shape[1] != 3 or not len(faces):
        raise ValueError(f"mesh: expected vertices (V, 3) and faces (F >= 1, 3), got {vertices.shape}, {faces.shape}")
    areas = _face_areas(vertices, faces)
    total = areas.sum()
    if not np.isfinite(total) or total <= 0:
        raise ValueError("mesh: surface area is zero or not finite")
    rng = np.random.default_rng(seed)
    cdf = np.cumsum(areas) / total
    face = np.minimum(np.searchsorted(cdf, rng.random(int(n)), side="right"), len(faces) - 1)
    u, v = rng.random(int(n)), rng.random(int(n))
    flip = u + v > 1.0
    u[flip], v[flip] = 1.0 - u[flip], 1.0 - v[flip]
    tri = vertices[faces[face]]
    return tri[:, 0] + u[:, None] * (tri[:, 1] - tri[:, 0]) + v[:, None] * (tri[:, 2] - tri[:, 0])


def spawn_min_z(samples: np.ndarray, rotmat: np.ndarray, scale: float | np.ndarray) -> float | np.ndarray:
    """Lowest z of the surface samples mapped as p ↦ (obj_rotmat · p) · obj_scale (task-spec §5.3). The object
    is spawned at (0, 0, 0.6 − min_z + 0.005) and settles with its centre at about −min_z above the table.

    ``rotmat`` (3, 3) with a scalar ``scale`` gives a float; (B, 3, 3) with a scalar or (B,) scale gives (B,)."""
    pts = np.asarray(samples, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] != 3 or not len(pts):
        raise ValueError(f"samples: expected shape (M >= 1, 3), got {pts.shape}")
    rot = np.asarray(rotmat, dtype=np.float64)
    if rot.shape[-2:] != (3, 3) or rot.ndim not in (2, 3):
        raise ValueError(f"rotmat: expected shape (3, 3) or (B, 3, 3), got {rot.shape}")
    s = np.asarray(scale, dtype=np.float64)
    if np.any(~np.isfinite(s)) or np.any(s <= 0):
        raise ValueError(f"scale: must be finite and > 0, got {scale!r}")
    lowest = (pts @ rot[..., 2, :].T).min(axis=0) if rot.ndim == 3 else float((pts @ rot[2]).min())
    if rot.ndim == 2 and s.ndim == 0:
        return float(lowest * s)
    if rot.ndim == 2:
        return lowest * s
    if s.ndim not in (0, 1) or (s.ndim == 1 and s.shape[0] != rot.shape[0]):
        raise ValueError(f"scale: expected a scalar or shape ({rot.shape[0]},), got {s.shape}")
    return lowest * s


# --- Isaac replay labels and success traces ---------------------------------------------------------------------
@dataclass(frozen=True)
class ReplayLabel:
    """Isaac Gym's outcome for one raw trajectory (``isaac_replay_labels.json`` record)."""

    object: str
    traj_index: int
    label: str  # "success" | "failure" | "unknown"
    first_success_frame: int | None
    final_rise_m: float | None
    split: str | None
    replayed: bool | None
    canonical_angle_jump: bool | None


@dataclass(frozen=True)
class ReplayLabels:
    header: dict
    records: tuple[ReplayLabel, ...]
    path: Path | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "_index", {(r.object, r.traj_index): r for r in self.records})

    def get(self, obj: str, traj_index: int) -> ReplayLabel | None:
        return self._index.get((obj, int(traj_index)))  # type: ignore[attr-defined]

    def for_object(self, obj: str) -> list[ReplayLabel]:
        return sorted((r for r in self.records if r.object == obj), key=lambda r: r.traj_index)


def _read_json(path: Path) -> Any:
    if not path.is_file():
        raise FileNotFoundError(f"{path}: file does not exist")
    try:
        return json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise ValueError(f"{path}: not valid JSON ({exc})") from exc


def _field(record: dict, key: str, types: tuple[type, ...], where: str, optional: bool = False) -> Any:
    if key not in record:
        if optional:
            return None
        raise ValueError(f"{where}: missing key {key!r}")
    value = record[key]
    if value is None and optional:
        return None
    # bool is an int subclass: never accept it where a number is meant
    if not isinstance(value, types) or (isinstance(value, bool) and bool not in types):
        raise ValueError(f"{where}.{key}: expected {'/'.join(t.__name__ for t in types)}, got {value!r}")
    return value


def load_labels(path: PathLike) -> ReplayLabels:
    """Load ``isaac_replay_labels.json``: ``{"header": {...}, "records": [{object, traj_index, label, ...}]}``."""
    path = Path(path)
    doc = _read_json(path)
    if not isinstance(doc, dict) or not isinstance(doc.get("records"), list):
        raise ValueError(f"{path}: expected an object with a 'records' list")
    header = doc.get("header", {})
    records = []
    seen = set()
    for i, rec in enumerate(doc["records"]):
        where = f"{path}: records[{i}]"
        if not isinstance(rec, dict):
            raise ValueError(f"{where}: expected an object, got {type(rec).__name__}")
        obj = _field(rec, "object", (str,), where)
        idx = _field(rec, "traj_index", (int,), where)
        label = _field(rec, "label", (str,), where)
        if label not in REPLAY_LABEL_VALUES:
            raise ValueError(f"{where}.label: expected one of {REPLAY_LABEL_VALUES}, got {label!r}")
        if idx < 0:
            raise ValueError(f"{where}.traj_index: must be >= 0, got {idx}")
        if (obj, idx) in seen:
            raise ValueError(f"{where}: duplicate record for ({obj!r}, {idx})")
        seen.add((obj, idx))
        rise = _field(rec, "final_rise_m", (int, float), where, optional=True)
        records.append(
            ReplayLabel(
                object=obj,
                traj_index=idx,
                label=label,
                first_success_frame=_field(rec, "first_success_frame", (int,), where, optional=True),
                final_rise_m=None if rise is None else float(rise),
                split=_field(rec, "split", (str,), where, optional=True),
                replayed=_field(rec, "replayed", (bool,), where, optional=True),
                canonical_angle_jump=_field(rec, "canonical_angle_jump", (bool,), where, optional=True),
            )
        )
    return ReplayLabels(header if isinstance(header, dict) else {}, tuple(records), path)


@dataclass(frozen=True)
class SuccessTrace:
    """Isaac Gym's recorded object height for one successful replay (``isaac_success_traces.json``)."""

    object: str
    traj_index: int
    settled_z: float  # world z of the object origin after the warm-up (table top at 0.6)
    object_z: np.ndarray  # (70,) world z per frame 0..69 (frame 0 = after the warm-up)
    first_success_frame: int
    rise_final_m: float


def load_success_traces(path: PathLike) -> dict[tuple[str, int], SuccessTrace]:
    """Load ``isaac_success_traces.json``: ``{"header": ..., "objects": {code: [{traj_index, settled_z,
    object_z_per_frame (70), first_success_frame, rise_final_m}]}}``, keyed by (object, traj_index)."""
    path = Path(path)
    doc = _read_json(path)
    if not isinstance(doc, dict) or not isinstance(doc.get("objects"), dict):
        raise ValueError(f"{path}: expected an object with an 'objects' mapping")
    traces: dict[tuple[str, int], SuccessTrace] = {}
    for obj, entries in doc["objects"].items():
        if not isinstance(entries, list):
            raise ValueError(f"{path}: objects[{obj!r}]: expected a list")
        for i, rec in enumerate(entries):
            where = f"{path}: objects[{obj!r}][{i}]"
            if not isinstance(rec, dict):
                raise ValueError(f"{where}: expected an object")
            idx = _field(rec, "traj_index", (int,), where)
            heights = _field(rec, "object_z_per_frame", (list,), where)
            try:
                z = np.asarray(heights, dtype=np.float64)
            except (TypeError, ValueError) as exc:
                raise ValueError(f"{where}.object_z_per_frame: not a list of numbers ({exc})") from exc
            if z.shape != (GRASPM3_FRAMES,) or not np.all(np.isfinite(z)):
                raise ValueError(
                    f"{where}.object_z_per_frame: expected {GRASPM3_FRAMES} finite numbers, got shape {z.shape}"
                )
            if (obj, idx) in traces:
                raise ValueError(f"{where}: duplicate trace for ({obj!r}, {idx})")
            traces[(obj, idx)] = SuccessTrace(
                object=obj,
                traj_index=idx,
                settled_z=float(_field(rec, "settled_z", (int, float), where)),
                object_z=z,
                first_success_frame=_field(rec, "first_success_frame", (int,), where),
                rise_final_m=float(_field(rec, "rise_final_m", (int, float), where)),
            )
    return traces
