"""dexwarp_rs.data.objects: object sets from GraspM3 meshdata, mesh files (CoACD, cached) and the built-in shapes."""

from __future__ import annotations

import os
import re
from pathlib import Path

import numpy as np
import pytest
import trimesh
from scipy.spatial import ConvexHull

from dexwarp_rs.core import paths
from dexwarp_rs.data import graspm3, objects


def _need(path: Path | None, what: str) -> Path:
    if path is None:
        reason = f"{what} not found (set $DEXWARP_DATA or provide ../shared/data)"
        if os.environ.get("DEXWARP_REQUIRE_DATA") == "1":
            pytest.fail(reason)
        print("SKIP:", reason)
        pytest.skip(reason)
    return path


@pytest.fixture(scope="module")
def meshdata() -> Path:
    return _need(paths.graspm3_dir(), "GraspM3 sample (<data>/graspm3)") / "meshdata"


def l_prism(size: float = 0.1, thick: float = 0.03, depth: float = 0.04) -> trimesh.Trimesh:
    """A watertight, non-convex L-shaped prism (corner at the origin)."""
    poly = np.array([[0, 0], [size, 0], [size, thick], [thick, thick], [thick, size], [0, size]], float)
    n = len(poly)
    v = np.concatenate([np.c_[poly, np.zeros(n)], np.c_[poly, np.full(n, depth)]])
    cap = [(3, (3 + k) % n, (3 + k + 1) % n) for k in range(1, n - 1)]  # fan from the reflex corner
    faces = [(a, c, b) for a, b, c in cap] + [(a + n, b + n, c + n) for a, b, c in cap]
    for i in range(n):
        j = (i + 1) % n
        faces += [(i, j, j + n), (i, j + n, i + n)]
    return trimesh.Trimesh(v, np.array(faces), process=False)


# --- GraspM3 meshdata ----------------------------------------------------------------------------------------
def test_from_graspm3_reads_pieces_and_samples_the_surface(meshdata):
    names = sorted(p.name for p in meshdata.iterdir())[:3]
    objs = objects.from_graspm3(meshdata, names, n_samples=512, seed=3)
    assert objs.names == tuple(names) and len(objs) == 3 and str(meshdata) in objs.source
    for name, pieces, pts in zip(objs.names, objs.pieces, objs.surface_points):
        files = list((meshdata / name / "coacd").glob("coacd_convex_piece_*.obj"))
        assert len(pieces) == len(files)
        surface = graspm3.load_meshdata(meshdata, name).surface
        assert pts.shape == (512, 3)
        lo, hi = surface.vertices.min(axis=0), surface.vertices.max(axis=0)
        assert np.all(pts >= lo - 1e-12) and np.all(pts <= hi + 1e-12)
    # an object's samples do not depend on which other objects are loaded with it
    alone = objects.from_graspm3(meshdata, names[1:2], n_samples=512, seed=3)
    assert np.array_equal(alone.surface_points[0], objs.surface_points[1])
    other_seed = objects.from_graspm3(meshdata, names[1:2], n_samples=512, seed=4)
    assert not np.array_equal(other_seed.surface_points[0], objs.surface_points[1])


def test_from_graspm3_takes_every_object_by_default(meshdata):
    objs = objects.from_graspm3(meshdata, n_samples=16)
    assert list(objs.names) == sorted(p.name for p in meshdata.iterdir() if (p / "coacd").is_dir())
    assert len(objs) == 60


def test_missing_meshdata_is_a_clear_error(tmp_path):
    with pytest.raises(FileNotFoundError, match="meshdata folder does not exist"):
        objects.from_graspm3(tmp_path / "absent")
    with pytest.raises(FileNotFoundError, match=r"no object folders"):
        objects.from_graspm3(tmp_path)


# --- the object set itself -------------------------------------------------------------------------------------
def _tetra(offset: float = 0.0) -> np.ndarray:
    return np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]], float) + offset


def test_object_set_validates_its_entries():
    pts = np.zeros((5, 3))
    objects.ObjectSet(("a",), ((_tetra(),),), (pts,), "test")
    with pytest.raises(ValueError, match="duplicate object names"):
        objects.ObjectSet(("a", "a"), ((_tetra(),), (_tetra(),)), (pts, pts), "test")
    with pytest.raises(ValueError, match=r"pieces\['a'\]\[1\]"):
        objects.ObjectSet(("a",), ((_tetra(), np.zeros((3, 3))),), (pts,), "test")
    with pytest.raises(ValueError, match=r"pieces\['a'\]: an object needs"):
        objects.ObjectSet(("a",), ((),), (pts,), "test")
    with pytest.raises(ValueError, match=r"surface_points\['a'\]"):
        objects.ObjectSet(("a",), ((_tetra(),),), (np.full((5, 3), np.nan),), "test")
    with pytest.raises(ValueError, match="expected 2 entries"):
        objects.ObjectSet(("a", "b"), ((_tetra(),),), (pts,), "test")


def test_subset_index_and_register():
    pts = [np.full((4, 3), float(i)) for i in range(3)]
    objs = objects.ObjectSet(("a", "b", "c"), tuple((_tetra(i),) for i in range(3)), tuple(pts), "test")
    sub = objs.subset(["c", "a"])
    assert sub.names == ("c", "a") and np.array_equal(sub.surface_points[0], pts[2])
    with pytest.raises(KeyError, match="'z'"):
        objs.index("z")

    class RecordingEngine:  # test double: records what an engine would be given
        def __init__(self):
            self.calls = []

        def register_object(self, name, pieces, surface_points):
            self.calls.append((name, pieces, surface_points))
            return 10 + len(self.calls)

    engine = RecordingEngine()
    assert objs.register(engine) == [11, 12, 13]
    assert [c[0] for c in engine.calls] == ["a", "b", "c"]
    assert isinstance(engine.calls[1][1], list) and np.array_equal(engine.calls[1][1][0], _tetra(1))


def test_point_cloud_uses_the_same_indices_for_every_cloud():
    m = 2048
    labelled_a = np.stack([np.arange(m), np.zeros(m), np.zeros(m)], axis=1).astype(float)
    labelled_b = labelled_a * 3.0
    a = objects.point_cloud(labelled_a, 512, seed=5)
    b = objects.point_cloud(labelled_b, 512, seed=5)
    assert a.shape == (512, 3)
    assert np.array_equal(a[:, 0] * 3.0, b[:, 0])  # the same indices
    assert len(np.unique(a[:, 0])) == 512  # without replacement
    assert not np.array_equal(objects.point_cloud(labelled_a, 512, seed=6), a)
    assert np.array_equal(objects.point_cloud(labelled_a, 512, seed=5, scale=0.1), a * 0.1)
    with pytest.raises(ValueError, match="n"):
        objects.point_cloud(labelled_a, m + 1)
    with pytest.raises(ValueError, match="scale"):
        objects.point_cloud(labelled_a, 4, scale=0.0)
    objs = objects.ObjectSet(("x",), ((_tetra(),),), (labelled_a,), "test")
    assert np.array_equal(objs.point_cloud("x", 512, seed=5), a) and np.array_equal(objs.point_cloud(0, 512, 5), a)


# --- mesh files ---------------------------------------------------------------------------------------------
def test_load_mesh_file_reads_common_formats(tmp_path):
    mesh = l_prism()
    for ext in ("obj", "stl", "ply", "glb"):
        path = tmp_path / f"l.{ext}"
        mesh.export(path)
        surface = objects.load_mesh_file(path)
        assert np.allclose(surface.vertices.min(axis=0), [0, 0, 0]) and np.allclose(
            surface.vertices.max(axis=0), [0.1, 0.1, 0.04]
        ), ext
        assert trimesh.Trimesh(surface.vertices, surface.faces).volume == pytest.approx(mesh.volume, rel=1e-6)
    bad = tmp_path / "bad.stl"
    bad.write_bytes(b"solid nothing\nendsolid\n")
    with pytest.raises(ValueError, match=re.escape(str(bad))):
        objects.load_mesh_file(bad)
    with pytest.raises(FileNotFoundError, match="absent.obj"):
        objects.load_mesh_file(tmp_path / "absent.obj")


def test_normalise_centres_the_box_and_sets_the_diagonal():
    v = np.array([[1.0, 2.0, 3.0], [4.0, 6.0, 3.5], [2.0, 3.0, 3.2]])
    out, file_scale = objects.normalise(v)
    lo, hi = out.min(axis=0), out.max(axis=0)
    assert np.allclose(0.5 * (lo + hi), 0.0) and np.linalg.norm(hi - lo) == pytest.approx(2.0)
    assert file_scale == pytest.approx(np.linalg.norm([3.0, 4.0, 0.5]) / 2)
    assert np.allclose(out * file_scale + 0.5 * (v.min(0) + v.max(0)), v)
    with pytest.raises(ValueError, match="degenerate"):
        objects.normalise(np.zeros((4, 3)))


def test_from_mesh_files_decomposes_a_non_convex_mesh(tmp_path):
    path = tmp_path / "ell.stl"
    l_prism().export(path)
    objs = objects.from_mesh_files([path], cache_dir=tmp_path / "cache", n_samples=1000)
    assert objs.names == ("ell",)
    pieces = objs.pieces[0]
    assert len(pieces) >= 2  # an L is not convex
    assert objs.file_scale[0] == pytest.approx(np.linalg.norm([0.1, 0.1, 0.04]) / 2)
    pts = objs.surface_points[0]
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    assert np.linalg.norm(hi - lo) == pytest.approx(2.0, abs=0.05) and np.abs(lo + hi).max() < 0.05
    for piece in pieces:  # every piece is a convex hull, inside the normalised bounding box (CoACD tolerance)
        assert len(ConvexHull(piece).vertices) == len(piece)
        assert np.all(np.abs(piece) <= np.abs(np.c_[lo, hi]).max(axis=1) + 0.05)
    # the pieces cover the L but not the square it is cut from: the missing corner is empty
    corner = (np.array([0.07, 0.07, 0.02]) - np.array([0.05, 0.05, 0.02])) / objs.file_scale[0]
    assert not any(_inside(piece, corner) for piece in pieces)
    arm = (np.array([0.07, 0.015, 0.02]) - np.array([0.05, 0.05, 0.02])) / objs.file_scale[0]
    assert any(_inside(piece, arm) for piece in pieces)


def _inside(piece: np.ndarray, point: np.ndarray, tol: float = 1e-9) -> bool:
    hull = ConvexHull(piece)
    return bool(np.all(hull.equations[:, :3] @ point + hull.equations[:, 3] <= tol))


def test_decompositions_are_cached_by_content(tmp_path, monkeypatch):
    import coacd

    path = tmp_path / "ell.obj"
    l_prism().export(path)
    cache = tmp_path / "cache"
    first = objects.from_mesh_files([path], cache_dir=cache)
    entries = list((cache / "objects").glob("*.npz"))
    assert len(entries) == 1 and re.fullmatch(r"[0-9a-f]{64}\.npz", entries[0].name)

    def no_coacd(*args, **kwargs):
        raise AssertionError("CoACD ran although the decomposition is cached")

    monkeypatch.setattr(coacd, "run_coacd", no_coacd)
    second = objects.from_mesh_files([path], cache_dir=cache)
    assert len(second.pieces[0]) == len(first.pieces[0])
    assert all(np.array_equal(a, b) for a, b in zip(first.pieces[0], second.pieces[0]))
    assert np.array_equal(first.surface_points[0], second.surface_points[0])
    assert second.file_scale == first.file_scale
    # a renamed copy with the same bytes hits the same entry
    copy = tmp_path / "copy.obj"
    copy.write_bytes(path.read_bytes())
    assert objects.from_mesh_files([copy], cache_dir=cache).names == ("copy",)
    # other parameters or other bytes miss the cache (and would run CoACD)
    with pytest.raises(AssertionError, match="CoACD ran"):
        objects.from_mesh_files([path], cache_dir=cache, threshold=0.2)
    with pytest.raises(AssertionError, match="CoACD ran"):
        objects.from_mesh_files([path], cache_dir=cache, max_pieces=3)
    path.write_text(path.read_text() + "\n# edited\n")
    with pytest.raises(AssertionError, match="CoACD ran"):
        objects.from_mesh_files([path], cache_dir=cache)


def test_a_corrupt_cache_entry_is_recomputed(tmp_path, monkeypatch):
    import coacd

    calls = []

    def fake_coacd(mesh, **kwargs):  # test double: one box-shaped piece, quickly
        calls.append(kwargs)
        lo, hi = mesh.vertices.min(axis=0), mesh.vertices.max(axis=0)
        box = trimesh.creation.box(bounds=[lo, hi])
        return [[np.asarray(box.vertices), np.asarray(box.faces)]]

    monkeypatch.setattr(coacd, "run_coacd", fake_coacd)
    path = tmp_path / "ell.ply"
    l_prism().export(path)
    objects.from_mesh_files([path], cache_dir=tmp_path)
    assert len(calls) == 1 and calls[0]["threshold"] == objects.COACD_THRESHOLD
    assert calls[0]["max_convex_hull"] == objects.COACD_MAX_PIECES
    entry = next((tmp_path / "objects").glob("*.npz"))
    entry.write_bytes(b"garbage")
    with pytest.warns(UserWarning, match="unreadable cache entry"):
        objs = objects.from_mesh_files([path], cache_dir=tmp_path)
    assert len(calls) == 2 and len(objs.pieces[0]) == 1
    objects.from_mesh_files([path], cache_dir=tmp_path)
    assert len(calls) == 2  # rewritten entry is good again


def test_from_mesh_files_rejects_bad_arguments(tmp_path):
    a = tmp_path / "a" / "thing.stl"
    b = tmp_path / "b" / "thing.obj"
    for p in (a, b):
        p.parent.mkdir()
        l_prism().export(p)
    with pytest.raises(ValueError, match="both be named 'thing'"):
        objects.from_mesh_files([a, b], cache_dir=tmp_path / "c")
    with pytest.raises(TypeError, match="list of paths"):
        objects.from_mesh_files(str(a))  # type: ignore[arg-type]
    with pytest.raises(FileNotFoundError, match="nothing.stl"):
        objects.from_mesh_files([tmp_path / "nothing.stl"], cache_dir=tmp_path / "c")
    with pytest.raises(ValueError, match="threshold"):
        objects.decompose(*_box_arrays(), threshold=0.0)
    with pytest.raises(ValueError, match="max_pieces"):
        objects.decompose(*_box_arrays(), max_pieces=0)


def _box_arrays() -> tuple[np.ndarray, np.ndarray]:
    box = trimesh.creation.box()
    return np.asarray(box.vertices), np.asarray(box.faces)


# --- built-in shapes ------------------------------------------------------------------------------------------
def test_builtin_loads_the_generated_assets():
    folder = paths.assets_dir() / "objects" / "meshdata"
    if not folder.is_dir():
        pytest.fail(f"{folder} is missing: run `python -m dexwarp_rs.data.shapes --out assets/objects`")
    objs = objects.builtin(n_samples=256)
    assert 24 <= len(objs) <= 32 and "bottle" in objs.names and objs.source.startswith("built-in shapes")
    assert all(p.shape == (256, 3) for p in objs.surface_points)
    again = objects.builtin(["bottle"], n_samples=256)
    assert np.array_equal(again.surface_points[0], objs.surface_points[objs.index("bottle")])
