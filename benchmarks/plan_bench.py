"""Throughput of ``dexwarp_rs.warp_plans``: plans per second for batches of random actions, 1 thread vs all
cores, on a real GraspM3 demo (or a synthetic one of the same shape when the data folder is absent).

    python benchmarks/plan_bench.py --sizes 1000 10000 100000 --repeats 3

Each (size, threads) cell reports the best of ``--repeats`` runs; the last line is the all-cores / 1-thread
ratio at the largest size.
"""

from __future__ import annotations

import argparse
import glob
import os
import time
from pathlib import Path

import numpy as np

import dexwarp_rs as dw

REPO = Path(__file__).resolve().parents[1]
DATA = Path(os.environ.get("DEXWARP_DATA", str(REPO / ".." / "shared" / "data")))
WRIST_OFFSET = np.array([0.0, 0.0, 0.6025])  # c = root 0.6 + wrist z offset 0.0025 (task-spec §4)
LIFT_ONSET = 34  # GraspM3 (task-spec §7.2)


def load_demo() -> tuple[np.ndarray, np.ndarray, str]:
    """(trajectory (70, 12) float32 incl. the reset frame 0, object position, description)."""
    files = sorted(glob.glob(str(DATA / "graspm3" / "trajectories" / "*.npy")))
    if files:
        traj = np.load(files[0], allow_pickle=True).item()["grasp_seqs"][0]
        return traj, np.array([0.0, 0.0, 0.66]), f"GraspM3 {Path(files[0]).stem}[0]"
    t = np.arange(70)
    traj = np.zeros((70, 12), np.float32)
    traj[:, 1] = 0.2 * (1 - np.minimum(t, 34) / 34)
    traj[:, 2] = 0.1 + np.maximum(t - 34, 0) * 0.0084
    traj[:, 6:] = np.clip((t[:, None] - 25) / 6, 0, 1) * 0.8
    return traj, np.array([0.0, 0.0, 0.66]), "synthetic (data folder absent)"


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[1_000, 10_000, 100_000], help="batch sizes N")
    parser.add_argument("--repeats", type=int, default=3, help="runs per cell; the best is reported")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)

    traj, o0, what = load_demo()
    demo, reset = traj[1:], traj[0]
    cores = os.cpu_count() or 1
    print(f"demo: {what}; cores: {cores}")
    rng = np.random.default_rng(args.seed)
    rates: dict[tuple[int, int | None], float] = {}
    for n in args.sizes:
        actions = rng.uniform(-1, 1, (n, 12))
        objects = o0 + np.column_stack([rng.uniform(-0.05, 0.05, (n, 2)), np.zeros(n)])
        resets = np.repeat(reset[None].astype(np.float64), n, axis=0)
        for threads in (1, None):
            best = np.inf
            for _ in range(args.repeats):
                start = time.perf_counter()
                plans, lengths = dw.warp_plans(
                    demo, o0, LIFT_ONSET, WRIST_OFFSET, actions, objects, resets, num_threads=threads
                )
                best = min(best, time.perf_counter() - start)
            rates[(n, threads)] = n / best
            label = "1 thread " if threads == 1 else f"{cores} cores"
            print(
                f"N={n:>7}  {label}: {n / best:>12,.0f} plans/s  ({best * 1e3:8.1f} ms; L_max={plans.shape[1]}, "
                f"mean L={lengths.mean():.1f})"
            )
        del plans
    n = args.sizes[-1]
    print(f"speed-up all cores / 1 thread at N={n}: {rates[(n, None)] / rates[(n, 1)]:.2f}x")


if __name__ == "__main__":
    main()
