"""How stable per-episode outcomes are: each engine against itself under benign numerical changes, and each
against the other engine.

Grasp outcomes hang on details (which finger touches first, a wedge that holds or slips), so even one engine
changes some episodes' success when only its solver numerics change. This measures that floor, to read the
cross-check's agreement against: the first N episodes of ``dexwarp crosscheck`` (same scenario, same order) run
in dexwarp under its defaults and under each override, and in MuJoCo under the cross-check's model, with its
time step halved (1/1440 s) and with 3× the noslip sweeps. Printed, for every variant: its success rate and its
per-episode success agreement with the dexwarp default and with the MuJoCo default.

    python benchmarks/sensitivity.py --episodes 360 --profile physical
"""

from __future__ import annotations

import argparse
import json
import sys

import numpy as np

# numerics only: the same simulated times (the halved physics step keeps the 1 s warm-up and the 20 Hz control)
DEFAULT_OVERRIDES = (
    '[{"solver": {"pgs_iterations": 48}}, {"solver": {"substeps": 3}}, '
    '{"timing": {"physics_dt": 0.004166666666666667, "steps_per_control": 12, '
    '"steps_before_object": 4, "warmup_steps": 240}}]'
)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--episodes", type=int, default=120, help="the first N cross-check episodes (default 120)")
    ap.add_argument("--profile", choices=("physical", "challenge"), default="physical")
    ap.add_argument(
        "--overrides",
        default=DEFAULT_OVERRIDES,
        help="JSON list of dexwarp task-config overrides (default: 2 × 48 sweeps, 3 × 32, the physics "
        "step halved to 1/240 s)",
    )
    args = ap.parse_args(argv)
    from tqdm import tqdm

    from dexwarp_rs.fidelity import crosscheck, mjepisode, mjmodel

    overrides = json.loads(args.overrides)
    sc = crosscheck.make_scenario(max_episodes=args.episodes, profile=args.profile)
    print(f"{len(sc.episodes)} episodes: {sc.source}; hand: {sc.hand_label}; profile {args.profile}", flush=True)

    def dexwarp(override: dict) -> np.ndarray:
        eng, ids = sc.engine_variant(override)
        res = eng.rollout(crosscheck.episode_batch(sc.episodes, ids))
        return res["success"].astype(bool) & (res["status"] == 0)

    def mujoco(name: str, timestep_divisor: int = 1, noslip: int = mjmodel.NOSLIP_ITERATIONS) -> np.ndarray:
        out = []
        for e in tqdm(sc.episodes, desc=f"MuJoCo, {name}", unit="episode", file=sys.stderr):
            scene = sc.mujoco_scene(e, noslip_iterations=noslip)
            scene.model.opt.timestep /= timestep_divisor
            r = mjepisode.run_scene(scene, sc.objects, e)
            out.append(bool(r["success"]) and r["status"] == 0)
        return np.array(out)

    base_dw = dexwarp({})
    base_mj = mujoco("the cross-check's model")

    def line(name: str, ok: np.ndarray) -> None:
        print(
            f"{name}: success {ok.mean():.3f}, agreement with dexwarp's default {np.mean(ok == base_dw):.3f}, "
            f"with MuJoCo's default {np.mean(ok == base_mj):.3f}",
            flush=True,
        )

    line("dexwarp, defaults", base_dw)
    for override in overrides:
        line(f"dexwarp {json.dumps(override)}", dexwarp(override))
    line("MuJoCo, the cross-check's model", base_mj)
    line("MuJoCo, time step halved (1/1440 s)", mujoco("1/1440 s", timestep_divisor=2))
    line(
        f"MuJoCo, noslip iterations {3 * mjmodel.NOSLIP_ITERATIONS}",
        mujoco("3x noslip", noslip=3 * mjmodel.NOSLIP_ITERATIONS),
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
