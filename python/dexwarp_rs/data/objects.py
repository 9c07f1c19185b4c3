"""Object sets: the shapes an engine can simulate, each as convex pieces plus surface samples, both in the
object's normalised mesh frame (multiply by ``obj_scale`` for metres, task-spec §5.1).

Three sources:

* ``from_graspm3``: GraspM3 meshdata folders (``<code>/coacd/``: CoACD pieces and ``decomposed.obj``);
* ``from_mesh_files``: any mesh file trimesh reads (OBJ, STL, PLY, GLB, ...), normalised like GraspM3 and
  convex-decomposed with CoACD; decompositions are cached on disk by content hash;
* ``builtin``: the project's generated shapes in ``assets/objects/`` (see ``dexwarp_rs.data.shapes``).

Normalised frame (as GraspM3's meshdata, task-spec §5.1): the bounding-box centre is at the origin and the
bounding-box diagonal is 2, so a mesh's size in its own units is ``file_scale`` = half its diagonal.
"""

from __future__ import annotations

import hashlib
import importlib.metadata
import json
import os
import warnings
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from .. import _native
from ..core import paths
from . import graspm3

DEFAULT_SAMPLES = 2048  # surface samples per object, as the challenge's point caches (task-spec §5.3, §10)
POLICY_POINTS = 512  # points of the policy's object cloud (method.md §4)
NORMALISED_DIAGONAL = 2.0  # bounding-box diagonal of a normalised mesh (GraspM3 meshdata ≈ 2, task-spec §5.1)

# CoACD settings for user meshes. The threshold is the one GraspM3's decompositions were made with
# (meshdata/*/coacd/decomposed_log.txt: "Terminal Threshold: 0.08"); the piece cap keeps collision cheap
# (GraspM3 has 1–45 pieces, median 6); the seed makes the decomposition repeatable.
COACD_THRESHOLD = 0.08
COACD_MAX_PIECES = 16
COACD_SEED = 0
# The remaining CoACD parameters, pinned at the library's defaults so a cache key fully describes a result.
COACD_FIXED = {
    "preprocess_mode": "auto",
    "preprocess_resolution": 50,
    "resolution": 2000,
    "mcts_nodes": 20,
    "mcts_iterations": 150,
    "mcts_max_depth": 3,
    "pca": False,
    "merge": True,
}
_CACHE_FORMAT = "dexwarp-object-cache-v1"
# The convex pieces of a mesh file must span at least this share of its bounding-box diagonal (prepare_mesh_file).
MIN_PIECE_COVER = 0.5
# Least convex-hull volume of a normalised mesh (diagonal 2): a 10 × 6 cm card 1 mm thick holds 0.03; a flat
# sheet (one triangle, a plane) holds 0 and CoACD would thicken it into a slab that is not the file's object.
MIN_HULL_VOLUME = 1e-4


@dataclass(frozen=True)
class ObjectSet:
    """Registered-object data, one entry per object, in the normalised mesh frame.

    ``names``: object names (unique); ``pieces[i]``: the convex pieces of object i, each (V, 3), in the order
    the challenge would list them (piece 0 is the one that gets the object friction, task-spec §5.2);
    ``surface_points[i]``: (M, 3) area-uniform surface samples; ``source``: where the set came from;
    ``file_scale[i]``: for mesh files, the scale that restores the file's own size (else None)."""

    names: tuple[str, ...]
    pieces: tuple[tuple[np.ndarray, ...], ...]
    surface_points: tuple[np.ndarray, ...]
    source: str
    file_scale: tuple[float | None, ...] | None = None

    def __post_init__(self) -> None:
        names = tuple(str(n) for n in self.names)
        if len(set(names)) != len(names):
            dup = sorted({n for n in names if names.count(n) > 1})
            raise ValueError(f"names: duplicate object names {dup}")
        if len(self.pieces) != len(names) or len(self.surface_points) != len(names):
            raise ValueError(
                f"pieces / surface_points: expected {len(names)} entries each, got "
                f"{len(self.pieces)} / {len(self.surface_points)}"
            )
        pieces = []
        for name, obj_pieces in zip(names, self.pieces):
            if len(obj_pieces) == 0:
                raise ValueError(f"pieces[{name!r}]: an object needs at least one convex piece")
            checked = []
            for k, piece in enumerate(obj_pieces):
                arr = np.asarray(piece, dtype=np.float64)
                if arr.ndim != 2 or arr.shape[1] != 3 or arr.shape[0] < 4 or not np.all(np.isfinite(arr)):
                    raise ValueError(
                        f"pieces[{name!r}][{k}]: expected finite (V >= 4, 3) vertices, got shape {arr.shape}"
                    )
                checked.append(arr)
            pieces.append(tuple(checked))
        samples = []
        for name, pts in zip(names, self.surface_points):
            arr = np.asarray(pts, dtype=np.float64)
            if arr.ndim != 2 or arr.shape[1] != 3 or arr.shape[0] < 1 or not np.all(np.isfinite(arr)):
                raise ValueError(f"surface_points[{name!r}]: expected finite (M >= 1, 3), got shape {arr.shape}")
            samples.append(arr)
        scales = self.file_scale if self.file_scale is not None else (None,) * len(names)
        if len(scales) != len(names):
            raise ValueError(f"file_scale: expected {len(names)} entries, got {len(scales)}")
        object.__setattr__(self, "names", names)
        object.__setattr__(self, "pieces", tuple(pieces))
        object.__setattr__(self, "surface_points", tuple(samples))
        object.__setattr__(self, "file_scale", tuple(scales))

    def __len__(self) -> int:
        return len(self.names)

    def index(self, name: str) -> int:
        try:
            return self.names.index(name)
        except ValueError:
            raise KeyError(f"object {name!r} is not in this set ({self.source})") from None

    @property
    def scales(self) -> tuple[float | None, ...]:
        """``file_scale``, always a tuple once the set is built (None entries: not from a mesh file)."""
        return self.file_scale if self.file_scale is not None else (None,) * len(self.names)

    @staticmethod
    def concat(sets: Sequence[ObjectSet]) -> ObjectSet:
        """The objects of ``sets`` in order, as one set (names must stay unique)."""
        return ObjectSet(
            tuple(n for s in sets for n in s.names),
            tuple(p for s in sets for p in s.pieces),
            tuple(x for s in sets for x in s.surface_points),
            " + ".join(s.source for s in sets),
            tuple(f for s in sets for f in s.scales),
        )

    def subset(self, names: Iterable[str]) -> ObjectSet:
        idx = [self.index(n) for n in names]
        return ObjectSet(
            tuple(self.names[i] for i in idx),
            tuple(self.pieces[i] for i in idx),
            tuple(self.surface_points[i] for i in idx),
            self.source,
            tuple(self.scales[i] for i in idx),
        )

    def point_cloud(self, key: str | int, n: int = POLICY_POINTS, seed: int = 0, scale: float = 1.0) -> np.ndarray:
        """The policy's object cloud for object ``key`` (name or index): see ``point_cloud``."""
        i = self.index(key) if isinstance(key, str) else int(key)
        return point_cloud(self.surface_points[i], n=n, seed=seed, scale=scale)

    def register(self, engine: _native.Engine) -> list[int]:
        """Register every object with an engine (``engine.register_object(name, pieces, surface_points)``, in
        set order); returns the engine's ids."""
        return [
            int(engine.register_object(name, list(pieces), pts))
            for name, pieces, pts in zip(self.names, self.pieces, self.surface_points)
        ]


def point_cloud(samples: np.ndarray, n: int = POLICY_POINTS, seed: int = 0, scale: float = 1.0) -> np.ndarray:
    """A fixed-index subsample of an object-local cloud (method.md §4): the same ``n`` indices, drawn without
    replacement from ``seed``, for every cloud of the same size, so a policy sees corresponding points across
    calls. ``scale`` multiplies the points (pass ``obj_scale`` for metres)."""
    pts = np.asarray(samples, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] != 3:
        raise ValueError(f"samples: expected shape (M, 3), got {pts.shape}")
    if int(n) != n or not 1 <= n <= pts.shape[0]:
        raise ValueError(f"n: expected an integer in [1, {pts.shape[0]}], got {n!r}")
    if not np.isfinite(scale) or scale <= 0:
        raise ValueError(f"scale: must be finite and > 0, got {scale!r}")
    idx = np.random.default_rng(seed).choice(pts.shape[0], int(n), replace=False)
    return pts[idx] * float(scale)


def object_seed(seed: int, name: str) -> int:
    """The sampling seed of one object: depends on the set's seed and the object's name only, so adding or
    removing objects does not change the others' samples."""
    digest = hashlib.sha256(f"{int(seed)}/{name}".encode()).digest()
    return int.from_bytes(digest[:8], "little")


# --- GraspM3-layout folders --------------------------------------------------------------------------------------
def from_graspm3(
    meshdata_dir: str | os.PathLike[str],
    names: Sequence[str] | None = None,
    n_samples: int = DEFAULT_SAMPLES,
    seed: int = 0,
    source: str | None = None,
) -> ObjectSet:
    """Objects from a GraspM3-layout meshdata folder (``<name>/coacd/`` per object; see
    ``graspm3.load_meshdata``). ``names=None`` takes every object folder, sorted. Surface samples are drawn on
    ``decomposed.obj``."""
    folder = Path(meshdata_dir)
    if not folder.is_dir():
        raise FileNotFoundError(f"{folder}: meshdata folder does not exist")
    if names is None:
        names = sorted(p.name for p in folder.iterdir() if (p / "coacd").is_dir())
        if not names:
            raise FileNotFoundError(f"{folder}: no object folders (<name>/coacd/)")
    pieces, samples = [], []
    for name in names:
        mesh = graspm3.load_meshdata(folder, name)
        pieces.append(mesh.pieces)
        samples.append(graspm3.surface_samples(mesh.surface, n_samples, object_seed(seed, name)))
    return ObjectSet(tuple(names), tuple(pieces), tuple(samples), source or f"GraspM3 meshdata ({folder})")


def builtin(names: Sequence[str] | None = None, n_samples: int = DEFAULT_SAMPLES, seed: int = 0) -> ObjectSet:
    """The project's built-in generated shapes, ``assets/objects/meshdata`` (made by ``dexwarp_rs.data.shapes``;
    their reset poses, scales and rotations are in ``assets/objects/episodes``)."""
    folder = paths.assets_dir() / "objects" / "meshdata"
    if not folder.is_dir():
        raise FileNotFoundError(
            f"{folder}: built-in objects are missing; generate them with "
            "`python -m dexwarp_rs.data.shapes --out assets/objects`"
        )
    return from_graspm3(folder, names, n_samples, seed, source=f"built-in shapes ({folder})")


# --- any mesh file ------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class _Prepared:
    pieces: tuple[np.ndarray, ...]
    surface: graspm3.Surface
    file_scale: float


def normalise(vertices: np.ndarray) -> tuple[np.ndarray, float]:
    """Map vertices to the normalised frame (bounding-box centre at the origin, diagonal 2). Returns the
    normalised vertices and ``file_scale`` (normalised × file_scale = original size)."""
    v = np.asarray(vertices, dtype=np.float64)
    lo, hi = v.min(axis=0), v.max(axis=0)
    diagonal = float(np.linalg.norm(hi - lo))
    if not np.isfinite(diagonal) or diagonal <= 0:
        raise ValueError("vertices: the mesh has a degenerate bounding box")
    file_scale = diagonal / NORMALISED_DIAGONAL
    return (v - 0.5 * (lo + hi)) / file_scale, file_scale


def decompose(
    vertices: np.ndarray,
    faces: np.ndarray,
    threshold: float = COACD_THRESHOLD,
    max_pieces: int = COACD_MAX_PIECES,
    seed: int = COACD_SEED,
    fixed: dict[str, Any] | None = None,
) -> tuple[np.ndarray, ...]:
    """Convex decomposition with CoACD; each piece is returned as the vertices of its convex hull, in CoACD's
    output order (GraspM3's pieces are CoACD's order too). ``fixed`` overrides entries of ``COACD_FIXED``."""
    import coacd
    from scipy.spatial import ConvexHull

    if not 0 < threshold <= 1:
        raise ValueError(f"threshold: expected a CoACD concavity threshold in (0, 1], got {threshold!r}")
    if int(max_pieces) != max_pieces or max_pieces < 1:
        raise ValueError(f"max_pieces: expected a positive integer, got {max_pieces!r}")
    coacd.set_log_level("error")
    params = {**COACD_FIXED, **(fixed or {})}
    mesh = coacd.Mesh(np.asarray(vertices, dtype=np.float64), np.asarray(faces, dtype=np.int32))
    parts = coacd.run_coacd(mesh, threshold=float(threshold), max_convex_hull=int(max_pieces), seed=int(seed), **params)
    pieces = []
    for part_vertices, _ in parts:
        pts = np.asarray(part_vertices, dtype=np.float64)
        if pts.shape[0] < 4:
            continue  # a degenerate sliver carries no volume
        try:
            hull = ConvexHull(pts)
        except Exception:  # qhull: flat piece
            continue
        pieces.append(pts[hull.vertices])
    if not pieces:
        raise ValueError("CoACD returned no usable convex piece")
    return tuple(pieces)


def _hull_volume(vertices: np.ndarray) -> float:
    from scipy.spatial import ConvexHull

    try:
        return float(ConvexHull(vertices).volume)
    except Exception:  # qhull: coplanar or too few points
        return 0.0


def _cache_key(file_bytes: bytes, params: dict[str, Any]) -> str:
    versions = {pkg: importlib.metadata.version(pkg) for pkg in ("coacd", "trimesh")}
    h = hashlib.sha256()
    h.update(_CACHE_FORMAT.encode() + b"\0")
    h.update(json.dumps({"params": params, "versions": versions}, sort_keys=True).encode() + b"\0")
    h.update(file_bytes)
    return h.hexdigest()


def _load_cached(path: Path) -> _Prepared | None:
    try:
        with np.load(path, allow_pickle=False) as z:
            sizes = z["piece_sizes"]
            flat = z["piece_vertices"]
            split = np.split(flat, np.cumsum(sizes)[:-1])
            return _Prepared(
                tuple(np.array(p) for p in split),
                graspm3.Surface(np.array(z["surface_vertices"]), np.array(z["surface_faces"])),
                float(z["file_scale"]),
            )
    except Exception as exc:  # corrupt / partial cache entry: recompute it
        warnings.warn(f"{path}: ignoring unreadable cache entry ({exc})", stacklevel=3)
        return None


def _store_cached(path: Path, prepared: _Prepared) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(f".tmp{os.getpid()}.npz")
    np.savez(
        tmp,
        piece_vertices=np.concatenate(prepared.pieces),
        piece_sizes=np.array([len(p) for p in prepared.pieces], dtype=np.int64),
        surface_vertices=prepared.surface.vertices,
        surface_faces=prepared.surface.faces,
        file_scale=np.float64(prepared.file_scale),
    )
    os.replace(tmp, path)  # atomic: a concurrent reader sees the old file or the whole new one


def load_mesh_file(path: str | os.PathLike[str]) -> graspm3.Surface:
    """The triangles of a mesh file (any format trimesh reads; scenes are flattened with their transforms)."""
    import trimesh

    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: mesh file does not exist")
    try:
        mesh = trimesh.load(path, force="mesh")
    except Exception as exc:
        raise ValueError(f"{path}: trimesh could not read it ({type(exc).__name__}: {exc})") from exc
    faces = np.asarray(getattr(mesh, "faces", np.zeros((0, 3))), dtype=np.int64)
    vertices = np.asarray(getattr(mesh, "vertices", np.zeros((0, 3))), dtype=np.float64)
    if faces.ndim != 2 or faces.shape[0] == 0:
        raise ValueError(f"{path}: the file has no triangles")
    if not np.all(np.isfinite(vertices)):
        raise ValueError(f"{path}: non-finite vertex coordinates")
    return graspm3.Surface(vertices, faces)


def prepare_mesh_file(
    path: str | os.PathLike[str],
    cache_dir: str | os.PathLike[str] | None = None,
    threshold: float = COACD_THRESHOLD,
    max_pieces: int = COACD_MAX_PIECES,
    seed: int = COACD_SEED,
) -> tuple[tuple[np.ndarray, ...], graspm3.Surface, float]:
    """Normalise and decompose one mesh file: (pieces, normalised surface, file_scale). The result is cached
    in ``<cache_dir>/objects/<sha256>.npz``, the hash covering the file's bytes, the CoACD parameters and the
    coacd / trimesh versions; a cached result is returned without reading the mesh or running CoACD.

    An open surface (not watertight) is closed by CoACD's manifold pre-pass (``preprocess_mode`` "auto"); a
    file is refused, with a ``ValueError`` naming it, when it cannot be read, has no triangles, encloses no
    volume (flat), or when CoACD fails or its pieces miss much of the mesh (``MIN_PIECE_COVER``)."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: mesh file does not exist")
    params = {"threshold": float(threshold), "max_pieces": int(max_pieces), "seed": int(seed), **COACD_FIXED}
    root = Path(cache_dir) if cache_dir is not None else paths.cache_dir()
    entry = root / "objects" / f"{_cache_key(path.read_bytes(), params)}.npz"
    if entry.is_file():
        cached = _load_cached(entry)
        if cached is not None:
            return cached.pieces, cached.surface, cached.file_scale
    surface = load_mesh_file(path)
    try:
        vertices, file_scale = normalise(surface.vertices)
        volume = _hull_volume(vertices)
        if volume < MIN_HULL_VOLUME:
            raise ValueError(
                f"the mesh encloses no volume (its convex hull holds {volume:.2g} normalised units³): "
                "it is flat or degenerate, and a grasped object must be a solid"
            )
        pieces = decompose(vertices, surface.faces, threshold, max_pieces, seed)
    except ValueError as exc:
        raise ValueError(f"{path}: {exc}") from exc
    except RuntimeError as exc:  # CoACD's own failures on a mesh it cannot take
        raise ValueError(f"{path}: CoACD could not decompose it ({exc})") from exc
    # A surface CoACD cannot close (open, self-intersecting in a way its manifold pass does not repair) gives
    # pieces that miss much of the object: the engine would simulate another shape than the file's.
    covered = np.ptp(np.concatenate(pieces), axis=0)
    extent = np.ptp(vertices, axis=0)
    if np.linalg.norm(covered) < MIN_PIECE_COVER * np.linalg.norm(extent):
        raise ValueError(
            f"{path}: CoACD's convex pieces span only {np.linalg.norm(covered) / np.linalg.norm(extent):.0%} "
            "of the mesh's bounding box; is it a closed (watertight) surface?"
        )
    prepared = _Prepared(pieces, graspm3.Surface(vertices, surface.faces), file_scale)
    _store_cached(entry, prepared)
    return prepared.pieces, prepared.surface, prepared.file_scale


def from_mesh_files(
    mesh_paths: Sequence[str | os.PathLike[str]],
    cache_dir: str | os.PathLike[str] | None = None,
    threshold: float = COACD_THRESHOLD,
    max_pieces: int = COACD_MAX_PIECES,
    n_samples: int = DEFAULT_SAMPLES,
    seed: int = 0,
) -> ObjectSet:
    """Objects from mesh files (named by file stem), normalised like GraspM3 and decomposed with CoACD
    (``threshold`` = concavity threshold, ``max_pieces`` = most convex pieces per object). Decompositions are
    cached (``prepare_mesh_file``; default cache ``paths.cache_dir()``). Surface samples are drawn on the
    normalised input surface."""
    if isinstance(mesh_paths, (str, os.PathLike)):
        raise TypeError("mesh_paths: expected a list of paths, got a single path")
    names, pieces, samples, scales = [], [], [], []
    first: dict[str, Path] = {}
    for p in mesh_paths:
        p = Path(p)
        name = p.stem
        if name in first:
            raise ValueError(f"mesh_paths: {first[name]} and {p} would both be named {name!r}")
        first[name] = p
        obj_pieces, surface, file_scale = prepare_mesh_file(p, cache_dir, threshold, max_pieces)
        try:
            samples.append(graspm3.surface_samples(surface, n_samples, object_seed(seed, name)))
        except ValueError as exc:
            raise ValueError(f"{p}: {exc}") from exc
        names.append(name)
        pieces.append(obj_pieces)
        scales.append(file_scale)
    return ObjectSet(tuple(names), tuple(pieces), tuple(samples), "mesh files", tuple(scales))
