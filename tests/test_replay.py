"""dexwarp_rs.fidelity.replay: the states file of ``dexwarp replay --save-states`` (layout and applied targets against
Isaac's ``isaac_success_states.npz``), the label report, the object and episode selections, and the hand forward
kinematics against the engine's own palm trace and Isaac's recorded contacts.

Tests that read the reference data are skipped with the reason printed without it, and fail under
DEXWARP_REQUIRE_DATA=1 (``_support.skip_without_data``)."""

from __future__ import annotations

import json

import numpy as np
import pytest
from scipy.stats import spearmanr

from _support import skip_without_data
from dexwarp_rs import cli
from dexwarp_rs.core import engine as engine_mod
from dexwarp_rs.core import paths
from dexwarp_rs.data import graspm3, objects
from dexwarp_rs.fidelity import grasp_stats, replay

E2E_OBJECT = "sem-Battery-3f16a24e0f77a392f7aa33a9774f16af"  # Isaac: success, success, failure, failure first


def graspm3_root():
    g3 = paths.graspm3_dir()
    if g3 is None:
        skip_without_data("GraspM3 sample not found (set $DEXWARP_DATA or provide ../shared/data)")
    return g3


def fake_labels(entries: dict[tuple[str, int], str]) -> graspm3.ReplayLabels:
    return graspm3.ReplayLabels(
        {}, tuple(graspm3.ReplayLabel(o, b, lbl, None, None, None, None, None) for (o, b), lbl in entries.items())
    )


def fake_set(names: list[str], traj: list[int], length: int = 3) -> replay.ReplaySet:
    n = len(names)
    seqs = np.zeros((n, length + 1, 12))
    seqs[:, :, 0] = np.arange(n)[:, None]  # tells the episodes apart
    batch = engine_mod.Batch.replay(
        np.zeros(n, dtype=np.int64), seqs, np.ones(n), np.tile(np.eye(3), (n, 1, 1)), 0.02, 20.0
    )
    return replay.ReplaySet(names, np.array(traj), batch, np.linspace(0, 1, n))


# --- applied targets and layout ----------------------------------------------------------------------------------
def test_layout_and_targets_are_read_from_the_engine_config():
    eng, _ = engine_mod.make_engine(None, {"scene": {"wrist_z_offset": 0.01}, "hand": {"wrist_target_limit": 0.5}})
    hand, cfg = eng.describe_hand(), eng.task_config()
    layout = replay.hand_layout(hand, cfg)
    for a, j in enumerate(layout["target_dof"]):
        assert hand["joints"][j]["command"] == {"action": a}
    for j, src, ratio in zip(layout["coupled_dof"], layout["coupled_src_dof"], layout["coupled_ratio"]):
        assert hand["joints"][j]["command"]["coupled"] == src
        assert hand["joints"][j]["command"]["ratio"] == pytest.approx(ratio)
    assert float(layout["wrist_z_offset"]) == pytest.approx(0.01)
    reset = np.zeros((1, 12))
    plans = np.zeros((1, 4, 12))
    plans[0, :, 0] = [0.1, 0.7, -0.9, 0.2]  # x: the last three beyond the ±0.5 wrist limit or inside it
    plans[0, :, 8] = [-0.3, 0.4, 9.0, 1.0]  # index_mcp: clamped to its joint limits
    target = replay.applied_targets(layout, reset, plans, np.array([3]), frames=6)
    j8 = hand["joints"][layout["target_dof"][8]]
    assert target.shape == (1, 6, 12)
    assert np.allclose(target[0, :4, 0], [0.0, 0.1, 0.5, -0.5])
    assert np.allclose(target[0, :4, 2], 0.01)  # the wrist z offset of the config, on every frame
    assert np.allclose(target[0, 1:4, 8], [j8["lower"], 0.4, j8["upper"]])
    assert np.all(np.isnan(target[0, 4:]))  # past the plan's length (3 frames) and the trace's end


# --- selections --------------------------------------------------------------------------------------------------
def test_stride_takes_every_nth_labelled_episode():
    names = ["a"] * 5 + ["b"] * 5
    rs = fake_set(names, list(range(5)) * 2)
    labels = fake_labels(
        {
            ("a", 0): "success",
            ("a", 2): "failure",
            ("a", 3): "unknown",
            ("b", 1): "failure",
            ("b", 2): "success",
            ("b", 4): "failure",
        }
    )
    sub = replay.select_episodes(rs, labels, 2)
    # labelled in order: a0, a2, b1, b2, b4 → every 2nd: a0, b1, b4
    assert list(zip(sub.names, sub.traj_index.tolist())) == [("a", 0), ("b", 1), ("b", 4)]
    assert sub.batch.reset_command[:, 0].tolist() == [0.0, 6.0, 9.0]
    assert sub.canon_phi.tolist() == pytest.approx(rs.canon_phi[[0, 6, 9]].tolist())
    assert replay.select_episodes(rs, None, 4).traj_index.tolist() == [0, 4, 3]
    with pytest.raises(ValueError, match="--stride"):
        replay.select_episodes(rs, None, 0)


def test_half_selects_from_the_whole_folder():
    all_names = [f"o{i:02d}" for i in range(60)]
    a, b = grasp_stats.object_half(all_names)
    names, half = replay.select_objects(all_names, None, "A", 0)
    assert names == a and half == a
    # a requested subset keeps only its members of the half, the half itself does not change
    names, half = replay.select_objects(all_names, [a[0], b[0], a[1]], "A", 0)
    assert names == [a[0], a[1]] and half == a
    assert replay.select_objects(all_names, None, "all", 0) == (all_names, None)
    with pytest.raises(SystemExit, match="half B"):
        replay.select_objects(all_names, [a[0]], "B", 0)


def test_cli_parses_the_new_options():
    args = cli.build_parser("replay").parse_args(
        [
            "replay",
            "--half",
            "B",
            "--half-seed",
            "3",
            "--stride",
            "3",
            "--save-states",
            "s.npz",
            "--isaac-states",
            "i.npz",
            "--no-failure-features",
        ]
    )
    assert (args.half, args.half_seed, args.stride, args.save_states, args.isaac_states, args.no_failure_features) == (
        "B",
        3,
        3,
        "s.npz",
        "i.npz",
        True,
    )


# --- label report ------------------------------------------------------------------------------------------------
def test_label_report_bins_and_per_object_correlation():
    rng = np.random.default_rng(0)
    objs = [f"o{i}" for i in range(6)]
    names = [o for o in objs for _ in range(6)]
    traj = [b for _ in objs for b in range(6)]
    isaac = rng.random(36) < np.repeat(np.linspace(0.1, 0.9, 6), 6)
    ours = rng.random(36) < 0.6
    entries = {(n, b): ("success" if s else "failure") for n, b, s in zip(names, traj, isaac)}
    entries[(names[0], traj[0])] = "unknown"  # not labelled: left out everywhere
    rs = fake_set(names, traj)
    lift = np.where(ours, 0.3, 0.0) + rng.random(36) * 0.01
    res = {"success": ours, "final_lift": lift, "max_lift": lift + 0.01}
    shares = dict(zip(objs, [0.1, 0.1, 0.3, 0.5, 0.69, 0.7]))
    rep = replay.label_report(rs, res, fake_labels(entries), shares)
    known = np.arange(36) != 0
    assert rep["labelled"] == 35
    assert rep["success_recall"] == pytest.approx(ours[known & isaac].mean())
    assert rep["failure_recall"] == pytest.approx((~ours[known & ~isaac]).mean())
    bins = {b["piece0_area_share"]: b for b in rep["by_piece0_area_share"]}
    assert [bins[k]["objects"] for k in replay.SHARE_BINS] == [2, 1, 2, 1]
    m = known & np.isin(names, ["o3", "o4"])
    assert bins["0.45-0.7"]["isaac_success_rate"] == pytest.approx(isaac[m].mean())
    assert bins["0.45-0.7"]["dexwarp_success_rate"] == pytest.approx(ours[m].mean())
    # per-object rates: o0 has 5 labels left (>= 5 counts), every object enters
    n_arr = np.array(names)
    ri = [isaac[known & (n_arr == o)].mean() for o in objs]
    ro = [ours[known & (n_arr == o)].mean() for o in objs]
    sp = rep["per_object_spearman"]
    assert sp["objects"] == 6 and sp["rho"] == pytest.approx(spearmanr(ro, ri).statistic)
    assert rep["auc"]["final_lift"] == pytest.approx(grasp_stats.auc(lift[known], isaac[known]))


# --- piece areas -------------------------------------------------------------------------------------------------
def test_piece0_area_share_matches_the_mesh_areas():
    import trimesh

    g3 = graspm3_root()
    for name in ("sem-Battery-3f16a24e0f77a392f7aa33a9774f16af", "sem-ToiletPaper-f7cd7da83f3e045d3321831d2245cf06"):
        md = graspm3.load_meshdata(g3 / "meshdata", name)
        areas = [trimesh.load(f, force="mesh").area for f in md.piece_files]
        assert replay.piece0_area_share(md.pieces) == pytest.approx(areas[0] / sum(areas), rel=1e-6)


# --- forward kinematics ------------------------------------------------------------------------------------------
def test_hand_fk_matches_the_engine_palm_trace():
    eng, _ = engine_mod.make_engine(None, {"profile": "challenge"})
    objs = objects.builtin(["bottle"])
    (oid,) = objs.register(eng)
    rng = np.random.default_rng(1)
    reset = np.zeros(12)
    reset[1], reset[2] = 0.15, 0.15
    plan = np.tile(reset, (4, 1))
    plan[:, 3:6] += rng.normal(0, 0.3, (4, 3))  # the wrist turns
    plan[:, 6:] = rng.uniform(0, 0.5, (4, 6))
    batch = engine_mod.Batch(
        object_id=[oid],
        scale=[0.08],
        rotation=np.eye(3)[None],
        reset_command=reset[None],
        plans=plan[None],
        lengths=[4],
        mass=[0.02],
        friction=[20.0],
    )
    res = eng.rollout(batch.as_dict(), record=np.ones(1, dtype=bool))
    hand = eng.describe_hand()
    pos, rot = grasp_stats.hand_fk(hand, res["trace_joint_pos"][0])
    base = [ln["name"] for ln in hand["links"]].index("rh_hand_base_link")
    palm = res["trace_palm_pose"][0]
    assert np.abs(pos[:, base] - palm[:, :3]).max() < 1e-6
    assert np.abs(rot[:, base] - grasp_stats.quat_xyzw_to_matrix(palm[:, 3:])).max() < 1e-6


def test_distal_links_touch_the_object_in_isaac_grasps():
    """isaac-failure-features.md checks its FK on Isaac's successes: at frame 33 the distal links sit within
    ≈ 2 mm of the object's surface. The same with this FK, the engine's hull points and the CoACD pieces."""
    g3 = graspm3_root()
    eng, label = engine_mod.make_engine(None, {"profile": "challenge"})
    if "official" not in label:
        skip_without_data("official O6 URDF not found")
    hand = eng.describe_hand()
    z = np.load(g3 / "isaac_success_states.npz")
    names = sorted(set(z["object"].tolist()))[::9]
    objs = objects.from_graspm3(g3 / "meshdata", names)
    samples = grasp_stats.link_sample_points(hand)
    link_names = [ln["name"] for ln in hand["links"]]
    depths = []
    for i in np.flatnonzero(np.isin(z["object"], names)):
        traj = graspm3.load_trajectories(g3 / "trajectories" / f"{z['object'][i]}.npy")
        b = int(z["traj_index"][i])
        k = objs.index(str(z["object"][i]))
        planes = grasp_stats.piece_planes(objs.pieces[k])
        r_obj = grasp_stats.quat_xyzw_to_matrix(z["obj_quat"][i, 33])
        lp, lr = grasp_stats.hand_fk(hand, z["dof_pos"][i, 33].astype(float))
        for f in grasp_stats.FINGERS:
            li = link_names.index(f"rh_{f}_distal")
            local = (samples[li] @ lr[li].T + lp[li] - z["obj_pos"][i, 33]) @ r_obj
            # outside every piece the depth is −(distance to the nearest facet plane): a lower bound of the gap
            d = grasp_stats.piece_depths(local, planes, float(traj.obj_scale[b]))
            depths.append(np.max(d[np.isfinite(d)]) if np.isfinite(d).any() else -np.inf)
    depths = np.array(depths)
    assert len(depths) >= 50
    assert abs(np.median(depths)) < 0.003
    assert np.mean(np.abs(depths) < 0.01) > 0.7


# --- end to end --------------------------------------------------------------------------------------------------
def test_replay_saves_states_in_isaacs_layout_and_reports_the_comparison(tmp_path):
    g3 = graspm3_root()
    isaac_path = g3 / "isaac_success_states.npz"
    states_path, json_path = tmp_path / "states.npz", tmp_path / "r.json"
    rc = cli.main(
        [
            "replay",
            "--profile",
            "challenge",
            "--objects",
            E2E_OBJECT,
            "--max-per-object",
            "4",
            "--labels",
            str(g3 / "isaac_replay_labels.json"),
            "--traces",
            str(g3 / "isaac_success_traces.json"),
            "--save-states",
            str(states_path),
            "--json",
            str(json_path),
            "--no-progress",
        ]
    )
    assert rc == 0
    report = json.loads(json_path.read_text())
    ours = grasp_stats.load_states(states_path)
    isaac = grasp_stats.load_states(isaac_path)
    n = len(report["episodes"])
    assert n == 4 and ours["dof_pos"].shape == (4, 70, 17) and ours["target"].shape == (4, 70, 12)
    assert ours["obj_pos"].shape == (4, 70, 3) and ours["obj_quat"].shape == (4, 70, 4)
    for key in (
        "dof_names",
        "target_names",
        "target_dof",
        "coupled_dof",
        "coupled_src_dof",
        "dof_lower",
        "dof_upper",
        "hand_root_pos",
    ):
        assert np.array_equal(ours[key], isaac[key]), key
    assert ours["coupled_ratio"] == pytest.approx(isaac["coupled_ratio"])
    assert float(ours["wrist_z_offset"]) == pytest.approx(float(isaac["wrist_z_offset"]))
    assert ours["object"].dtype.kind == isaac["object"].dtype.kind == "U"
    for key in ("traj_index", "canon_phi"):
        assert ours[key].dtype == isaac[key].dtype, key
    with np.load(states_path) as raw, np.load(isaac_path) as ref:  # as stored (load_states gives float64)
        for key in ("dof_pos", "target", "obj_pos", "obj_quat"):
            assert raw[key].dtype == ref[key].dtype, key
    assert [e["success"] for e in report["episodes"]] == ours["success"].tolist()
    labels = graspm3.load_labels(g3 / "isaac_replay_labels.json")
    assert ours["label"].tolist() == [labels.get(E2E_OBJECT, int(b)).label for b in ours["traj_index"]]

    # Isaac's successes here: the same applied targets (commands + wrist z offset), the same canonical angle
    pairs = [(E2E_OBJECT, int(b)) for b, lbl in zip(ours["traj_index"], ours["label"]) if lbl == "success"]
    assert len(pairs) == 2
    mine, theirs = grasp_stats.select_pairs(ours, pairs), grasp_stats.select_pairs(isaac, pairs)
    assert len(theirs["object"]) == 2
    assert np.abs(mine["target"] - theirs["target"]).max() < 1e-6
    assert mine["canon_phi"] == pytest.approx(theirs["canon_phi"], abs=1e-6)
    assert np.abs(mine["dof_pos"][:, 0, :6] - theirs["dof_pos"][:, 0, :6]).max() < 0.01  # after the warm-up

    # the report's statistics are grasp_stats of these files
    gs_rep = report["grasp_stats"]
    assert gs_rep["pairs"] == 2
    assert json.dumps(gs_rep["dexwarp"]) == json.dumps(grasp_stats.grasp_stats(mine))
    assert json.dumps(gs_rep["isaac"]) == json.dumps(grasp_stats.grasp_stats(theirs))
    apart = grasp_stats.object_in_hand_difference(mine, theirs)
    vs = gs_rep["object_in_hand_34_vs_isaac"]
    assert vs["episodes"] == 2
    assert vs["position_mm"] == pytest.approx(np.median(apart["position_mm"]))
    assert vs["angle_deg"] == pytest.approx(np.median(apart["angle_deg"]))
    lab = report["labels"]
    succ = np.array([e["success"] for e in report["episodes"]])
    isaac_ok = np.array([e["isaac_label"] == "success" for e in report["episodes"]])
    assert lab["success_recall"] == pytest.approx(succ[isaac_ok].mean())
    assert lab["failure_recall"] == pytest.approx((~succ[~isaac_ok]).mean())
    fs = report["failure_subsets"]
    assert fs["all"]["n"] == 4 and fs["all"]["isaac_success_rate"] == pytest.approx(0.5)
    assert all(0 <= v["n"] <= 4 for v in fs.values())


def test_first_piece_share_reproduces_the_documented_isaac_correlates():
    """isaac-physx.md §4: Isaac's success by first-piece surface share, 31 % below 0.2 (24 objects), 27 % at
    0.2–0.45, 50 % at >= 0.7 (13 objects), Spearman +0.29 over the 58 objects with >= 5 labels. (Its 35 % at
    0.45–0.7 is 39 % here: 46 of 118; the other figures agree.)"""
    g3 = graspm3_root()
    labels = graspm3.load_labels(g3 / "isaac_replay_labels.json")
    names = graspm3.list_objects(g3 / "trajectories")
    shares = {n: replay.piece0_area_share(graspm3.load_meshdata(g3 / "meshdata", n).pieces) for n in names}
    ep = [
        (r.object, r.traj_index, r.label)
        for r in labels.records
        if r.label in ("success", "failure") and r.object in shares
    ]
    rs = fake_set([o for o, _, _ in ep], [b for _, b, _ in ep])
    res = {"success": np.zeros(len(ep), dtype=bool), "final_lift": np.zeros(len(ep)), "max_lift": np.zeros(len(ep))}
    rep = replay.label_report(rs, res, labels, shares)
    bins = {b["piece0_area_share"]: b for b in rep["by_piece0_area_share"]}
    assert bins["<0.2"]["objects"] == 24 and bins[">=0.7"]["objects"] == 12  # 13 with the one unlabelled object
    assert sum(shares[n] >= 0.7 for n in names) == 13
    assert [round(bins[k]["isaac_success_rate"], 2) for k in ("<0.2", "0.2-0.45", ">=0.7")] == [0.31, 0.27, 0.5]
    # the per-object correlation, Isaac's rates against the share (the report's own Spearman is engine vs Isaac)
    objs = [n for n in names if len([1 for o, _, _ in ep if o == n]) >= 5]
    rate = [np.mean([lbl == "success" for o, _, lbl in ep if o == n]) for n in objs]
    assert len(objs) == 58
    assert round(grasp_stats.spearman(np.array([shares[n] for n in objs]), np.array(rate)), 2) == 0.29
