"""Helpers shared by the tests (not a test module)."""

from pathlib import Path

import numpy as np


def write_test_demo(path: Path) -> Path:
    """A demo file for plumbing tests: a scripted side grasp of the built-in bottle (episode 0), with o₀ from
    the engine's warm-up. Not verified to lift (the shipped demo is `dexwarp pick-demo`'s job); training and
    evaluation only need a well-formed demo here."""
    from dexwarp_rs.core import engine as engine_mod
    from dexwarp_rs.data import demo as demo_mod
    from dexwarp_rs.data import objects, scripted, shapes

    objs = objects.builtin(["bottle"])
    eps = shapes.load_builtin_episodes("bottle")
    seq = scripted.candidate(
        eps.reset_command[0],
        objs.surface_points[0],
        float(eps.obj_scale[0]),
        eps.obj_rotmat[0],
        scripted.DEFAULT_GRID[0],
    )
    engine, label = engine_mod.make_engine(None, {"profile": "physical"})
    (oid,) = objs.register(engine)
    obs = engine.observe(
        {
            "object_id": np.array([oid]),
            "scale": eps.obj_scale[:1],
            "rotation": eps.obj_rotmat[:1],
            "reset_command": seq[None, 0],
            "mass": np.array([0.02]),
            "friction": np.array([20.0]),
        }
    )
    d = demo_mod.Demo(
        actions=seq[1:],
        reset_command=seq[0],
        object_pos=obs["obj_pose0"][0, :3],
        lift_onset=scripted.LIFT_START,
        wrist_offset=scripted.WRIST_OFFSET.copy(),
        object="bottle",
        hand=label,
        profile="physical",
        source="test fixture",
    )
    return d.save(path)


def skip_without_data(reason: str) -> None:
    """Skip a test that needs the reference data, printing why; under ``DEXWARP_REQUIRE_DATA=1`` (CI, which
    has the data) fail instead, so a missing folder cannot pass silently."""
    import os

    import pytest

    if os.environ.get("DEXWARP_REQUIRE_DATA") == "1":
        pytest.fail(reason)
    print("SKIP:", reason)
    pytest.skip(reason)


def need_data(rel: str, what: str) -> Path:
    """``<data>/<rel>`` of the reference-data folder (``paths.data_dir()``), or skip the test saying what to set
    (fail under ``DEXWARP_REQUIRE_DATA=1``, see ``skip_without_data``)."""
    from dexwarp_rs.core import paths

    data = paths.data_dir()
    path = None if data is None else data / rel
    if path is None or not path.exists():
        where = f"{path} does not exist" if path is not None else "no reference-data folder"
        skip_without_data(
            f"needs {what} ({where}): set DEXWARP_DATA to the reference-data folder "
            "(default ../shared/data beside the checkout)"
        )
    return path


def absolute_paths(record, roots: tuple[str, ...]) -> list[str]:
    """Every string of a nested record that names a file by an absolute path of this machine."""
    if isinstance(record, dict):
        return [s for k, v in record.items() for s in absolute_paths(k, roots) + absolute_paths(v, roots)]
    if isinstance(record, (list, tuple)):
        return [s for v in record for s in absolute_paths(v, roots)]
    if isinstance(record, str):
        return [record] if record.startswith("/") or "(/" in record or any(r in record for r in roots) else []
    return []
