"""One-step PPO (method.md §5) against hand computations, the lr controller, NaN skips, and learning."""

import io
import logging
import math

import numpy as np
import pytest
import torch
from scipy import stats

from dexwarp_rs.core.config import PolicyConfig, PPOConfig
from dexwarp_rs.learn.policy import WarpPolicy
from dexwarp_rs.learn.ppo import PPO, RolloutBatch, adapt_lr, gaussian_kl, standardise_advantages

torch.set_num_threads(1)

SMALL = PolicyConfig(hidden_sizes=(16, 8), projection_dim=4)
EMB = 5


def _rollout(pol: WarpPolicy, n: int, seed: int, reward_fn=None) -> RolloutBatch:
    g = torch.Generator().manual_seed(seed)
    pose = torch.randn(n, 14, generator=g, dtype=torch.get_default_dtype())
    emb = torch.randn(n, EMB, generator=g, dtype=torch.get_default_dtype())
    sample = pol.act(pose, emb, generator=g)
    if reward_fn is None:
        reward = (torch.rand(n, generator=g) < 0.4).to(pose.dtype)
    else:
        reward = reward_fn(sample.action).to(pose.dtype)
    return RolloutBatch.from_sample(pose, emb, sample, reward)


def _numpy_forward(seq: torch.nn.Sequential, x: np.ndarray) -> np.ndarray:
    """The MLP by hand: Linear = x Wᵀ + b, ELU(x) = x if x > 0 else eᕽ − 1."""
    for m in seq:
        if isinstance(m, torch.nn.Linear):
            x = x @ m.weight.detach().double().numpy().T + m.bias.detach().double().numpy()
        elif isinstance(m, torch.nn.ELU):
            x = np.where(x > 0, x, np.expm1(x))
        else:
            raise AssertionError(type(m))
    return x


def _hand_loss(pol: WarpPolicy, b: RolloutBatch, clip_eps: float, c_v: float) -> tuple[float, float, float]:
    """(L, L_π, L_V) of method.md §5 for the whole batch, in numpy from the policy's weights."""
    pose, emb = b.pose.double().numpy(), b.embedding.double().numpy()

    def proj(layer):
        return emb @ layer.weight.detach().double().numpy().T + layer.bias.detach().double().numpy()

    mu = _numpy_forward(pol.actor, np.concatenate([pose, proj(pol.actor_projection)], 1))
    v = _numpy_forward(pol.critic, np.concatenate([pose, proj(pol.critic_projection)], 1))[:, 0]
    sigma = np.exp(pol.log_std.detach().double().numpy())
    pre = b.pre_tanh.double().numpy()
    eps = pol.cfg.tanh_eps
    logp = (stats.norm.logpdf(pre, mu, sigma) - np.log(1 - np.tanh(pre) ** 2 + eps)).sum(1)
    ratio = np.exp(logp - b.log_prob.double().numpy())
    r = b.reward.double().numpy()
    adv = r - b.value.double().numpy()
    adv = (adv - adv.mean()) / (adv.std(ddof=1) + 1e-8)
    l_pi = np.mean(np.maximum(-adv * ratio, -adv * np.clip(ratio, 1 - clip_eps, 1 + clip_eps)))
    l_v = np.mean((r - v) ** 2)
    return l_pi + c_v * l_v, l_pi, l_v


def _perturb(pol: WarpPolicy, seed: int, scale: float) -> None:
    g = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        for p in pol.parameters():
            p.add_(scale * torch.randn(p.shape, generator=g, dtype=p.dtype))


@pytest.fixture(autouse=True)
def _float64():
    old = torch.get_default_dtype()
    torch.set_default_dtype(torch.float64)
    yield
    torch.set_default_dtype(old)


def test_loss_equals_hand_computation():
    torch.manual_seed(0)
    pol = WarpPolicy(SMALL, EMB)
    batch = _rollout(pol, 40, seed=1)
    _perturb(pol, seed=2, scale=0.05)  # θ ≠ θ_old: ratios away from 1, some clipped
    ppo = PPO(pol, PPOConfig())
    adv, _, _ = standardise_advantages(batch.reward - batch.value, 1e-8)
    loss, sums = ppo.minibatch_loss(batch, adv, len(batch))
    want, want_pi, want_v = _hand_loss(pol, batch, 0.2, 2.0)
    assert loss.item() == pytest.approx(want, rel=1e-10)
    assert sums["policy_loss"].item() / len(batch) == pytest.approx(want_pi, rel=1e-10)
    assert sums["value_loss"].item() / len(batch) == pytest.approx(want_v, rel=1e-10)
    assert 0 < sums["clip_fraction"].item() < len(batch)  # the clip is exercised


def test_first_update_reports_the_hand_loss():
    """One epoch of one minibatch: the reported losses are those of the rollout parameters."""
    torch.manual_seed(4)
    pol = WarpPolicy(SMALL, EMB)
    batch = _rollout(pol, 32, seed=5)
    want, want_pi, want_v = _hand_loss(pol, batch, 0.2, 2.0)
    m = PPO(pol, PPOConfig(epochs=1, minibatches=1)).update(batch)
    assert m["policy_loss"] == pytest.approx(want_pi, rel=1e-10)
    assert m["value_loss"] == pytest.approx(want_v, rel=1e-10)
    assert want == pytest.approx(want_pi + 2.0 * want_v)
    assert m["clip_fraction"] == 0.0  # ρ = 1 before the first step
    assert m["steps"] == 1.0 and m["nonfinite_skips"] == 0.0


def test_advantage_standardisation():
    a = torch.tensor([0.0, 1.0, 1.0, 0.5, -2.0, 3.0])
    z, mean, std = standardise_advantages(a, 1e-8)
    assert mean == pytest.approx(a.numpy().mean())
    assert std == pytest.approx(a.numpy().std(ddof=1))
    np.testing.assert_allclose(z.numpy(), (a.numpy() - a.numpy().mean()) / (a.numpy().std(ddof=1) + 1e-8))
    assert z.mean().item() == pytest.approx(0.0, abs=1e-12)
    assert z.std().item() == pytest.approx(1.0, rel=1e-6)
    # constant advantages (every episode the same outcome, V exact): Â = 0, not NaN
    z, _, std = standardise_advantages(torch.full((4,), 0.7), 1e-8)
    assert std == pytest.approx(0.0, abs=1e-12) and torch.all(z.abs() < 1e-6)


@pytest.mark.parametrize(
    "kl, lr, want",
    [
        (2 * 0.016 * (1 + 1e-9), 3e-4, 3e-4 / 1.5),  # just above 2× target: divide
        (2 * 0.016, 3e-4, 3e-4),  # exactly 2× target: keep
        (0.016, 3e-4, 3e-4),  # in band: keep
        (0.008, 3e-4, 3e-4),  # exactly target / 2: keep
        (0.008 * (1 - 1e-9), 3e-4, 3e-4 * 1.5),  # just below target / 2: multiply
        (1.0, 1.2e-5, 1e-5),  # lower bound
        (1.0, 1e-5, 1e-5),
        (0.0, 8e-3, 1e-2),  # upper bound
        (0.0, 1e-2, 1e-2),
        (float("nan"), 3e-4, 3e-4),  # no information: keep
    ],
)
def test_lr_controller_thresholds_and_bounds(kl, lr, want):
    assert adapt_lr(lr, kl, PPOConfig()) == pytest.approx(want, rel=1e-12)


def test_update_runs_the_controller_on_the_batch_kl():
    torch.manual_seed(6)
    pol = WarpPolicy(SMALL, EMB)
    batch = _rollout(pol, 64, seed=7)
    # a huge step makes the KL explode: the rate falls, by the controller applied after each epoch
    cfg = PPOConfig(lr_init=1e-2, epochs=4, minibatches=2)
    ppo = PPO(pol, cfg)
    m = ppo.update(batch)
    assert len(ppo.epoch_kls) == 4 and m["kl"] == ppo.epoch_kls[-1] == m["kl_analytic"]
    lr = 1e-2
    for kl in ppo.epoch_kls:
        lr = adapt_lr(lr, kl, cfg)
    assert m["lr"] == lr
    assert m["kl"] > 2 * 0.016 and m["lr"] <= 1e-2 / 1.5
    # a tiny step leaves it far below target / 2: the rate rises by 1.5 per epoch
    pol2 = WarpPolicy(SMALL, EMB)
    ppo2 = PPO(pol2, PPOConfig(lr_init=1e-5, epochs=2, minibatches=2))
    m2 = ppo2.update(_rollout(pol2, 64, seed=8))
    assert m2["kl"] < 0.008 and m2["lr"] == pytest.approx(1e-5 * 1.5**2)


def test_batch_kl_estimators():
    """The analytic KL equals torch.distributions' KL; k3 agrees with it on a large sample."""
    torch.manual_seed(9)
    pol = WarpPolicy(SMALL, EMB)
    batch = _rollout(pol, 20000, seed=10)
    _perturb(pol, seed=11, scale=0.02)
    with torch.no_grad():
        pol.log_std.add_(0.1)
    ppo = PPO(pol, PPOConfig())
    analytic, k3 = ppo.batch_kl(batch, len(batch))
    _, _, mean, log_std = pol.evaluate(batch.pose, batch.embedding, batch.pre_tanh)
    old = torch.distributions.Normal(batch.mean, batch.log_std.exp())
    new = torch.distributions.Normal(mean, log_std.exp())
    want = torch.distributions.kl_divergence(old, new).sum(-1).mean().item()
    assert analytic == pytest.approx(want, rel=1e-9)
    assert k3 == pytest.approx(analytic, rel=0.1)
    assert gaussian_kl(batch.mean, batch.log_std, batch.mean, batch.log_std).abs().max() < 1e-12


def test_nonfinite_loss_skips_the_update(caplog):
    torch.manual_seed(12)
    pol = WarpPolicy(SMALL, EMB)
    batch = _rollout(pol, 16, seed=13)
    batch.log_prob[3] = float("nan")  # poisons every minibatch containing episode 3
    before = [p.detach().clone() for p in pol.parameters()]
    ppo = PPO(pol, PPOConfig(epochs=1, minibatches=1, adaptive_lr=False))
    with caplog.at_level(logging.WARNING, logger="dexwarp_rs.learn.ppo"):
        m = ppo.update(batch)
    assert m["nonfinite_skips"] == 1.0 and m["steps"] == 0.0 and m["nonfinite_skips_total"] == 1.0
    assert "non-finite loss" in caplog.text
    for b, p in zip(before, pol.parameters()):
        assert torch.equal(b, p)
    # with two minibatches only the poisoned one is skipped
    m = PPO(pol, PPOConfig(epochs=1, minibatches=2, adaptive_lr=False)).update(batch)
    assert m["nonfinite_skips"] == 1.0 and m["steps"] == 1.0


def test_gradient_norm_is_clipped():
    torch.manual_seed(14)
    pol = WarpPolicy(SMALL, EMB)
    batch = _rollout(pol, 32, seed=15)
    ppo = PPO(pol, PPOConfig(max_grad_norm=1e-3))
    adv, _, _ = standardise_advantages(batch.reward - batch.value, 1e-8)
    loss, _ = ppo.minibatch_loss(batch, adv, len(batch))
    nonfinite, pre_norm = ppo._step(loss)
    assert nonfinite == "" and pre_norm > 1e-3
    post = torch.sqrt(sum((p.grad**2).sum() for p in ppo.params)).item()
    assert post == pytest.approx(1e-3, rel=1e-5)


def test_bad_batch_is_rejected():
    pol = WarpPolicy(SMALL, EMB)
    batch = _rollout(pol, 8, seed=16)
    batch.reward = batch.reward[:5]
    with pytest.raises(ValueError, match="batch.pose"):
        PPO(pol, PPOConfig()).update(batch)
    batch = _rollout(pol, 8, seed=16)
    batch.reward[0] = float("inf")
    with pytest.raises(ValueError, match="batch.reward"):
        PPO(pol, PPOConfig()).update(batch)
    with pytest.raises(ValueError, match="minibatches"):
        PPO(pol, PPOConfig(minibatches=9)).update(_rollout(pol, 8, seed=16))


def test_state_dict_round_trip_continues_identically():
    torch.manual_seed(17)
    pol_a = WarpPolicy(SMALL, EMB)
    pol_b = WarpPolicy(SMALL, EMB)
    pol_b.load_state_dict(pol_a.state_dict())
    ppo_a = PPO(pol_a, PPOConfig(epochs=2, minibatches=3), seed=3)
    ppo_a.update(_rollout(pol_a, 30, seed=18))
    ppo_b = PPO(pol_b, PPOConfig(epochs=2, minibatches=3), seed=99)
    pol_b.load_state_dict(pol_a.state_dict())
    buf = io.BytesIO()  # through bytes, as a checkpoint file would: no tensor shared with ppo_a
    torch.save(ppo_a.state_dict(), buf)
    buf.seek(0)
    ppo_b.load_state_dict(torch.load(buf, weights_only=False))
    assert ppo_b.lr == ppo_a.lr
    batch = _rollout(pol_a, 30, seed=19)
    ma, mb = ppo_a.update(batch), ppo_b.update(batch)
    assert ma == mb
    for pa, pb in zip(pol_a.parameters(), pol_b.parameters()):
        assert torch.equal(pa, pb)


def test_learns_a_synthetic_bandit():
    """Reward 1 when the action is near a fixed target: the mean action moves to it and success rises."""
    torch.manual_seed(20)
    target = torch.tensor([0.5, -0.4, 0.3] + [0.0] * 9)

    def reward(a):
        return ((a - target).abs()[:, :3].max(dim=1).values < 0.3).double()

    pol = WarpPolicy(PolicyConfig(hidden_sizes=(64, 64), projection_dim=8), EMB)
    ppo = PPO(pol, PPOConfig(epochs=4, minibatches=2), seed=0)
    pose, emb = torch.randn(256, 14), torch.randn(256, EMB)
    assert reward(pol.mean_action(pose, emb)).mean().item() == 0.0  # tanh(μ) ≈ 0 is 0.5 away from the target
    sigma0 = torch.exp(pol.log_std).mean().item()
    for it in range(40):
        m = ppo.update(_rollout(pol, 256, seed=100 + it, reward_fn=reward))
        assert math.isfinite(m["policy_loss"]) and m["nonfinite_skips"] == 0
    assert reward(pol.mean_action(pose, emb)).mean().item() > 0.75
    assert torch.exp(pol.log_std[:3]).mean().item() < sigma0  # exploration narrows on the rewarded axes
