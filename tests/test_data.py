"""dexwarp_rs.data.graspm3 and dexwarp_rs.core.paths: GraspM3 loading and validation, canonicalisation, spawn height.

Tests marked by the ``graspm3_root`` fixture read the reference data (``$DEXWARP_DATA`` or ../shared/data); without
it they are skipped with the reason printed, or fail when ``DEXWARP_REQUIRE_DATA=1`` (for CI).
"""

from __future__ import annotations

import json
import math
import os
import re
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.distance import pdist
from scipy.spatial.transform import Rotation

from dexwarp_rs.core import paths
from dexwarp_rs.data import graspm3, objects

GRASPM3_SCALES = (0.0504, 0.0672, 0.084, 0.1008, 0.126)  # task-spec §5.1


def _need(path: Path | None, what: str) -> Path:
    if path is None:
        reason = f"{what} not found (set $DEXWARP_DATA or provide ../shared/data)"
        if os.environ.get("DEXWARP_REQUIRE_DATA") == "1":
            pytest.fail(reason)
        print("SKIP:", reason)
        pytest.skip(reason)
    return path


@pytest.fixture(scope="module")
def graspm3_root() -> Path:
    return _need(paths.graspm3_dir(), "GraspM3 sample (<data>/graspm3)")


@pytest.fixture(scope="module")
def all_trajectories(graspm3_root: Path) -> list[graspm3.Trajectories]:
    return [
        graspm3.load_trajectories(graspm3_root / "trajectories" / f"{code}.npy")
        for code in graspm3.list_objects(graspm3_root / "trajectories")
    ]


def _concat(trajs: list[graspm3.Trajectories]) -> tuple[np.ndarray, np.ndarray]:
    return np.concatenate([t.grasp_seqs for t in trajs]), np.concatenate([t.obj_rotmat for t in trajs])


# --- the real sample ---------------------------------------------------------------------------------------------
def test_every_trajectory_file_loads_with_the_documented_shapes(graspm3_root, all_trajectories):
    labels = graspm3.load_labels(graspm3_root / "isaac_replay_labels.json")
    assert len(all_trajectories) == labels.header["n_objects"] == 60
    total = 0
    for t in all_trajectories:
        assert t.object == t.path.stem
        b = len(t)
        assert 20 <= b <= 40  # task-spec §7.2
        assert t.grasp_seqs.shape == (b, 70, 12) and t.grasp_seqs.dtype == np.float64
        assert t.obj_rotmat.shape == (b, 3, 3) and t.obj_scale.shape == (b,)
        assert np.allclose(np.linalg.det(t.obj_rotmat), 1.0, atol=1e-5)
        nearest = np.min(np.abs(t.obj_scale[:, None] - np.array(GRASPM3_SCALES)), axis=1)
        assert nearest.max() < 1e-6
        assert np.all(t.grasp_seqs[:, 0, 6] == pytest.approx(0.0, abs=1e-9))  # thumb yaw open at frame 0
        total += b
    assert total == labels.header["n_trajectories"] == len(labels.records)


def test_every_meshdata_folder_loads_in_coacd_1_urdf_order(graspm3_root):
    for code in graspm3.list_objects(graspm3_root / "trajectories"):
        mesh = graspm3.load_meshdata(graspm3_root / "meshdata", code)
        assert 1 <= len(mesh.pieces) <= 45  # task-spec §5.1
        numbers = [int(re.search(r"_(\d+)\.obj$", p.name).group(1)) for p in mesh.piece_files]
        urdf = (graspm3_root / "meshdata" / code / "coacd" / "coacd_1.urdf").read_text()
        listed = [int(n) for n in re.findall(r"<collision>.*?piece_(\d+)\.obj", urdf, flags=re.S)]
        assert numbers == listed
        for piece, piece_file in zip(mesh.pieces, mesh.piece_files):
            assert piece.shape[1] == 3 and len(piece) >= 4
            assert len(piece) == sum(1 for line in piece_file.read_text().splitlines() if line.startswith("v "))
        v = mesh.surface.vertices
        lo, hi = v.min(axis=0), v.max(axis=0)
        assert np.abs(0.5 * (lo + hi)).max() <= 0.01  # normalised: centred (task-spec §5.1: ≤ 0.003)
        assert 1.9 <= np.linalg.norm(hi - lo) <= 3.3  # and diagonal 1.96–3.23
        assert mesh.surface.faces.max() < len(v)


def test_canonicalisation_puts_frame_zero_on_the_positive_y_axis(all_trajectories):
    seqs, rot = _concat(all_trajectories)
    canon, canon_rot = graspm3.canonicalise(seqs, rot)
    assert np.abs(canon[:, 0, 0]).max() < 1e-9
    assert canon[:, 0, 1].min() > 0
    assert np.allclose(canon[:, 0, 1], np.hypot(seqs[:, 0, 0], seqs[:, 0, 1]), atol=1e-12)
    # task-spec §7.2: the frame-0 xy radius is 0.003–0.328 m
    assert 0.0025 < canon[:, 0, 1].min() and canon[:, 0, 1].max() < 0.33
    assert np.array_equal(canon[..., 6:], seqs[..., 6:])  # fingers untouched
    assert np.array_equal(canon[..., 2], seqs[..., 2])  # a rotation about z keeps heights


def test_canonicalisation_preserves_palm_path_and_object_relative_pose(all_trajectories):
    seqs, rot = _concat(all_trajectories)
    canon, canon_rot = graspm3.canonicalise(seqs, rot)
    p, q = seqs[..., :3], canon[..., :3]
    # the palm path is moved rigidly: every pairwise distance is kept
    for before, after in zip(p, q):
        assert np.abs(pdist(before) - pdist(after)).max() < 1e-9
    # relative to the object (centre o on the z axis, any height): R_objᵀ (p − o) and R_objᵀ R_wrist are kept
    o = np.array([0.0, 0.0, 0.05])
    rel_before = np.einsum("bji,btj->bti", rot, p - o)
    rel_after = np.einsum("bji,btj->bti", canon_rot, q - o)
    assert np.abs(rel_before - rel_after).max() < 1e-9
    wrist_before = Rotation.from_euler("XYZ", seqs[..., 3:6].reshape(-1, 3)).as_matrix().reshape(p.shape[:2] + (3, 3))
    wrist_after = Rotation.from_euler("XYZ", canon[..., 3:6].reshape(-1, 3)).as_matrix().reshape(p.shape[:2] + (3, 3))
    rr_before = np.einsum("bji,btjk->btik", rot, wrist_before)
    rr_after = np.einsum("bji,btjk->btik", canon_rot, wrist_after)
    assert np.abs(rr_before - rr_after).max() < 1e-9
    assert np.abs(np.linalg.det(canon_rot) - 1).max() < 1e-5


def test_euler_jump_statistic_matches_the_challenge(graspm3_root, all_trajectories):
    seqs, rot = _concat(all_trajectories)
    raw = seqs.copy()
    raw[..., 3:6] = np.unwrap(raw[..., 3:6], axis=1)
    assert graspm3.count_euler_jumps(raw) == 0  # task-spec §7.2: raw angles never jump by more than π
    canon, _ = graspm3.canonicalise(seqs, rot)
    jumps = graspm3.count_euler_jumps(canon)
    fraction = jumps / len(canon)
    print(
        f"canonicalised replays with a 2π jump: {jumps}/{len(canon)} = {fraction:.2%} "
        f"(per axis roll/pitch/yaw: {graspm3.euler_jumps(canon).sum(axis=0).tolist()})"
    )
    assert 0.06 <= fraction <= 0.11  # the full 75-object set: 197/2329 = 8.5% (task-spec §11.7)
    # trajectory by trajectory, the labels (derived from the challenge's own files) agree exactly
    labels = graspm3.load_labels(graspm3_root / "isaac_replay_labels.json")
    mask = graspm3.euler_jumps(canon).any(axis=1)
    expected = np.array([labels.get(t.object, i).canonical_angle_jump for t in all_trajectories for i in range(len(t))])
    assert np.array_equal(mask, expected)
    continuous, _ = graspm3.canonicalise(seqs, rot, rewrap=False)
    assert graspm3.count_euler_jumps(continuous) == 0


def test_spawn_min_z_matches_brute_force_and_isaac_settled_heights(graspm3_root):
    traces = graspm3.load_success_traces(graspm3_root / "isaac_success_traces.json")
    residual = []
    cache: dict[str, tuple[np.ndarray, graspm3.Trajectories]] = {}
    for (code, i), trace in traces.items():
        if code not in cache:
            mesh = graspm3.load_meshdata(graspm3_root / "meshdata", code)
            cache[code] = (
                graspm3.surface_samples(mesh.surface, 2048, 0),
                graspm3.load_trajectories(graspm3_root / "trajectories" / f"{code}.npy"),
            )
        samples, traj = cache[code]
        min_z = graspm3.spawn_min_z(samples, traj.obj_rotmat[i], traj.obj_scale[i])
        residual.append(trace.settled_z - (0.6 - min_z))
    # brute force for one object, every trajectory
    samples, traj = next(iter(cache.values()))
    batch = graspm3.spawn_min_z(samples, traj.obj_rotmat, traj.obj_scale)
    for k in range(len(traj)):
        brute = min(float((traj.obj_rotmat[k] @ s)[2] * traj.obj_scale[k]) for s in samples)
        assert batch[k] == pytest.approx(brute, abs=1e-12)
    assert np.all((batch < 0) & (batch > -0.13))  # task-spec §5.3: −0.123 … −0.005
    residual = np.abs(np.array(residual))
    # Isaac's settled object sits at 0.6 − min_z (task-spec §2: mean −0.9 mm; tipped objects up to −20 mm)
    assert np.median(residual) < 1e-3
    assert np.mean(residual < 3e-3) > 0.8


def test_labels_and_traces_are_consistent(graspm3_root):
    labels = graspm3.load_labels(graspm3_root / "isaac_replay_labels.json")
    counts = {k: sum(r.label == k for r in labels.records) for k in graspm3.REPLAY_LABEL_VALUES}
    assert counts == labels.header["counts"]
    traces = graspm3.load_success_traces(graspm3_root / "isaac_success_traces.json")
    assert len(traces) == counts["success"]
    for (code, i), trace in traces.items():
        label = labels.get(code, i)
        assert label is not None and label.label == "success"
        assert label.first_success_frame == trace.first_success_frame
        assert trace.object_z.shape == (70,)
        assert trace.object_z[0] == pytest.approx(trace.settled_z, abs=1e-4)
    assert [r.traj_index for r in labels.for_object(labels.records[0].object)] == sorted(
        r.traj_index for r in labels.records if r.object == labels.records[0].object
    )


# --- malformed files -------------------------------------------------------------------------------------------
def _good_dict(b: int = 2) -> dict:
    rng = np.random.default_rng(0)
    return {
        "grasp_seqs": rng.normal(size=(b, 70, 12)).astype(np.float32),
        "obj_rotmat": Rotation.random(b, random_state=1).as_matrix().astype(np.float32),
        "obj_scale": np.full(b, 0.084, dtype=np.float32),
        "obj_code_idx": ["thing"] * b,
    }


def _write(path: Path, content) -> Path:
    np.save(path, np.array(content, dtype=object), allow_pickle=True)
    return path


def test_a_good_synthetic_file_loads(tmp_path):
    t = graspm3.load_trajectories(_write(tmp_path / "thing.npy", _good_dict()))
    assert t.object == "thing" and len(t) == 2 and t.grasp_seqs.dtype == np.float64


@pytest.mark.parametrize(
    "mutate, key",
    [
        (lambda d: d.pop("grasp_seqs"), "grasp_seqs"),
        (lambda d: d.pop("obj_rotmat"), "obj_rotmat"),
        (lambda d: d.pop("obj_scale"), "obj_scale"),
        (lambda d: d.__setitem__("grasp_seqs", np.zeros((2, 69, 12))), "grasp_seqs"),
        (lambda d: d.__setitem__("grasp_seqs", np.zeros((2, 70, 11))), "grasp_seqs"),
        (lambda d: d["grasp_seqs"].__setitem__((1, 5, 3), np.nan), "grasp_seqs"),
        (lambda d: d.__setitem__("obj_rotmat", np.zeros((3, 3, 3))), "obj_rotmat"),
        (lambda d: d["obj_rotmat"].__setitem__((0, 0, 0), 2.0), "obj_rotmat"),
        (lambda d: d.__setitem__("obj_rotmat", -np.broadcast_to(np.eye(3), (2, 3, 3)).copy()), "obj_rotmat"),
        (lambda d: d["obj_scale"].__setitem__(1, -0.1), "obj_scale"),
        (lambda d: d.__setitem__("obj_scale", np.array([0.1, np.inf])), "obj_scale"),
        (lambda d: d.__setitem__("obj_scale", np.full(3, 0.1)), "obj_scale"),
        (lambda d: d.__setitem__("obj_code_idx", ["a", "b"]), "obj_code_idx"),
        (lambda d: d.__setitem__("grasp_seqs", np.array([["x"] * 12] * 70 * 2).reshape(2, 70, 12)), "grasp_seqs"),
    ],
)
def test_malformed_trajectory_files_name_file_and_key(tmp_path, mutate, key):
    d = _good_dict()
    mutate(d)
    path = _write(tmp_path / "bad.npy", d)
    with pytest.raises(ValueError) as err:
        graspm3.load_trajectories(path)
    assert str(path) in str(err.value) and key in str(err.value)


def test_truncated_missing_and_non_dict_files(tmp_path):
    good = _write(tmp_path / "good.npy", _good_dict())
    truncated = tmp_path / "truncated.npy"
    truncated.write_bytes(good.read_bytes()[: len(good.read_bytes()) // 2])
    with pytest.raises(ValueError, match=re.escape(str(truncated))):
        graspm3.load_trajectories(truncated)
    garbage = tmp_path / "garbage.npy"
    garbage.write_bytes(b"not numpy at all")
    with pytest.raises(ValueError, match=re.escape(str(garbage))):
        graspm3.load_trajectories(garbage)
    plain = tmp_path / "plain.npy"
    np.save(plain, np.zeros((2, 70, 12)))
    with pytest.raises(ValueError, match=re.escape(str(plain)) + ".*dict"):
        graspm3.load_trajectories(plain)
    with pytest.raises(FileNotFoundError, match="missing.npy"):
        graspm3.load_trajectories(tmp_path / "missing.npy")
    with pytest.raises(FileNotFoundError, match="nowhere"):
        graspm3.list_objects(tmp_path / "nowhere")
    assert graspm3.list_objects(tmp_path) == ["garbage", "good", "plain", "truncated"]


def _meshdata(tmp_path: Path, pieces: dict[str, str], decomposed: str, urdf: str | None) -> Path:
    folder = tmp_path / "md" / "obj" / "coacd"
    folder.mkdir(parents=True)
    for name, text in pieces.items():
        (folder / name).write_text(text)
    (folder / "decomposed.obj").write_text(decomposed)
    if urdf is not None:
        (folder / "coacd_1.urdf").write_text(urdf)
    return tmp_path / "md"


TETRA = "v 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 1\nf 1 3 2\nf 1 2 4\nf 1 4 3\nf 2 3 4\n"


def _urdf(names: list[str]) -> str:
    return (
        "<robot><link name='body'>"
        + "".join(f'<collision><geometry><mesh filename="{n}" scale="1 1 1"/></geometry></collision>' for n in names)
        + "</link></robot>"
    )


def test_meshdata_piece_order_follows_the_urdf_then_numbers(tmp_path):
    shifted = TETRA.replace("v 0 0 0", "v -1 -1 -1")
    names = {f"coacd_convex_piece_{i}.obj": TETRA if i != 10 else shifted for i in (0, 2, 10)}
    root = _meshdata(tmp_path, names, TETRA, None)
    mesh = graspm3.load_meshdata(root, "obj")
    assert [p.name for p in mesh.piece_files] == [f"coacd_convex_piece_{i}.obj" for i in (0, 2, 10)]
    assert mesh.pieces[2][0].tolist() == [-1, -1, -1]
    (root / "obj" / "coacd" / "coacd_1.urdf").write_text(_urdf([f"coacd_convex_piece_{i}.obj" for i in (10, 0, 2)]))
    mesh = graspm3.load_meshdata(root, "obj")
    assert [p.name for p in mesh.piece_files] == [f"coacd_convex_piece_{i}.obj" for i in (10, 0, 2)]
    assert mesh.pieces[0][0].tolist() == [-1, -1, -1]


def test_malformed_meshdata_names_the_file(tmp_path):
    with pytest.raises(FileNotFoundError, match="nothing"):
        graspm3.load_meshdata(tmp_path, "nothing")
    root = _meshdata(tmp_path, {"coacd_convex_piece_0.obj": "v 0 0 0\nv 1 x 0\n"}, TETRA, None)
    with pytest.raises(ValueError, match=r"coacd_convex_piece_0\.obj:2"):
        graspm3.load_meshdata(root, "obj")
    (root / "obj" / "coacd" / "coacd_convex_piece_0.obj").write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n")
    with pytest.raises(ValueError, match=r"coacd_convex_piece_0\.obj.*4 vertices"):
        graspm3.load_meshdata(root, "obj")
    (root / "obj" / "coacd" / "coacd_convex_piece_0.obj").write_text(TETRA)
    (root / "obj" / "coacd" / "decomposed.obj").write_text(TETRA + "f 1 2 9\n")
    with pytest.raises(ValueError, match=r"decomposed\.obj.*out of range"):
        graspm3.load_meshdata(root, "obj")
    (root / "obj" / "coacd" / "decomposed.obj").write_text(TETRA)
    (root / "obj" / "coacd" / "coacd_1.urdf").write_text(_urdf(["coacd_convex_piece_7.obj"]))
    with pytest.raises(FileNotFoundError, match=r"coacd_1\.urdf.*coacd_convex_piece_7"):
        graspm3.load_meshdata(root, "obj")


def test_read_obj_triangulates_polygons_and_resolves_negative_indices(tmp_path):
    path = tmp_path / "quad.obj"
    path.write_text("# c\nv 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nvn 0 0 1\nf 1//1 2//1 3//1 4//1\nf -4 -3 -2\n")
    mesh = graspm3.read_obj(path)
    assert mesh.faces.tolist() == [[0, 1, 2], [0, 2, 3], [0, 1, 2]]
    assert mesh.area() == pytest.approx(1.5)


def test_malformed_label_and_trace_files_name_file_and_field(tmp_path):
    bad = tmp_path / "labels.json"
    bad.write_text("{not json")
    with pytest.raises(ValueError, match=re.escape(str(bad))):
        graspm3.load_labels(bad)
    record = {"object": "a", "traj_index": 0, "label": "success", "first_success_frame": 40, "final_rise_m": 0.3}
    for field_name, value, expect in [
        ("label", "maybe", "label"),
        ("traj_index", "0", "traj_index"),
        ("traj_index", True, "traj_index"),
        ("object", None, "object"),
    ]:
        rec = dict(record, **{field_name: value})
        bad.write_text(json.dumps({"header": {}, "records": [record, rec]}))
        with pytest.raises(ValueError, match=re.escape(str(bad)) + r".*records\[1\]" + f".*{expect}"):
            graspm3.load_labels(bad)
    rec = dict(record)
    del rec["label"]
    bad.write_text(json.dumps({"records": [rec]}))
    with pytest.raises(ValueError, match=r"records\[0\].*'label'"):
        graspm3.load_labels(bad)
    bad.write_text(json.dumps({"records": [record, record]}))
    with pytest.raises(ValueError, match="duplicate"):
        graspm3.load_labels(bad)
    traces = tmp_path / "traces.json"
    trace = {
        "traj_index": 1,
        "settled_z": 0.65,
        "object_z_per_frame": [0.65] * 70,
        "first_success_frame": 50,
        "rise_final_m": 0.3,
    }
    traces.write_text(json.dumps({"objects": {"a": [trace]}}))
    assert graspm3.load_success_traces(traces)[("a", 1)].settled_z == 0.65
    traces.write_text(json.dumps({"objects": {"a": [dict(trace, object_z_per_frame=[0.65] * 69)]}}))
    with pytest.raises(ValueError, match=re.escape(str(traces)) + r".*\['a'\]\[0\].*object_z_per_frame"):
        graspm3.load_success_traces(traces)
    traces.write_text(json.dumps({"objects": {"a": [dict(trace, settled_z="high")]}}))
    with pytest.raises(ValueError, match="settled_z"):
        graspm3.load_success_traces(traces)
    with pytest.raises(FileNotFoundError, match="absent.json"):
        graspm3.load_success_traces(tmp_path / "absent.json")


# --- Euler helpers and canonicalisation invariants (synthetic) --------------------------------------------------
angles3 = st.lists(st.floats(-3 * math.pi, 3 * math.pi, allow_nan=False), min_size=3, max_size=3)


@given(st.lists(angles3, min_size=1, max_size=8))
def test_euler_matrix_matches_scipy_and_round_trips(triples):
    a = np.array(triples)
    mat = graspm3.euler_xyz_to_matrix(a)
    assert np.allclose(mat, Rotation.from_euler("XYZ", a).as_matrix(), atol=1e-12)
    back = graspm3.matrix_to_euler_xyz(mat)
    assert np.all(np.abs(back[:, [0, 2]]) <= math.pi) and np.all(np.abs(back[:, 1]) <= math.pi / 2)
    assert np.allclose(graspm3.euler_xyz_to_matrix(back), mat, atol=1e-6)


def _random_trajectories(seed: int, b: int, t: int, step: float) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    seqs = np.zeros((b, t, 12))
    seqs[:, 0, :3] = rng.uniform(-0.3, 0.3, size=(b, 3))
    seqs[:, :, :3] = seqs[:, :1, :3] + np.cumsum(rng.normal(scale=0.01, size=(b, t, 3)), axis=1)
    seqs[:, :, 3:6] = rng.uniform(-math.pi, math.pi, size=(b, 1, 3)) + np.cumsum(
        rng.normal(scale=step, size=(b, t, 3)), axis=1
    )
    seqs[:, :, 6:] = rng.uniform(0, 1.4, size=(b, t, 6))
    return seqs, Rotation.random(b, random_state=seed % (2**32)).as_matrix()


@settings(max_examples=60, deadline=None)
@given(st.integers(0, 2**31), st.integers(1, 4), st.integers(2, 30), st.floats(0.001, 0.5))
def test_canonicalise_invariants(seed, b, t, step):
    seqs, rot = _random_trajectories(seed, b, t, step)
    canon, canon_rot = graspm3.canonicalise(seqs, rot)
    cont, cont_rot = graspm3.canonicalise(seqs, rot, rewrap=False)
    phi = np.arctan2(seqs[:, 0, 0], seqs[:, 0, 1])
    rz = Rotation.from_euler("z", phi[:, None]).as_matrix()
    assert np.abs(canon[:, 0, 0]).max() < 1e-12 and np.all(canon[:, 0, 1] >= 0)
    assert np.allclose(canon[..., :3], np.einsum("bij,btj->bti", rz, seqs[..., :3]), atol=1e-12)
    assert np.array_equal(canon[..., 6:], seqs[..., 6:])
    assert np.allclose(canon_rot, rz @ rot, atol=1e-12) and np.array_equal(cont_rot, canon_rot)
    want = np.einsum("bij,btjk->btik", rz, graspm3.euler_xyz_to_matrix(seqs[..., 3:6]))
    for variant in (canon, cont):
        assert np.allclose(graspm3.euler_xyz_to_matrix(variant[..., 3:6]), want, atol=1e-9)
    assert np.all(np.abs(canon[..., [3, 5]]) <= math.pi) and np.all(np.abs(canon[..., 4]) <= math.pi / 2)
    assert np.array_equal(cont[:, 0], canon[:, 0])  # the continuous variant starts from the principal frame 0
    assert graspm3.count_euler_jumps(cont) == 0
    # canonicalising again is the identity (φ = 0): same rotations, same positions
    again, again_rot = graspm3.canonicalise(canon, canon_rot)
    assert np.allclose(again[..., :3], canon[..., :3], atol=1e-12) and np.allclose(again_rot, canon_rot, atol=1e-12)
    assert np.allclose(
        graspm3.euler_xyz_to_matrix(again[..., 3:6]), graspm3.euler_xyz_to_matrix(canon[..., 3:6]), atol=1e-9
    )


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 2**31), st.integers(2, 40))
def test_continuous_variant_equals_np_unwrap_away_from_gimbal(seed, t):
    rng = np.random.default_rng(seed)
    angles = np.zeros((3, t, 3))
    angles[..., 1] = np.clip(
        rng.uniform(-0.8, 0.8, (3, 1)) + np.cumsum(rng.normal(scale=0.02, size=(3, t)), 1), -1.2, 1.2
    )
    for k in (0, 2):
        angles[..., k] = rng.uniform(-math.pi, math.pi, (3, 1)) + np.cumsum(rng.normal(scale=0.2, size=(3, t)), 1)
    principal = graspm3.matrix_to_euler_xyz(graspm3.euler_xyz_to_matrix(angles))
    assert np.allclose(graspm3.continuous_euler_xyz(principal), np.unwrap(principal, axis=1), atol=1e-9)


def test_continuous_variant_undoes_the_pitch_family_switch():
    # pitch passes through π/2: the principal form switches family (roll, yaw jump by π); the continuous does not
    pitch = np.linspace(1.3, 1.85, 12)
    angles = np.stack([np.full(12, 0.4), pitch, np.full(12, -0.7)], axis=-1)[None]
    principal = graspm3.matrix_to_euler_xyz(graspm3.euler_xyz_to_matrix(angles))
    assert np.abs(np.diff(principal, axis=1)).max() > 2.5
    assert np.abs(np.diff(np.unwrap(principal, axis=1), axis=1)).max() > 2.5  # np.unwrap cannot help
    assert np.allclose(graspm3.continuous_euler_xyz(principal), angles, atol=1e-9)


def test_count_euler_jumps_counts_trajectories_per_axis():
    seqs = np.zeros((3, 5, 12))
    seqs[0, 3:, 3] = 2 * math.pi - 0.1  # roll wraps
    seqs[1, 2:, 5] = -4.0  # yaw jumps by 4 rad
    seqs[2, :, 4] = np.linspace(0, 1, 5)  # smooth
    assert graspm3.euler_jumps(seqs).tolist() == [[True, False, False], [False, False, True], [False, False, False]]
    assert graspm3.count_euler_jumps(seqs) == 2
    with pytest.raises(ValueError, match="grasp_seqs"):
        graspm3.count_euler_jumps(np.zeros((3, 5, 11)))
    with pytest.raises(ValueError, match="obj_rotmat"):
        graspm3.canonicalise(seqs, np.zeros((2, 3, 3)))


# --- surface samples and spawn height -------------------------------------------------------------------------
def test_surface_samples_are_deterministic_on_the_surface_and_area_uniform():
    cube = graspm3.Surface(*_cube())
    a = graspm3.surface_samples(cube, 3000, 7)
    assert np.array_equal(a, graspm3.surface_samples(cube, 3000, 7))
    assert not np.array_equal(a, graspm3.surface_samples(cube, 3000, 8))
    assert np.all(np.isclose(np.abs(a), 0.5).any(axis=1)) and np.all(np.abs(a) <= 0.5 + 1e-12)
    # two triangles of areas 1 and 3: a quarter of the samples on the first
    two = graspm3.Surface(
        np.array([[0, 0, 0], [2, 0, 0], [0, 1, 0], [10, 0, 0], [13, 0, 0], [10, 2, 0]], float),
        np.array([[0, 1, 2], [3, 4, 5]]),
    )
    pts = graspm3.surface_samples(two, 20000, 1)
    share = np.mean(pts[:, 0] < 5)
    assert abs(share - 0.25) < 4 * math.sqrt(0.25 * 0.75 / 20000)
    with pytest.raises(ValueError, match="n"):
        graspm3.surface_samples(cube, 0, 0)
    with pytest.raises(ValueError, match="mesh"):
        graspm3.surface_samples(graspm3.Surface(np.zeros((3, 3)), np.array([[0, 1, 2]])), 5, 0)


def _cube() -> tuple[np.ndarray, np.ndarray]:
    import trimesh

    box = trimesh.creation.box(extents=(1, 1, 1))
    return np.asarray(box.vertices), np.asarray(box.faces)


def test_spawn_min_z_single_and_batch():
    pts = np.array([[0.0, 0.0, -1.0], [0.0, 2.0, 0.0], [1.0, 0.0, 3.0]])
    assert graspm3.spawn_min_z(pts, np.eye(3), 0.1) == pytest.approx(-0.1)
    rx = Rotation.from_euler("x", 90, degrees=True).as_matrix()  # y ↦ z
    both = graspm3.spawn_min_z(pts, np.stack([np.eye(3), rx]), np.array([0.1, 0.5]))
    assert both == pytest.approx([-0.1, 0.5 * min((rx @ p)[2] for p in pts)])
    with pytest.raises(ValueError, match="scale"):
        graspm3.spawn_min_z(pts, np.eye(3), -1.0)
    with pytest.raises(ValueError, match="rotmat"):
        graspm3.spawn_min_z(pts, np.eye(2), 1.0)


# --- paths ---------------------------------------------------------------------------------------------------
def test_paths_follow_the_environment(tmp_path, monkeypatch):
    monkeypatch.setenv("DEXWARP_DATA", str(tmp_path))
    assert paths.data_dir() == tmp_path.resolve()
    assert paths.official_hand_urdf() is None and paths.graspm3_dir() is None
    urdf = tmp_path / "linkerhand_o6" / "right" / "linkerhand_o6_right6d.urdf"
    urdf.parent.mkdir(parents=True)
    urdf.write_text("<robot/>")
    # the label names the file relative to the data folder: it is written into files other machines read
    label = "official URDF ($DEXWARP_DATA/linkerhand_o6/right/linkerhand_o6_right6d.urdf)"
    assert paths.resolve_hand(None) == (urdf.resolve(), label)
    assert paths.locate_hand(label) == str(urdf.resolve())
    mine = tmp_path / "mine.urdf"
    mine.write_text("<robot/>")
    path, label = paths.resolve_hand(mine)
    assert path == mine.resolve() and label.startswith("user URDF (")
    with pytest.raises(FileNotFoundError, match="nope.urdf"):
        paths.resolve_hand(tmp_path / "nope.urdf")
    monkeypatch.setenv("DEXWARP_DATA", str(tmp_path / "typo"))
    with pytest.raises(FileNotFoundError, match="DEXWARP_DATA"):
        paths.data_dir()
    monkeypatch.setenv("DEXWARP_CACHE", str(tmp_path / "c"))
    assert paths.cache_dir() == tmp_path / "c"
    monkeypatch.delenv("DEXWARP_CACHE")
    assert paths.cache_dir() == Path.home() / ".cache" / "dexwarp"


def test_resolve_hand_falls_back_to_the_builtin_hand(tmp_path, monkeypatch):
    empty = tmp_path / "data"
    empty.mkdir()
    assets = tmp_path / "assets"
    monkeypatch.setenv("DEXWARP_DATA", str(empty))
    monkeypatch.setenv("DEXWARP_ASSETS", str(assets.parent))  # a folder without hand/: nothing to fall back on
    with pytest.raises(FileNotFoundError, match="linkerhand_o6_right6d.urdf.*o6_builtin.urdf"):
        paths.resolve_hand(None)
    builtin = tmp_path / "hand" / "o6_builtin.urdf"
    builtin.parent.mkdir()
    builtin.write_text("<robot/>")
    path, label = paths.resolve_hand(None)
    assert path == builtin and label == "built-in hand (assets/hand/o6_builtin.urdf)"


def test_without_data_folder_or_variable_there_is_no_data(tmp_path, monkeypatch):
    # a fresh clone on a machine without ../shared/data: no data, the built-in hand, no error
    monkeypatch.delenv("DEXWARP_DATA", raising=False)
    monkeypatch.setattr(paths, "repo_root", lambda: tmp_path / "clone")
    assert paths.data_dir() is None and paths.graspm3_dir() is None and paths.official_hand_urdf() is None
    assert paths.resolve_ref("$DEXWARP_DATA/graspm3") is None
    path, label = paths.resolve_hand(None)
    assert path == paths.builtin_hand_urdf() and label == "built-in hand (assets/hand/o6_builtin.urdf)"
    monkeypatch.setenv("DEXWARP_DATA", "")  # empty is unset
    assert paths.data_dir() is None
    (tmp_path / "shared" / "data").mkdir(parents=True)  # the default folder beside the checkout, once it exists
    assert paths.data_dir() == (tmp_path / "shared" / "data").resolve()


def test_portable_references_round_trip(tmp_path, monkeypatch):
    data_folder = tmp_path / "data"
    (data_folder / "graspm3").mkdir(parents=True)
    monkeypatch.setenv("DEXWARP_DATA", str(data_folder))
    assert paths.portable(data_folder / "graspm3" / "meshdata") == "$DEXWARP_DATA/graspm3/meshdata"
    assert paths.resolve_ref("$DEXWARP_DATA/graspm3/meshdata") == data_folder.resolve() / "graspm3" / "meshdata"
    assert paths.portable("$DEXWARP_DATA/x") == "$DEXWARP_DATA/x"  # already a reference
    hand = paths.builtin_hand_urdf()
    assert paths.portable(hand) == "assets/hand/o6_builtin.urdf"
    assert paths.resolve_ref("assets/hand/o6_builtin.urdf") == hand
    elsewhere = tmp_path / "mine.urdf"  # outside the assets, the data and the checkout: kept absolute
    assert paths.portable(elsewhere) == str(elsewhere.resolve())
    assert paths.resolve_ref(str(elsewhere)) == elsewhere
    assert (
        paths.portable_label(f"GraspM3 meshdata ({data_folder / 'graspm3'})")
        == "GraspM3 meshdata ($DEXWARP_DATA/graspm3)"
    )
    assert paths.portable_label("scripted side grasp (episode 4)") == "scripted side grasp (episode 4)"
    root = paths.repo_root()
    if root is not None:  # inside the checkout: relative to it
        model = root / "models" / "graspm3-sample" / "model.pt"
        assert paths.portable(model) == "models/graspm3-sample/model.pt"
        assert paths.resolve_ref("models/graspm3-sample/model.pt") == model
        assert (
            paths.portable(root / "assets" / "hand" / "o6_builtin.urdf") == "assets/hand/o6_builtin.urdf"
        )  # via the link


def test_recorded_builtin_hand_is_this_machines_not_another_checkouts(tmp_path):
    # a label an older version wrote with the absolute path of another checkout, whose file exists here
    other = tmp_path / "other_checkout" / "assets" / "hand" / "o6_builtin.urdf"
    other.parent.mkdir(parents=True)
    other.write_text("<robot/>")
    assert paths.locate_hand(f"built-in hand ({other})") == str(paths.builtin_hand_urdf())
    assert paths.locate_hand("built-in hand (assets/hand/o6_builtin.urdf)") == str(paths.builtin_hand_urdf())
    assert paths.locate_hand(f"user URDF ({other})") == str(other)  # a user's file is taken as recorded
    assert paths.locate_encoder("assets/encoder/pointnet_encoder.pt") == paths.builtin_encoder()


def _strings(value):
    if isinstance(value, dict):
        for v in value.values():
            yield from _strings(v)
    elif isinstance(value, (list, tuple)):
        for v in value:
            yield from _strings(v)
    elif isinstance(value, str):
        yield value


# An absolute path in a string: at its start, after a space, parenthesis, quote, "=" or ":".
_ABSOLUTE = re.compile(r"""(?:^|[\s('"=:])(/[\w.-]+/[\w./-]*)""")


def test_committed_records_hold_no_absolute_paths():
    # Demos, encoder records, models, reports and logs ship with the project: an absolute path there is the
    # machine that wrote them (and a clone beside that checkout would load its files).
    root = paths.repo_root()
    if root is None:
        pytest.skip("installed package: no checkout")
    import torch

    assert _ABSOLUTE.search("hand (/home/me/hand.urdf)") and not _ABSOLUTE.search("assets/hand/x.urdf, 3/4")
    files = sorted(
        {
            *(root / "assets").rglob("*.json"),
            *(root / "models").rglob("*.json"),
            *(root / "models").rglob("*.log"),
            *(root / "models").rglob("*.toml"),
            *(root / "models").rglob("*.pt"),
            paths.builtin_encoder(),
        }
    )
    assert any(f.name == "builtin_demo.json" for f in files) and any(f.name == "model.pt" for f in files)
    for f in files:
        if f.suffix == ".pt":
            texts = list(_strings(torch.load(f, map_location="cpu", weights_only=True)))
        elif f.suffix == ".json":
            texts = list(_strings(json.loads(f.read_text())))
        else:
            texts = f.read_text().splitlines()
        found = [m.group(1) for t in texts for m in [_ABSOLUTE.search(t)] if m]
        assert not found, f"{f.relative_to(root)} records absolute paths: {found[:3]}"
        assert not any(str(root) in t for t in texts), f"{f.relative_to(root)} names this checkout"


def test_repo_paths_in_a_checkout():
    root = paths.repo_root()
    if root is None:
        pytest.skip("installed package: no checkout")
    assert (root / "pyproject.toml").is_file()
    # <repo>/assets links to the package's own assets/, which wheels ship.
    assert (root / "assets").resolve() == paths.assets_dir().resolve() == root / "python" / "dexwarp_rs" / "assets"
    assert paths.builtin_hand_urdf().resolve() == (root / "assets" / "hand" / "o6_builtin.urdf").resolve()


def test_object_seed_is_per_name():
    assert objects.object_seed(0, "a") == objects.object_seed(0, "a")
    assert len({objects.object_seed(0, "a"), objects.object_seed(1, "a"), objects.object_seed(0, "b")}) == 3


def test_assets_dir_searches_upward_for_a_dexwarp_assets_folder(tmp_path, monkeypatch):
    monkeypatch.delenv("DEXWARP_ASSETS", raising=False)
    package = tmp_path / "site" / "lib" / "dexwarp_rs"
    package.mkdir(parents=True)
    (tmp_path / "assets").mkdir()  # an unrelated assets/ folder is not taken
    monkeypatch.setattr(paths, "_PACKAGE_DIR", package)
    with pytest.raises(FileNotFoundError, match=re.escape(str(tmp_path / "assets")) + ".*DEXWARP_ASSETS"):
        paths.assets_dir()
    (tmp_path / "assets" / "objects").mkdir()
    assert paths.assets_dir() == tmp_path / "assets"
    assert paths.repo_root() is None  # no pyproject.toml above: an installed package
    (package / "assets" / "hand").mkdir(parents=True)  # a wheel's layout: the package's own copy comes first
    assert paths.assets_dir() == package / "assets"
    monkeypatch.setenv("DEXWARP_ASSETS", str(tmp_path / "missing"))
    with pytest.raises(FileNotFoundError, match="DEXWARP_ASSETS"):
        paths.assets_dir()
