"""2 gloo ranks, each holding a shard of the episodes, perform the update of 1 rank holding them all (method.md §5)."""

import os

import pytest
import torch
import torch.distributed as dist
import torch.multiprocessing as mp

from dexwarp_rs.core.config import PolicyConfig, PPOConfig
from dexwarp_rs.learn.policy import WarpPolicy
from dexwarp_rs.learn.ppo import PPO, RolloutBatch

SMALL = PolicyConfig(hidden_sizes=(32, 16), projection_dim=4)
EMB = 6
N_EPISODES = 45
SHARD_0 = 26  # uneven shards: rank 0 holds episodes 0..25, rank 1 holds 26..44
CFG = PPOConfig(epochs=3, minibatches=4, lr_init=3e-3)
UPDATES = 2


def _episodes(update: int, policy: WarpPolicy) -> RolloutBatch:
    """The same global batch on every process: inputs and noise from a fixed seed, rollout by `policy`."""
    g = torch.Generator().manual_seed(1000 + update)
    pose = torch.randn(N_EPISODES, 14, generator=g)
    emb = torch.randn(N_EPISODES, EMB, generator=g)
    sample = policy.act(pose, emb, generator=g)
    reward = (sample.action[:, 0] > 0.1).to(pose.dtype)  # a synthetic reward defined here
    return RolloutBatch.from_sample(pose, emb, sample, reward)


def _run(rank_slice: slice | None, torch_seed: int) -> tuple[dict, list[dict], float]:
    torch.set_default_dtype(torch.float64)
    torch.manual_seed(torch_seed)  # rank 1 starts from other weights: PPO must broadcast rank 0's
    policy = WarpPolicy(SMALL, EMB)
    ppo = PPO(policy, CFG, seed=5)
    metrics = []
    for u in range(UPDATES):
        batch = _episodes(u, policy)
        if rank_slice is not None:
            batch = batch.select(torch.arange(N_EPISODES)[rank_slice])
        metrics.append(ppo.update(batch))
    return {k: v.detach().clone() for k, v in policy.state_dict().items()}, metrics, ppo.lr


def _worker(rank: int, init_file: str, out_dir: str) -> None:
    torch.set_num_threads(1)
    dist.init_process_group("gloo", init_method=f"file://{init_file}", rank=rank, world_size=2)
    try:
        shard = slice(0, SHARD_0) if rank == 0 else slice(SHARD_0, N_EPISODES)
        state, metrics, lr = _run(shard, torch_seed=rank)
        torch.save({"state": state, "metrics": metrics, "lr": lr}, os.path.join(out_dir, f"rank{rank}.pt"))
    finally:
        dist.destroy_process_group()


def test_two_ranks_equal_one_rank(tmp_path):
    mp.spawn(_worker, args=(str(tmp_path / "init"), str(tmp_path)), nprocs=2, join=True)
    ranks = [torch.load(tmp_path / f"rank{r}.pt", weights_only=False) for r in range(2)]

    torch.set_num_threads(1)
    old = torch.get_default_dtype()
    try:
        state, metrics, lr = _run(None, torch_seed=0)
    finally:
        torch.set_default_dtype(old)

    for r in ranks:
        assert r["lr"] == pytest.approx(lr, rel=1e-12)
        for key, value in state.items():
            torch.testing.assert_close(
                r["state"][key], value, rtol=1e-9, atol=1e-11, msg=lambda m, key=key: f"{key}: {m}"
            )
        for got, want in zip(r["metrics"], metrics):
            for key in (
                "policy_loss",
                "value_loss",
                "kl",
                "kl_k3",
                "grad_norm",
                "adv_mean",
                "adv_std",
                "clip_fraction",
                "episodes",
            ):
                assert got[key] == pytest.approx(want[key], rel=1e-8, abs=1e-12), key
    # the update did move the parameters, so the equality is not trivially that of the initial weights
    torch.manual_seed(0)
    torch.set_default_dtype(torch.float64)
    try:
        init = WarpPolicy(SMALL, EMB).state_dict()
    finally:
        torch.set_default_dtype(old)
    assert not torch.allclose(init["actor.0.weight"], state["actor.0.weight"])
