"""Warp policy: architecture and orthogonal init of method.md §4, the tanh log-prob, observations."""

import math

import numpy as np
import pytest
import torch
from scipy import integrate, stats

from dexwarp_rs.core.config import PolicyConfig
from dexwarp_rs.data.episodes import pose_observation
from dexwarp_rs.learn.policy import WarpPolicy, tanh_gaussian_log_prob

torch.set_num_threads(1)


def _linears(seq):
    return [m for m in seq if isinstance(m, torch.nn.Linear)]


def _assert_orthogonal(w: torch.Tensor, gain: float):
    w = w.detach().double()
    rows, cols = w.shape
    gram = w @ w.T if rows <= cols else w.T @ w  # the smaller side is exactly orthonormal × gain
    assert torch.allclose(
        gram, gain**2 * torch.eye(min(rows, cols), dtype=torch.float64), atol=1e-5 * max(gain**2, 1e-4)
    )


def test_default_architecture_and_init():
    torch.manual_seed(0)
    cfg = PolicyConfig()
    pol = WarpPolicy(cfg, embedding_dim=256)
    for net, head_gain, n_out in ((pol.actor, 0.01, 12), (pol.critic, 1.0, 1)):
        layers = _linears(net)
        assert [l.out_features for l in layers] == [1024, 1024, 512, 512, n_out]
        assert layers[0].in_features == 14 + 128
        assert sum(isinstance(m, torch.nn.ELU) for m in net) == 4
        for l in layers[:-1]:
            _assert_orthogonal(l.weight, math.sqrt(2.0))
            assert torch.count_nonzero(l.bias) == 0
        _assert_orthogonal(layers[-1].weight, head_gain)
        assert torch.count_nonzero(layers[-1].bias) == 0
    for proj in (pol.actor_projection, pol.critic_projection):
        assert (proj.in_features, proj.out_features) == (256, 128)
        _assert_orthogonal(proj.weight, 1.0)
    assert torch.allclose(torch.exp(pol.log_std), torch.full((12,), 0.8))
    # separate networks: no parameter tensor is shared between actor and critic paths
    actor_ids = {id(p) for p in list(pol.actor.parameters()) + list(pol.actor_projection.parameters())}
    critic_ids = {id(p) for p in list(pol.critic.parameters()) + list(pol.critic_projection.parameters())}
    assert not actor_ids & critic_ids


def test_shared_projection_option():
    pol = WarpPolicy(PolicyConfig(hidden_sizes=(8,), shared_projection=True, projection_dim=4), embedding_dim=5)
    assert pol.critic_projection is None
    pose, emb = torch.randn(3, 14), torch.randn(3, 5)
    v = pol.value(pose, emb)
    v.sum().backward()
    assert pol.actor_projection.weight.grad is not None and pol.actor_projection.weight.grad.abs().sum() > 0


def test_log_prob_is_the_change_of_variables():
    """log π(a) = log N(atanh a; μ, σ) − log(1 − a²), evaluated through ã; and ∫ π(a) da = 1 over (−1, 1)."""
    mu, sigma, eps = 0.3, 0.8, 1e-6
    log_std = torch.tensor([math.log(sigma)], dtype=torch.float64)
    mean = torch.tensor([mu], dtype=torch.float64)

    def density(a: float) -> float:
        pre = torch.tensor([[math.atanh(a)]], dtype=torch.float64)
        return math.exp(tanh_gaussian_log_prob(pre, mean, log_std, eps).item())

    for a in (-0.99, -0.5, 0.0, 0.2, 0.7, 0.995):
        exact = stats.norm.logpdf(math.atanh(a), mu, sigma) - math.log(1.0 - a * a)
        # the only difference is ε inside the log: |Δ| ≈ ε / (1 − a²)
        assert abs(math.log(density(a)) - exact) <= 1.01 * eps / (1.0 - a * a) + 1e-9
    total, _ = integrate.quad(density, -1.0, 1.0, limit=200)
    assert total == pytest.approx(1.0, abs=1e-4)


def test_samples_follow_the_density():
    """Monte Carlo: the histogram of sampled actions matches ∫ π over each bin (χ²-style bound)."""
    torch.manual_seed(1)
    pol = WarpPolicy(PolicyConfig(hidden_sizes=(8,), projection_dim=4), embedding_dim=3).double()
    n = 200_000
    pose, emb = torch.zeros(n, 14, dtype=torch.float64), torch.zeros(n, 3, dtype=torch.float64)
    sample = pol.act(pose, emb, generator=torch.Generator().manual_seed(2))
    a = sample.action[:, 0].numpy()
    mu, sigma = sample.mean[0, 0].item(), math.exp(sample.log_std[0, 0].item())
    edges = np.linspace(-1, 1, 21)
    counts, _ = np.histogram(a, edges)
    # exact bin probabilities: P(tanh ã ∈ [e0, e1]) = Φ(atanh e1) − Φ(atanh e0)
    cdf = stats.norm.cdf(np.arctanh(np.clip(edges, -1 + 1e-15, 1 - 1e-15)), mu, sigma)
    expected = n * np.diff(cdf)
    assert np.all(np.abs(counts - expected) < 5 * np.sqrt(expected) + 5)
    # and the stored log-prob is the density of the stored pre-tanh sample
    lp, _, _, _ = pol.evaluate(pose[:10], emb[:10], sample.pre_tanh[:10])
    assert torch.allclose(lp, sample.log_prob[:10])


def test_mean_action_is_tanh_mu_and_bounded():
    torch.manual_seed(3)
    pol = WarpPolicy(PolicyConfig(hidden_sizes=(16,), projection_dim=4, actor_head_gain=50.0), embedding_dim=3)
    pose, emb = torch.randn(64, 14), torch.randn(64, 3)
    a = pol.mean_action(pose, emb)
    assert torch.allclose(a, torch.tanh(pol.actor_mean(pose, emb)))
    assert a.abs().max() <= 1.0 and a.abs().max() > 0.99  # saturated, still in range


def test_input_shapes_are_checked():
    pol = WarpPolicy(PolicyConfig(hidden_sizes=(8,), projection_dim=4), embedding_dim=3)
    with pytest.raises(ValueError, match="pose"):
        pol.actor_mean(torch.zeros(2, 13), torch.zeros(2, 3))
    with pytest.raises(ValueError, match="embedding"):
        pol.value(torch.zeros(2, 14), torch.zeros(3, 3))


def test_pose_observation():
    palm = np.array([[0.1, 0.2, 0.7, 0.0, 0.0, 0.6, -0.8], [0.0, 0.0, 0.6, 0.0, 0.0, 0.0, 1.0]])
    obj = np.array([[0.0, 0.0, 0.65, 0.5, 0.5, 0.5, 0.5], [0.0, 0.0, 0.65, 1.0, 0.0, 0.0, 0.0]])
    obs = pose_observation(palm, obj)
    assert obs.shape == (2, 14)
    np.testing.assert_allclose(obs[0, 3:7], [0.0, 0.0, -0.6, 0.8])  # flipped into w ≥ 0, same rotation
    np.testing.assert_allclose(obs[0, :3], palm[0, :3])
    np.testing.assert_allclose(obs[1, 7:], obj[1])
    with pytest.raises(ValueError, match="obj_pose"):
        pose_observation(palm, obj[:, :6])
    bad = palm.copy()
    bad[1, 2] = np.nan
    with pytest.raises(ValueError, match=r"palm_pose: non-finite values in episodes \[1\]"):
        pose_observation(bad, obj)
