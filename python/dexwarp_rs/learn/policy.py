"""The warp policy: separate actor and critic MLPs over (poses, projected frozen embedding), tanh-squashed Gaussian.

§4 of the method. Observation, taken once after the reset warm-up: palm pose (7) and object pose (7)
(position + quaternion xyzw, ``episodes.pose_observation``) and the frozen PointNet embedding of the object
cloud; a trainable linear map projects the embedding to z ∈ R¹²⁸. Actor and critic are separate MLPs
[1024, 1024, 512, 512] with ELU and orthogonal initialisation (gains as cleanrl: √2 hidden, 0.01 actor head, 1.0
critic head). Each network has its own projection by default (`PolicyConfig.shared_projection`), so the two
share no parameter and the value loss cannot shape the actor's input features.

Action distribution: ã ~ N(μ(o), diag σ²) with a learned, state-independent log σ (σ₀ = 0.8), a = tanh(ã),
  log π(a | o) = Σᵢ [log N(ãᵢ; μᵢ, σᵢ) − log(1 − tanh(ãᵢ)² + ε)],
the change of variables through tanh (dã/da = 1 / (1 − a²)), with ε keeping the log finite where tanh
saturates. The rollout stores ã, not a, so log π is never evaluated through atanh (unstable near ±1);
since the Jacobian term depends on ã only, it cancels in the PPO ratio π_new / π_old. Evaluation uses
the mean action tanh(μ).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
from torch import nn

from ..core.config import ACTION_DIM, POSE_OBS_DIM, PolicyConfig

__all__ = ["WarpPolicy", "ActionSample", "tanh_gaussian_log_prob", "orthogonal_linear"]

_ACTIVATIONS = {"elu": nn.ELU, "relu": nn.ReLU, "tanh": nn.Tanh}


def orthogonal_linear(n_in: int, n_out: int, gain: float) -> nn.Linear:
    """A linear layer with orthogonal weights scaled by `gain` and zero bias (cleanrl's layer_init)."""
    layer = nn.Linear(n_in, n_out)
    nn.init.orthogonal_(layer.weight, gain)
    nn.init.zeros_(layer.bias)
    return layer


def _mlp(
    n_in: int, hidden: tuple[int, ...], n_out: int, activation: str, hidden_gain: float, head_gain: float
) -> nn.Sequential:
    layers: list[nn.Module] = []
    width = n_in
    for h in hidden:
        layers += [orthogonal_linear(width, h, hidden_gain), _ACTIVATIONS[activation]()]
        width = h
    layers.append(orthogonal_linear(width, n_out, head_gain))
    return nn.Sequential(*layers)


def tanh_gaussian_log_prob(
    pre_tanh: torch.Tensor, mean: torch.Tensor, log_std: torch.Tensor, eps: float
) -> torch.Tensor:
    """log π(a) of a = tanh(ã), ã ~ N(mean, diag exp(log_std)²), summed over the last axis."""
    var = torch.exp(2.0 * log_std)
    gauss = -((pre_tanh - mean) ** 2) / (2.0 * var) - log_std - 0.5 * math.log(2.0 * math.pi)
    jacobian = torch.log(1.0 - torch.tanh(pre_tanh) ** 2 + eps)
    return (gauss - jacobian).sum(-1)


@dataclass
class ActionSample:
    """One draw per episode; everything PPO needs from the rollout policy."""

    pre_tanh: torch.Tensor  # (N, 12) ã
    action: torch.Tensor  # (N, 12) tanh(ã) ∈ [−1, 1]
    log_prob: torch.Tensor  # (N,) log π_old(a | o)
    value: torch.Tensor  # (N,) V_old(o)
    mean: torch.Tensor  # (N, 12) μ_old(o)
    log_std: torch.Tensor  # (N, 12) log σ_old


class WarpPolicy(nn.Module):
    def __init__(
        self, cfg: PolicyConfig, embedding_dim: int, pose_dim: int = POSE_OBS_DIM, action_dim: int = ACTION_DIM
    ):
        super().__init__()
        cfg.validate()
        self.cfg = cfg
        self.embedding_dim = embedding_dim
        self.pose_dim = pose_dim
        self.action_dim = action_dim
        n_in = pose_dim + cfg.projection_dim
        self.actor_projection = orthogonal_linear(embedding_dim, cfg.projection_dim, cfg.projection_gain)
        self.critic_projection = (
            None if cfg.shared_projection else orthogonal_linear(embedding_dim, cfg.projection_dim, cfg.projection_gain)
        )
        self.actor = _mlp(n_in, cfg.hidden_sizes, action_dim, cfg.activation, cfg.hidden_gain, cfg.actor_head_gain)
        self.critic = _mlp(n_in, cfg.hidden_sizes, 1, cfg.activation, cfg.hidden_gain, cfg.critic_head_gain)
        self.log_std = nn.Parameter(torch.full((action_dim,), math.log(cfg.init_sigma)))
        if cfg.sigma_final > 0.0:  # scheduled, not trained: PPO leaves parameters without grad out
            self.log_std.requires_grad_(False)

    def scheduled_sigma(self, iteration: int) -> float | None:
        """σ for the batch of `iteration` (iterations done so far) under policy.sigma_final, None when σ is
        learned: log σ falls linearly from log init_sigma to log sigma_final over sigma_decay_iterations."""
        cfg = self.cfg
        if cfg.sigma_final <= 0.0:
            return None
        frac = min(max(iteration, 0), cfg.sigma_decay_iterations) / cfg.sigma_decay_iterations
        return math.exp((1.0 - frac) * math.log(cfg.init_sigma) + frac * math.log(cfg.sigma_final))

    @torch.no_grad()
    def set_sigma(self, sigma: float) -> None:
        """Set every action dimension's σ (the scheduled σ; a learned one is left to the optimiser)."""
        self.log_std.fill_(math.log(sigma))

    # -- the two networks ------------------------------------------------------------------------
    def _check(self, pose: torch.Tensor, embedding: torch.Tensor) -> None:
        if pose.ndim != 2 or pose.shape[1] != self.pose_dim:
            raise ValueError(f"pose: expected shape (N, {self.pose_dim}), got {tuple(pose.shape)}")
        if embedding.ndim != 2 or embedding.shape[1] != self.embedding_dim or embedding.shape[0] != pose.shape[0]:
            raise ValueError(
                f"embedding: expected shape ({pose.shape[0]}, {self.embedding_dim}), got {tuple(embedding.shape)}"
            )

    def actor_mean(self, pose: torch.Tensor, embedding: torch.Tensor) -> torch.Tensor:
        self._check(pose, embedding)
        return self.actor(torch.cat([pose, self.actor_projection(embedding)], dim=-1))

    def value(self, pose: torch.Tensor, embedding: torch.Tensor) -> torch.Tensor:
        self._check(pose, embedding)
        proj = self.actor_projection if self.critic_projection is None else self.critic_projection
        return self.critic(torch.cat([pose, proj(embedding)], dim=-1)).squeeze(-1)

    # -- acting ----------------------------------------------------------------------------------
    @torch.no_grad()
    def act(
        self, pose: torch.Tensor, embedding: torch.Tensor, generator: torch.Generator | None = None
    ) -> ActionSample:
        mean = self.actor_mean(pose, embedding)
        log_std = self.log_std.expand_as(mean)
        # Drawn on the CPU generator and moved: the same noise whichever device the networks are on.
        noise = torch.randn(mean.shape, generator=generator, dtype=mean.dtype).to(mean.device)
        pre_tanh = mean + torch.exp(log_std) * noise
        return ActionSample(
            pre_tanh=pre_tanh,
            action=torch.tanh(pre_tanh),
            log_prob=tanh_gaussian_log_prob(pre_tanh, mean, log_std, self.cfg.tanh_eps),
            value=self.value(pose, embedding),
            mean=mean,
            log_std=log_std.clone(),
        )

    @torch.no_grad()
    def mean_action(self, pose: torch.Tensor, embedding: torch.Tensor) -> torch.Tensor:
        """The deterministic evaluation action tanh(μ(o)) (§4)."""
        return torch.tanh(self.actor_mean(pose, embedding))

    def evaluate(
        self, pose: torch.Tensor, embedding: torch.Tensor, pre_tanh: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        """(log π(tanh ã | o), V(o), μ(o), log σ) under the current parameters, with gradients."""
        mean = self.actor_mean(pose, embedding)
        log_std = self.log_std.expand_as(mean)
        return (
            tanh_gaussian_log_prob(pre_tanh, mean, log_std, self.cfg.tanh_eps),
            self.value(pose, embedding),
            mean,
            log_std,
        )
