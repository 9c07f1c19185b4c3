"""One-step PPO (method.md §5), written to be checked line by line against the equations.

Horizon one: every episode is a single decision, so the return is the reward r, there is no GAE and
no bootstrap, and the advantage is

    A = r − V_old(o),   Â = (A − mean(A)) / (std(A) + ε_A)      (mean and unbiased std over the *global* batch)

The loss of a minibatch of m episodes, under the current parameters θ, is

    ρ    = π_θ(a | o) / π_old(a | o) = exp(log π_θ − log π_old)
    L_π  = mean( max(−Â ρ, −Â clip(ρ, 1 − ε, 1 + ε)) )                ε = 0.2
    L_V  = mean( (r − V_θ(o))² )
    L    = L_π + c_v L_V                                              c_v = 2

followed by a gradient-norm clip at 1.0 and an Adam step. `epochs` passes over the batch, each in
`minibatches` minibatches of a fresh random permutation. There is no entropy bonus and no value
clipping: the method has neither.

KL and learning rate. After every epoch, KL(π_old ‖ π_θ) is averaged over the whole global batch:
"analytic" (default) is the exact KL of the diagonal Gaussians over ã, which equals the KL of the
squashed policies because tanh is a bijection; "k3" is the sample estimator mean((ρ − 1) − log ρ)
(Schulman, cleanrl's approx_kl). Both are reported; `PPOConfig.kl_estimator` picks the one that
drives the controller: lr ← max(lr / 1.5, lr_min) when KL > 2·target, lr ← min(lr · 1.5, lr_max) when
KL < target / 2 (target 0.016, bounds [1e−5, 1e−2]).

Non-finite values: a minibatch whose loss or gradient norm is NaN/inf is skipped (no step) with a
warning, and counted in the metrics (`nonfinite_skips`).

Distributed (torch.distributed initialised; gloo on CPU, nccl on GPUs): each rank holds a shard of the
episodes (rank r owns global indices [offset_r, offset_r + n_r), in rank order). The advantage mean and
std, the gradients and the KL statistic are all-reduced, and every rank draws the same global
permutation from a generator seeded identically, taking the members of each minibatch it owns. A rank
sums its members' loss terms and divides by the *global* minibatch size m, so the summed gradients
equal the gradient of the full minibatch mean: N ranks perform exactly the update of one rank holding
all episodes (to floating-point summation order).
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, fields

import torch
import torch.distributed as dist

from ..core.config import PPOConfig
from .policy import ActionSample, WarpPolicy

__all__ = ["RolloutBatch", "PPO", "adapt_lr", "gaussian_kl", "standardise_advantages", "world"]

log = logging.getLogger(__name__)


# ------------------------------------------------------------------------------------------------
# The rollout buffer
# ------------------------------------------------------------------------------------------------
@dataclass
class RolloutBatch:
    """One iteration's episodes on this rank (row i = episode i)."""

    pose: torch.Tensor  # (N, 14) palm and object poses after warm-up
    embedding: torch.Tensor  # (N, E) frozen encoder output
    pre_tanh: torch.Tensor  # (N, 12) ã, stored instead of a = tanh(ã) to avoid atanh
    log_prob: torch.Tensor  # (N,) log π_old(a | o)
    value: torch.Tensor  # (N,) V_old(o)
    mean: torch.Tensor  # (N, 12) μ_old(o)
    log_std: torch.Tensor  # (N, 12) log σ_old
    reward: torch.Tensor  # (N,) r ∈ {0, 1}

    @classmethod
    def from_sample(
        cls, pose: torch.Tensor, embedding: torch.Tensor, sample: ActionSample, reward: torch.Tensor
    ) -> RolloutBatch:
        return cls(pose, embedding, sample.pre_tanh, sample.log_prob, sample.value, sample.mean, sample.log_std, reward)

    def __len__(self) -> int:
        return int(self.reward.shape[0])

    def validate(self) -> None:
        n = len(self)
        for f in fields(self):
            t = getattr(self, f.name)
            if not isinstance(t, torch.Tensor) or t.shape[0] != n:
                raise ValueError(f"batch.{f.name}: expected a tensor with {n} rows, got {getattr(t, 'shape', type(t))}")
        if not torch.isfinite(self.reward).all():
            raise ValueError("batch.reward: contains non-finite values")

    def select(self, idx: torch.Tensor) -> RolloutBatch:
        return RolloutBatch(*(getattr(self, f.name)[idx] for f in fields(self)))


# ------------------------------------------------------------------------------------------------
# Pieces of the update, each a function of its inputs
# ------------------------------------------------------------------------------------------------
def world() -> tuple[int, int]:
    """(rank, world size); (0, 1) when torch.distributed is not initialised."""
    if dist.is_available() and dist.is_initialized():
        return dist.get_rank(), dist.get_world_size()
    return 0, 1


def _all_reduce_sum(t: torch.Tensor) -> torch.Tensor:
    if world()[1] > 1:
        dist.all_reduce(t, op=dist.ReduceOp.SUM)
    return t


def standardise_advantages(adv: torch.Tensor, eps: float) -> tuple[torch.Tensor, float, float]:
    """(Â, mean, std): A standardised by the mean and unbiased std of the global batch (all ranks)."""
    n_local = torch.tensor(float(adv.numel()), dtype=torch.float64, device=adv.device)
    stats = torch.stack([adv.double().sum(), n_local])
    total, n = _all_reduce_sum(stats).tolist()
    mean = total / n
    sq = _all_reduce_sum((adv.double() - mean).pow(2).sum()).item()  # two passes: no cancellation
    std = math.sqrt(sq / max(n - 1.0, 1.0))
    return ((adv.double() - mean) / (std + eps)).to(adv.dtype), mean, std


def gaussian_kl(
    mean_old: torch.Tensor, log_std_old: torch.Tensor, mean_new: torch.Tensor, log_std_new: torch.Tensor
) -> torch.Tensor:
    """KL(N(μ_old, σ_old²) ‖ N(μ_new, σ_new²)) of diagonal Gaussians, summed over the last axis."""
    var_old = torch.exp(2.0 * log_std_old)
    var_new = torch.exp(2.0 * log_std_new)
    return (log_std_new - log_std_old + (var_old + (mean_old - mean_new) ** 2) / (2.0 * var_new) - 0.5).sum(-1)


def adapt_lr(lr: float, kl: float, cfg: PPOConfig) -> float:
    """The KL-adaptive learning rate of §5 (an unchanged lr when the KL is not finite)."""
    if not math.isfinite(kl):
        return lr
    if kl > 2.0 * cfg.kl_target:
        return max(lr / cfg.lr_factor, cfg.lr_min)
    if kl < 0.5 * cfg.kl_target:
        return min(lr * cfg.lr_factor, cfg.lr_max)
    return lr


# ------------------------------------------------------------------------------------------------
# The algorithm
# ------------------------------------------------------------------------------------------------
class PPO:
    def __init__(self, policy: WarpPolicy, cfg: PPOConfig, seed: int = 0):
        cfg.validate()
        self.policy = policy
        self.cfg = cfg
        self.params = [p for p in policy.parameters() if p.requires_grad]
        self.lr = cfg.lr_init
        # The fused kernel is several times faster on CPU for these 5M-parameter MLPs (same algorithm).
        self.optimizer = torch.optim.Adam(self.params, lr=self.lr, eps=cfg.adam_eps, fused=True)
        # Minibatch permutations: the same seed on every rank, so all ranks form the same minibatches.
        self.generator = torch.Generator().manual_seed(seed)
        self.updates = 0
        self.nonfinite_skips = 0
        self.epoch_kls: list[float] = []  # the controller's KL after each epoch of the last update
        if world()[1] > 1:  # every rank starts from rank 0's parameters
            for p in policy.parameters():
                dist.broadcast(p.data, src=0)

    # -- state -----------------------------------------------------------------------------------
    def state_dict(self) -> dict:
        return {
            "optimizer": self.optimizer.state_dict(),
            "lr": self.lr,
            "generator": self.generator.get_state(),
            "updates": self.updates,
            "nonfinite_skips": self.nonfinite_skips,
        }

    def load_state_dict(self, state: dict) -> None:
        self.optimizer.load_state_dict(state["optimizer"])
        self.set_lr(float(state["lr"]))
        self.generator.set_state(state["generator"])
        self.updates = int(state["updates"])
        self.nonfinite_skips = int(state["nonfinite_skips"])

    def set_lr(self, lr: float) -> None:
        self.lr = lr
        for group in self.optimizer.param_groups:
            group["lr"] = lr

    # -- one minibatch ---------------------------------------------------------------------------
    def minibatch_loss(
        self, mb: RolloutBatch, adv: torch.Tensor, global_size: int
    ) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        """This rank's share of the loss of a minibatch of `global_size` episodes, and its statistic sums.

        `mb` holds this rank's members of the minibatch, `adv` their standardised advantages Â.
        Summed over ranks, the returned loss is L = L_π + c_v·L_V of the whole minibatch.
        """
        cfg = self.cfg
        log_prob, value, mean, log_std = self.policy.evaluate(mb.pose, mb.embedding, mb.pre_tanh)
        log_ratio = log_prob - mb.log_prob
        ratio = torch.exp(log_ratio)
        surrogate = torch.max(-adv * ratio, -adv * torch.clamp(ratio, 1.0 - cfg.clip_eps, 1.0 + cfg.clip_eps))
        value_error = (mb.reward - value) ** 2
        loss = (surrogate.sum() + cfg.value_coef * value_error.sum()) / global_size
        with torch.no_grad():
            sums = {
                "policy_loss": surrogate.sum(),
                "value_loss": value_error.sum(),
                "clip_fraction": ((ratio - 1.0).abs() > cfg.clip_eps).sum().to(loss.dtype),
            }
        return loss, sums

    def _step(self, loss: torch.Tensor) -> tuple[str, float]:
        """Backward, all-reduce, clip, Adam step. Returns ("" or what was non-finite, pre-clip grad norm)."""
        bad = torch.tensor([0.0 if torch.isfinite(loss).item() else 1.0], dtype=torch.float64, device=loss.device)
        if _all_reduce_sum(bad).item() > 0:  # every rank skips together
            return "loss", float("nan")
        self.optimizer.zero_grad(set_to_none=False)
        loss.backward()
        if world()[1] > 1:
            grads = [p.grad if p.grad is not None else torch.zeros_like(p) for p in self.params]
            flat = torch.cat([g.reshape(-1) for g in grads])
            dist.all_reduce(flat, op=dist.ReduceOp.SUM)
            offset = 0
            for p in self.params:
                n = p.numel()
                p.grad = flat[offset : offset + n].view_as(p).clone()
                offset += n
        grad_norm = float(torch.nn.utils.clip_grad_norm_(self.params, self.cfg.max_grad_norm, foreach=True))
        if not math.isfinite(grad_norm):  # identical on every rank: the gradients were all-reduced
            self.optimizer.zero_grad(set_to_none=False)
            return "gradient norm", grad_norm
        self.optimizer.step()
        return "", grad_norm

    # -- the KL between the rollout policy and the current one, over the global batch -----------------
    @torch.no_grad()
    def batch_kl(self, batch: RolloutBatch, n_global: int) -> tuple[float, float]:
        """(analytic KL, k3 estimate) of KL(π_old ‖ π_θ), averaged over all ranks' episodes."""
        log_prob, _, mean, log_std = self.policy.evaluate(batch.pose, batch.embedding, batch.pre_tanh)
        analytic = gaussian_kl(batch.mean, batch.log_std, mean, log_std).double().sum()
        log_ratio = (log_prob - batch.log_prob).double()
        k3 = (torch.exp(log_ratio) - 1.0 - log_ratio).sum()
        sums = _all_reduce_sum(torch.stack([analytic, k3]))
        return (sums[0] / n_global).item(), (sums[1] / n_global).item()

    # -- one PPO update ------------------------------------------------------------------------------
    def update(self, batch: RolloutBatch) -> dict[str, float]:
        batch.validate()
        cfg = self.cfg
        rank, world_size = world()
        n_local = len(batch)
        sizes = torch.tensor([n_local], dtype=torch.int64, device=batch.reward.device)
        if world_size > 1:
            gathered = [torch.zeros_like(sizes) for _ in range(world_size)]
            dist.all_gather(gathered, sizes)
            sizes_all = [int(s.item()) for s in gathered]
        else:
            sizes_all = [n_local]
        n_global = sum(sizes_all)
        if n_global < cfg.minibatches:
            raise ValueError(f"batch: {n_global} episodes cannot form {cfg.minibatches} minibatches")
        offset = sum(sizes_all[:rank])

        # Â = standardised (r − V_old(o)) over the global batch.
        adv, adv_mean, adv_std = standardise_advantages(batch.reward - batch.value, cfg.adv_eps)

        lr_before = self.lr
        totals = {"policy_loss": 0.0, "value_loss": 0.0, "clip_fraction": 0.0}
        grad_norms: list[float] = []
        steps = skips = minibatch_count = 0
        kl = kl_k3 = kl_analytic_last = float("nan")
        self.epoch_kls = []
        for _epoch in range(cfg.epochs):
            perm = torch.randperm(n_global, generator=self.generator)
            for mb_global in torch.tensor_split(perm, cfg.minibatches):
                m = int(mb_global.numel())
                mine = mb_global[(mb_global >= offset) & (mb_global < offset + n_local)] - offset
                loss, sums = self.minibatch_loss(batch.select(mine), adv[mine], m)
                reduced = _all_reduce_sum(torch.stack([sums[k].double() for k in totals]))
                for k, v in zip(totals, reduced.tolist()):
                    totals[k] += v / m
                minibatch_count += 1
                nonfinite, grad_norm = self._step(loss)
                if not nonfinite:
                    steps += 1
                    grad_norms.append(grad_norm)
                else:
                    skips += 1
                    log.warning("PPO update %d: non-finite %s, minibatch skipped (no step)", self.updates, nonfinite)
            kl_analytic, kl_k3 = self.batch_kl(batch, n_global)
            kl = kl_analytic if cfg.kl_estimator == "analytic" else kl_k3
            self.epoch_kls.append(kl)
            if cfg.adaptive_lr:
                self.set_lr(adapt_lr(self.lr, kl, cfg))
            kl_analytic_last = kl_analytic
        self.updates += 1
        self.nonfinite_skips += skips
        return {
            "policy_loss": totals["policy_loss"] / minibatch_count,
            "value_loss": totals["value_loss"] / minibatch_count,
            "clip_fraction": totals["clip_fraction"] / minibatch_count,
            "kl": kl,
            "kl_analytic": kl_analytic_last,
            "kl_k3": kl_k3,
            "grad_norm": sum(grad_norms) / len(grad_norms) if grad_norms else float("nan"),
            "lr_before": lr_before,
            "lr": self.lr,
            "adv_mean": adv_mean,
            "adv_std": adv_std,
            "sigma_mean": float(torch.exp(self.policy.log_std.detach()).mean()),
            "steps": float(steps),
            "nonfinite_skips": float(skips),
            "nonfinite_skips_total": float(self.nonfinite_skips),
            "episodes": float(n_global),
        }
