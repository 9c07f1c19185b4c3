"""dexwarp_rs.data.shapes: the built-in objects (determinism, geometry, sizes) and their episodes (reset poses)."""

from __future__ import annotations

import io
import json
import math
import zipfile
from collections import Counter
from pathlib import Path

import numpy as np
import pytest
import trimesh
from hypothesis import given
from hypothesis import strategies as st
from scipy.spatial import ConvexHull
from scipy.spatial.transform import Rotation

from dexwarp_rs.core import paths
from dexwarp_rs.data import graspm3, objects, shapes

COACD_KINDS = {"mug", "blob_star"}  # shapes whose pieces CoACD approximates; all others are exact


@pytest.fixture(scope="module")
def assets() -> Path:
    folder = paths.assets_dir() / "objects"
    if not (folder / "meshdata").is_dir():
        pytest.fail(f"{folder} is missing: run `python -m dexwarp_rs.data.shapes --out assets/objects`")
    return folder


@pytest.fixture(scope="module")
def builtin() -> objects.ObjectSet:
    return objects.builtin()


def _files(root: Path, name: str) -> dict[str, bytes]:
    found = {str(p.relative_to(root)): p.read_bytes() for p in (root / "meshdata" / name).rglob("*") if p.is_file()}
    found[f"episodes/{name}.npz"] = (root / "episodes" / f"{name}.npz").read_bytes()
    return found


# Generation runs through libm and numpy's SIMD kernels (sin, atan2, matrix products), whose last bit differs
# between CPUs and library builds, so the files are compared by content: episode arrays to 1e-12 (a few ulp of
# the values, far below any physical meaning), OBJ vertices to one unit of their last written digit (a value
# one ulp from a rounding boundary may round either way), everything else byte for byte.
EPISODE_ATOL = 1e-12
OBJ_ATOL = 1.01 * 10.0**-shapes.OBJ_DECIMALS


def _npz_arrays(blob: bytes, rel: str) -> dict[str, np.ndarray]:
    with zipfile.ZipFile(io.BytesIO(blob)) as zf:
        # fixed zip timestamps: regenerating the files leaves git nothing to see
        assert {i.date_time for i in zf.infolist()} == {(1980, 1, 1, 0, 0, 0)}, f"{rel}: zip timestamps"
    with np.load(io.BytesIO(blob), allow_pickle=False) as z:
        return {k: z[k] for k in z.files}


def _obj_parts(text: str) -> tuple[list[str], np.ndarray]:
    lines = text.splitlines()
    other = [line for line in lines if not line.startswith("v ")]
    vertices = np.array([[float(x) for x in line.split()[1:]] for line in lines if line.startswith("v ")])
    return other, vertices.reshape(-1, 3)


def same_content(rel: str, fresh: bytes, committed: bytes) -> str | None:
    """None when a generated file matches the committed one (see above for what "matches" means), else why not."""
    if fresh == committed:
        return None
    if rel.endswith(".npz"):
        a, b = _npz_arrays(fresh, rel), _npz_arrays(committed, rel)
        if a.keys() != b.keys():
            return f"{rel}: arrays {sorted(a)} vs {sorted(b)}"
        for key in a:
            if a[key].shape != b[key].shape or a[key].dtype != b[key].dtype:
                return f"{rel}: {key} is {a[key].dtype}{a[key].shape} vs {b[key].dtype}{b[key].shape}"
            err = float(np.max(np.abs(a[key] - b[key]), initial=0.0))
            if not err <= EPISODE_ATOL:
                return f"{rel}: {key} differs by {err:.3g}"
        return None
    if rel.endswith(".obj"):
        (lines_a, va), (lines_b, vb) = _obj_parts(fresh.decode()), _obj_parts(committed.decode())
        if lines_a != lines_b or va.shape != vb.shape:
            return f"{rel}: faces, header or vertex count differ"
        err = float(np.max(np.abs(va - vb), initial=0.0))
        return None if err <= OBJ_ATOL else f"{rel}: a vertex moved by {err:.3g}"
    return f"{rel} differs from the committed file"


# --- determinism -------------------------------------------------------------------------------------------------
def test_generation_reproduces_the_committed_files(tmp_path, assets):
    # every shape but "mug" (a second CoACD mug costs ~20 s and adds nothing mug_tall does not check)
    names = [s.name for s in shapes.BUILTIN_SHAPES if s.name != "mug"]
    shapes.generate(tmp_path, names=names)
    for name in names:
        fresh, committed = _files(tmp_path, name), _files(assets, name)
        assert fresh.keys() == committed.keys(), name
        for rel in fresh:
            assert same_content(rel, fresh[rel], committed[rel]) is None


def test_content_comparison_tolerates_last_bits_only(assets):
    rel = "episodes/bottle.npz"
    committed = (assets / rel).read_bytes()
    eps = shapes.load_episodes(assets / rel)
    assert same_content(rel, shapes.episodes_npz_bytes(eps), committed) is None
    eps.reset_command[3, 4] = np.nextafter(eps.reset_command[3, 4], np.inf)  # one ulp: another CPU's atan2
    blob = shapes.episodes_npz_bytes(eps)
    assert blob != committed and same_content(rel, blob, committed) is None
    eps.reset_command[3, 4] += 1e-9  # a real change
    assert "reset_command differs" in same_content(rel, shapes.episodes_npz_bytes(eps), committed)
    buf = io.BytesIO()
    with zipfile.ZipFile(io.BytesIO(committed)) as src, zipfile.ZipFile(buf, "w") as dst:
        for info in src.infolist():  # the same arrays, stamped with a wall-clock time
            dst.writestr(zipfile.ZipInfo(info.filename, date_time=(2024, 5, 1, 12, 0, 0)), src.read(info))
    with pytest.raises(AssertionError, match="zip timestamps"):
        same_content(rel, buf.getvalue(), committed)
    obj = "meshdata/bottle/coacd/decomposed.obj"
    text = (assets / obj).read_text()
    first = next(line for line in text.splitlines() if line.startswith("v "))
    x = float(first.split()[1])

    def nudged(dx: float) -> bytes:
        return text.replace(first, f"v {x + dx:.{shapes.OBJ_DECIMALS}f} " + " ".join(first.split()[2:]), 1).encode()

    assert same_content(obj, nudged(10.0**-shapes.OBJ_DECIMALS), text.encode()) is None
    assert "a vertex moved" in same_content(obj, nudged(5 * 10.0**-shapes.OBJ_DECIMALS), text.encode())
    assert "differs" in same_content("meshdata/bottle/coacd/coacd_1.urdf", b"<robot/>", text.encode())


def test_the_set_on_disk_is_exactly_the_generator_list(assets):
    names = [s.name for s in shapes.BUILTIN_SHAPES]
    assert sorted(p.name for p in (assets / "meshdata").iterdir()) == sorted(names)
    assert sorted(p.stem for p in (assets / "episodes").glob("*.npz")) == sorted(names)
    catalog = json.loads((assets / "catalog.json").read_text())
    assert [e["name"] for e in catalog["objects"]] == names and catalog["seed"] == shapes.DEFAULT_SEED
    readme = (assets / "README.md").read_text()
    assert "python -m dexwarp_rs.data.shapes --out assets/objects --seed 0" in readme
    assert all(f"`{n}`" in readme for n in names)


def test_the_seed_changes_random_shapes_and_episodes_only():
    blob0 = shapes.build_shape(shapes.shape_spec("blob_convex_7"), seed=0)
    blob1 = shapes.build_shape(shapes.shape_spec("blob_convex_7"), seed=1)
    assert blob0.files != blob1.files
    box0 = shapes.build_shape(shapes.shape_spec("box_cube_6"), seed=0)
    box1 = shapes.build_shape(shapes.shape_spec("box_cube_6"), seed=1)
    assert box0.files == box1.files  # an analytic box has nothing random
    ep0, ep1 = shapes.make_episodes(box0, 4, seed=0), shapes.make_episodes(box0, 4, seed=1)
    assert not np.array_equal(ep0.reset_command, ep1.reset_command)
    assert shapes.episodes_npz_bytes(ep0) == shapes.episodes_npz_bytes(shapes.make_episodes(box0, 4, seed=0))


def test_episode_files_have_fixed_zip_timestamps(assets):
    with zipfile.ZipFile(assets / "episodes" / "bottle.npz") as zf:
        assert {i.date_time for i in zf.infolist()} == {(1980, 1, 1, 0, 0, 0)}
        assert sorted(zf.namelist()) == sorted(f"{k}.npy" for k in shapes.EPISODE_KEYS)


# --- geometry ----------------------------------------------------------------------------------------------------
def test_surfaces_are_watertight_outward_and_normalised(assets):
    for spec in shapes.BUILTIN_SHAPES:
        mesh = graspm3.load_meshdata(assets / "meshdata", spec.name)
        tm = trimesh.Trimesh(mesh.surface.vertices, mesh.surface.faces, process=False)
        assert tm.is_watertight and tm.is_winding_consistent, spec.name
        assert tm.volume > 0, f"{spec.name}: faces point inward"
        lo, hi = mesh.surface.vertices.min(axis=0), mesh.surface.vertices.max(axis=0)
        assert np.abs(0.5 * (lo + hi)).max() < 2e-6, spec.name
        assert np.linalg.norm(hi - lo) == pytest.approx(objects.NORMALISED_DIAGONAL, abs=1e-5), spec.name


def test_pieces_are_convex_and_cover_the_surface(assets, builtin):
    for spec in shapes.BUILTIN_SHAPES:
        pieces = builtin.pieces[builtin.index(spec.name)]
        samples = builtin.surface_points[builtin.index(spec.name)]
        surface = graspm3.load_meshdata(assets / "meshdata", spec.name).surface
        lo, hi = surface.vertices.min(axis=0), surface.vertices.max(axis=0)
        tol = 1e-3 if spec.kind in COACD_KINDS else 1e-9  # normalised units
        outside = np.full(len(samples), np.inf)
        for piece in pieces:
            hull = ConvexHull(piece)
            assert len(hull.vertices) == len(piece), f"{spec.name}: a piece vertex is not on its hull"
            assert hull.volume > 1e-6
            assert np.all(piece >= lo - tol) and np.all(piece <= hi + tol), f"{spec.name}: piece leaves the box"
            outside = np.minimum(outside, (samples @ hull.equations[:, :3].T + hull.equations[:, 3]).max(axis=1))
        assert outside.max() < tol, f"{spec.name}: a surface sample is {outside.max():.2g} outside every piece"
        if spec.kind == "bottle":
            assert len(pieces) == 4  # body, shoulder, neck, cap
        elif spec.kind not in COACD_KINDS:
            assert len(pieces) == 1, f"{spec.name}: a convex shape is one piece"
        else:
            assert len(pieces) >= 2, f"{spec.name}: a non-convex shape needs several pieces"


def _inside_any(pieces, points: np.ndarray) -> np.ndarray:
    inside = np.zeros(len(points), dtype=bool)
    for piece in pieces:
        eq = ConvexHull(piece).equations
        inside |= np.all(points @ eq[:, :3].T + eq[:, 3] <= 1e-12, axis=1)
    return inside


def test_the_mug_is_hollow_and_has_a_handle(assets, builtin):
    p = shapes.shape_spec("mug").params
    ro, height, wall, bottom, rho = (p["outer_diameter"] / 2, p["height"], p["wall"], p["bottom"], p["handle_radius"])
    ri = ro - wall
    surface = graspm3.load_meshdata(assets / "meshdata", "mug").surface
    scale = shapes.load_builtin_episodes("mug").obj_scale[0]
    # physical frame: cup axis = z, bottom at z = 0, handle on +x; its bounding box starts at (−ro, −ro, 0)
    lo_norm = surface.vertices.min(axis=0)

    def to_norm(phys: np.ndarray) -> np.ndarray:
        return lo_norm + (phys - np.array([-ro, -ro, 0.0])) / scale

    rng = np.random.default_rng(0)
    r = np.sqrt(rng.uniform(0, (ri - 0.002) ** 2, 2000))
    th = rng.uniform(0, 2 * math.pi, 2000)
    cavity = np.stack([r * np.cos(th), r * np.sin(th), rng.uniform(bottom + 0.002, height, 2000)], axis=1)
    pieces = builtin.pieces[builtin.index("mug")]
    assert _inside_any(pieces, to_norm(cavity)).mean() < 0.03  # CoACD leaves the cavity (nearly) empty
    handle_mid = np.array([[ro + rho, 0.0, height / 2]])
    handle_hole = np.array([[ro + rho / 2, 0.0, height / 2]])
    wall_point = np.array([[ro - wall / 2, 0.0, height / 2]])
    assert _inside_any(pieces, to_norm(handle_mid)).all()
    assert not _inside_any(pieces, to_norm(handle_hole)).any()
    assert _inside_any(pieces, to_norm(wall_point)).all()


def test_sizes_counts_and_file_budget(assets):
    catalog = {e["name"]: e for e in json.loads((assets / "catalog.json").read_text())["objects"]}
    assert 24 <= len(catalog) <= 32
    extents = []
    for spec in shapes.BUILTIN_SHAPES:
        surface = graspm3.load_meshdata(assets / "meshdata", spec.name).surface
        scale = shapes.load_builtin_episodes(spec.name).obj_scale
        assert np.all(scale == scale[0]) and scale[0] == pytest.approx(catalog[spec.name]["obj_scale"])
        largest = float((surface.vertices.max(axis=0) - surface.vertices.min(axis=0)).max() * scale[0])
        assert 0.055 <= largest <= 0.25, f"{spec.name}: largest extent {largest:.3f} m"  # GraspM3: 6–25 cm
        assert largest == pytest.approx(catalog[spec.name]["largest_extent_m"], abs=1e-4)
        extents.append(largest)
        assert catalog[spec.name]["pieces"] <= 24
    assert min(extents) < 0.07 and max(extents) > 0.2  # the range is covered, not just its middle
    kinds = Counter(s.kind for s in shapes.BUILTIN_SHAPES)
    assert {"box", "cylinder", "sphere", "capsule", "bottle", "mug", "blob_convex", "blob_star"} <= kinds.keys()
    total = sum(p.stat().st_size for p in assets.rglob("*") if p.is_file())
    assert total < 3_000_000, f"assets/objects is {total / 1e6:.1f} MB"


def test_the_bottle_has_its_documented_size(assets):
    surface = graspm3.load_meshdata(assets / "meshdata", "bottle").surface
    extent = (surface.vertices.max(axis=0) - surface.vertices.min(axis=0)) * shapes.load_builtin_episodes(
        "bottle"
    ).obj_scale[0]
    p = shapes.shape_spec("bottle").params
    height = p["body_height"] + p["shoulder_height"] + p["neck_height"] + p["cap_height"]
    assert extent[2] == pytest.approx(height, abs=1e-5)
    assert extent[0] == pytest.approx(p["body_diameter"], abs=1e-5)  # a ring vertex lies on +x


def test_lathe_volume_and_winding():
    n, r, h = 24, 1.0, 2.0
    v, f = shapes.lathe([(0.0, 0.0), (r, 0.0), (r, h), (0.0, h)], n)
    tm = trimesh.Trimesh(v, f, process=False)
    assert tm.is_watertight and tm.volume == pytest.approx(0.5 * n * r * r * math.sin(2 * math.pi / n) * h)
    v, f = shapes.lathe([(0.0, 0.0), (1.0, 0.0), (1.0, 1.0), (0.8, 1.0), (0.8, 0.1), (0.0, 0.1)], n)
    cup = trimesh.Trimesh(v, f, process=False)
    poly = 0.5 * n * math.sin(2 * math.pi / n)
    assert cup.is_watertight and cup.volume == pytest.approx(poly * (1.0 - 0.64 * 0.9))


# --- episodes ------------------------------------------------------------------------------------------------
@pytest.mark.parametrize("up", shapes.ALL_UPS)
def test_up_rotation_points_the_named_axis_up(up):
    a = shapes.up_rotation(up)
    axis = np.zeros(3)
    axis["xyz".index(up[1])] = 1.0 if up[0] == "+" else -1.0
    assert np.allclose(a[2], axis) and np.allclose(a @ a.T, np.eye(3)) and np.linalg.det(a) == pytest.approx(1)
    assert np.allclose(a @ axis, [0, 0, 1])


@given(st.integers(1, 40), st.sampled_from([shapes.ALL_UPS, shapes.LYING, shapes.FLAT, ("+z",)]))
def test_up_quota_has_the_requested_size_and_proportions(count, ups):
    quota = shapes.up_quota(ups, count)
    assert len(quota) == count and set(quota) <= set(ups)
    weights = np.array([shapes.UP_AXES[u] for u in ups], float)
    got = np.array([quota.count(u) for u in ups])
    assert np.all(np.abs(got - count * weights / weights.sum()) < 1.0)


def test_up_quota_of_twelve_follows_graspm3():
    assert Counter(shapes.up_quota(shapes.ALL_UPS, 12)) == {"+z": 6, "-z": 2, "+x": 1, "-x": 1, "+y": 1, "-y": 1}


def test_episodes_put_the_open_hand_15_to_20_cm_away_with_the_palm_facing_the_object(builtin):
    for spec in shapes.BUILTIN_SHAPES:
        ep = shapes.load_builtin_episodes(spec.name)
        assert len(ep) == shapes.EPISODES_PER_OBJECT and ep.name == spec.name
        samples = builtin.surface_points[builtin.index(spec.name)]
        cmd = ep.reset_command
        assert np.all(cmd[:, 0] == 0.0) and np.all(cmd[:, 1] > 0)  # canonical: x = 0, +y side
        assert np.array_equal(cmd[:, 6:], np.tile(shapes.OPEN_FINGERS, (len(ep), 1)))
        ups = []
        for k in range(len(ep)):
            rot, scale = ep.obj_rotmat[k], ep.obj_scale[k]
            # axis-aligned "up" choice times a yaw (task-spec §5.3)
            row = ep.obj_rotmat[k][2]
            assert np.isclose(np.abs(row).max(), 1.0) and np.isclose(np.abs(row).sum(), 1.0)
            ups.append(("+" if row[np.argmax(np.abs(row))] > 0 else "-") + "xyz"[np.argmax(np.abs(row))])
            brute_min_z = min(float(rot[2] @ s) for s in samples) * scale
            assert ep.min_z[k] == pytest.approx(brute_min_z, abs=1e-12)
            world = np.array([0.0, 0.0, -brute_min_z]) + samples @ rot.T * scale  # settled object, table top z = 0
            centre = np.array([0.0, 0.0, -brute_min_z])
            wrist = cmd[k, :3] + [0.0, 0.0, 0.0025]  # hand base = command + (0, 0, 0.0025) above the table top
            hand = Rotation.from_euler("XYZ", cmd[k, 3:6]).as_matrix()
            to_centre = (centre - wrist) / np.linalg.norm(centre - wrist)
            assert hand[:, 0] @ to_centre > 0.9999, f"{spec.name}[{k}]: the palm does not face the object"
            distance = np.linalg.norm(world - wrist, axis=1).min()
            assert 0.15 - 1e-6 <= distance <= 0.20 + 1e-6, f"{spec.name}[{k}]: wrist {distance:.3f} m from surface"
            assert ep.surface_distance[k] == pytest.approx(distance, abs=1e-9)
            fingertip = wrist + 0.15 * hand[:, 2]
            assert wrist[2] > shapes.TABLE_CLEARANCE and fingertip[2] > shapes.TABLE_CLEARANCE
            elevation = math.degrees(math.atan2(wrist[2] - centre[2], wrist[1]))
            assert shapes.ELEVATION_DEG[0] - 1e-9 <= elevation <= shapes.ELEVATION_DEG[1] + 1e-9
        assert Counter(ups) == Counter(shapes.up_quota(spec.ups, len(ep))), spec.name


def test_load_episodes_rejects_malformed_files(tmp_path):
    good = shapes.load_builtin_episodes("box_cube_6")

    def write(name: str, **override) -> Path:
        arrays = {k: getattr(good, k) for k in shapes.EPISODE_KEYS}
        arrays.update(override)
        arrays = {k: v for k, v in arrays.items() if v is not None}
        path = tmp_path / f"{name}.npz"
        np.savez(path, **arrays)
        return path

    assert len(shapes.load_episodes(write("fine"))) == len(good)
    cases = {
        "reset_command": write("missing", reset_command=None),
        "obj_rotmat": write("shape", obj_rotmat=good.obj_rotmat[:-1]),
        "min_z": write("nan", min_z=np.full(len(good), np.nan)),
        "obj_scale": write("negative", obj_scale=-good.obj_scale),
    }
    bent = good.obj_rotmat.copy()
    bent[0, 0, 0] += 0.1
    cases["obj_rotmat "] = write("bent", obj_rotmat=bent)
    for key, path in cases.items():
        with pytest.raises(ValueError) as err:
            shapes.load_episodes(path)
        assert str(path) in str(err.value) and key.strip() in str(err.value), str(err.value)
    garbage = tmp_path / "garbage.npz"
    garbage.write_bytes(b"PK nonsense")
    with pytest.raises(ValueError, match="garbage.npz"):
        shapes.load_episodes(garbage)
    with pytest.raises(FileNotFoundError, match="absent.npz"):
        shapes.load_episodes(tmp_path / "absent.npz")


def test_cli_writes_only_the_named_shapes(tmp_path, capsys):
    assert shapes.main(["--out", str(tmp_path), "--only", "box_cube_6", "ball_6", "--episodes", "3"]) == 0
    assert sorted(p.name for p in (tmp_path / "meshdata").iterdir()) == ["ball_6", "box_cube_6"]
    assert len(shapes.load_episodes(tmp_path / "episodes" / "ball_6.npz")) == 3
    assert not (tmp_path / "catalog.json").exists()
    assert "box_cube_6" in capsys.readouterr().out
    with pytest.raises(SystemExit):
        shapes.main(["--out", str(tmp_path), "--only", "no_such_shape"])
    with pytest.raises(SystemExit):
        shapes.main(["--out", str(tmp_path), "--episodes", "0"])


def test_npz_bytes_load_back(tmp_path):
    ep = shapes.load_builtin_episodes("bottle")
    blob = shapes.episodes_npz_bytes(ep)
    with np.load(io.BytesIO(blob)) as z:
        for key in shapes.EPISODE_KEYS:
            assert np.array_equal(z[key], getattr(ep, key))
