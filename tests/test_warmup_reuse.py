"""Training's observe → replay on the built-in assets: replays continued from the engine's cached warm-ups are
bitwise the rollouts from scratch, and the engine's early stop keeps every episode's success and held
(``episodes.observe``, ``episodes.replay``, rollout.rs "Warm-up reuse" and "Early stop")."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from dexwarp_rs.core import paths
from dexwarp_rs.core.config import ConfigError, load_config
from dexwarp_rs.data import episodes
from dexwarp_rs.learn import train


@pytest.fixture(scope="module")
def runs():
    """(cached, scratch) run set-ups on every built-in object; scratch has the warm-up cache off."""
    cfg = load_config(None)
    cfg.train = dataclasses.replace(cfg.train, held_out_count=0)
    cached = train.setup_run(cfg)
    cfg.train = dataclasses.replace(cfg.train, warmup_cache=0)
    scratch = train.setup_run(cfg)
    return cached, scratch


def episodes_and_actions(setup, objects: int | None = None):
    """Trajectory 0 of each object twice: the demo unwarped (zero action) and a noisy warp (seeded)."""
    names = setup.data.train[:objects]
    eps = [(n, 0) for n in names] * 2
    rng = np.random.default_rng(0)
    actions = np.concatenate([np.zeros((len(names), 12)), np.clip(rng.normal(0.0, 0.3, (len(names), 12)), -1, 1)])
    return eps, actions


def observe(setup, eps):
    tc = load_config(None).train  # training physics (the easy track)
    return episodes.observe(setup.engine, setup.data, setup.object_ids, eps, tc.mass, tc.friction)


def assert_bitwise(got: dict, want: dict) -> None:
    assert got.keys() == want.keys()
    for k in want:
        if k == "status_reason":
            assert got[k] == want[k]
            continue
        g, w = np.asarray(got[k]), np.asarray(want[k])
        assert g.dtype == w.dtype and g.shape == w.shape, k
        # Bitwise: the same bytes (NaN included).
        assert g.tobytes() == w.tobytes(), f"{k} differs"


def test_replay_from_the_observed_warmups_is_bitwise_a_rollout_from_scratch(runs):
    cached, scratch = runs
    eps, actions = episodes_and_actions(cached, objects=4)
    before = cached.engine.warmup_cache_stats()
    obs_c, obs_s = observe(cached, eps), observe(scratch, eps)
    for field in ("pose", "settled"):
        assert getattr(obs_c, field).tobytes() == getattr(obs_s, field).tobytes()
    assert_bitwise(
        episodes.replay(cached.engine, cached.demo, obs_c, actions),
        episodes.replay(scratch.engine, scratch.demo, obs_s, actions),
    )
    # Traces too (every control step of every episode).
    plans, lengths = episodes.warp_plans(cached.demo, actions, obs_c.settled, obs_c.batch["reset_command"])
    record = np.ones(len(eps), dtype=bool)
    traced = [
        s.engine.rollout(dict(o.batch, plans=plans, lengths=lengths), record=record)
        for s, o in ((cached, obs_c), (scratch, obs_s))
    ]
    assert_bitwise(*traced)
    # The 4 distinct warm-ups (each object's twice) were simulated once, in observe, and reused by both rollouts.
    after = cached.engine.warmup_cache_stats()
    assert (after["misses"] - before["misses"], after["hits"] - before["hits"]) == (4, 8)
    assert scratch.engine.warmup_cache_stats()["entries"] == 0


def test_early_stop_keeps_success_and_held_on_the_builtin_assets(runs):
    cached, _ = runs
    eps, actions = episodes_and_actions(cached)
    observed = observe(cached, eps)
    full = episodes.replay(cached.engine, cached.demo, observed, actions)
    stopped = episodes.replay(cached.engine, cached.demo, observed, actions, early_stop=True)
    for k in ("success", "held", "status", "success_step", "settled_pos"):
        assert np.array_equal(stopped[k], full[k]), k
    early = stopped["steps"] < full["steps"]
    assert np.all(stopped["steps"] <= full["steps"])
    # The rule fired (the comparison is not vacuous): the object at rest, out of the hand's reach.
    assert early.sum() >= 3, f"only {early.sum()} of {len(eps)} episodes stopped early"
    assert not np.any(full["held"][early])


def test_the_cache_size_is_an_engine_and_a_config_option():
    import dexwarp_rs

    hand, _ = paths.resolve_hand(None)
    e = dexwarp_rs.Engine(str(hand), "{}", warmup_cache=3)
    assert e.warmup_cache_stats() == {"capacity": 3, "entries": 0, "hits": 0, "misses": 0}
    e.set_warmup_cache(0)
    assert e.warmup_cache_stats()["capacity"] == 0
    assert dexwarp_rs.Engine(str(hand)).warmup_cache_stats()["capacity"] == load_config(None).train.warmup_cache
    with pytest.raises(OverflowError):
        e.set_warmup_cache(-1)
    cfg = load_config(None)
    cfg.train = dataclasses.replace(cfg.train, warmup_cache=-1)
    with pytest.raises(ConfigError, match="train.warmup_cache"):
        cfg.validate()
