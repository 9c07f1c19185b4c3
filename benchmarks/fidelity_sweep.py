"""Fidelity sweep: per task-config override, how the engine's replays agree with Isaac Gym's labels.

Replays every `stride`-th Isaac-labelled GraspM3 trajectory (canonicalised like Isaac's filter) for each config
and prints the per-trajectory agreement, the share of Isaac's known successes reproduced and the success rate.

    python benchmarks/fidelity_sweep.py '[{}, {"solver": {"substeps": 8}}]' --stride 3
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

from dexwarp_rs import data, engine, objects, paths, replay


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("configs", help="JSON list of task-config overrides (merged over the profile's defaults)")
    ap.add_argument("--profile", default="challenge", choices=("physical", "challenge"))
    ap.add_argument("--stride", type=int, default=1, help="use every STRIDE-th labelled trajectory")
    ap.add_argument("--hand", default=None)
    args = ap.parse_args()
    g3 = paths.graspm3_dir()
    if g3 is None:
        raise SystemExit("no GraspM3 data: set $DEXWARP_DATA")
    labels = data.load_labels(g3 / "isaac_replay_labels.json")
    names = data.list_objects(g3 / "trajectories")
    for override in json.loads(args.configs):
        cfg = {"profile": args.profile, **override}
        eng, hand = engine.make_engine(args.hand, cfg)
        objs = objects.from_graspm3(g3 / "meshdata", names)
        ids = dict(zip(objs.names, objs.register(eng)))
        rs = replay.build(g3 / "trajectories", names, ids, args.profile, 0.02, 20.0)
        lab = [labels.get(n, int(b)) for n, b in zip(rs.names, rs.traj_index)]
        sel = np.array([i for i, x in enumerate(lab) if x is not None and x.label in ("success", "failure")])
        sel = sel[:: args.stride]
        batch = {k: v[sel] for k, v in rs.batch.as_dict().items()}
        t0 = time.perf_counter()
        res = eng.rollout(batch)
        conf = replay.confusion(res["success"].astype(bool), [lab[i].label for i in sel])
        print(f"{json.dumps(override)}: n={conf['labelled']} agreement={conf['agreement']:.3f} "
              f"isaac_successes_reproduced={conf['isaac_successes_reproduced']:.3f} "
              f"success={conf['dexwarp_success_rate_on_labelled']:.3f} "
              f"diverged={int(np.sum(res['status'] != 0))} ({time.perf_counter() - t0:.0f} s)", flush=True)


if __name__ == "__main__":
    main()
