"""Gymnasium environments of the warp task: one step = one warp action of the demo, replayed open loop.

The task is the one `dexwarp train` optimises (method.md §3–5), through the same code path
(`train.setup_run`, `episodes.observe`, `episodes.replay`, `episodes.episode_reward`):

    reset:  sample (object, trajectory) episodes → engine.observe (reset + warm-up)
            observation = [palm pose (7), object pose (7), frozen encoder embedding of the object cloud (D)]
    step:   action a ∈ [−1, 1]¹² → warp the demo at the settled object position → engine.rollout
            reward = `train.reward` of the config on (success, held) (success ∧ held by default), 0 for a
            diverged episode; every episode terminates (terminated = True, truncated = False)

Observation (float64, 14 + D): what `policy.WarpPolicy` sees: `obs[:, :14]` is its `pose` input
(`episodes.pose_observation`: positions, xyzw quaternions with w ≥ 0) and `obs[:, 14:]` its `embedding` input
(the frozen `encoder` features of the object's cloud at the episode's scale; D = the encoder's latent size,
256 for the built-in encoder). Action: a = tanh(ã) as the policy outputs it, float64 in [−1, 1]¹².

`WarpVectorEnv` (a `gymnasium.vector.VectorEnv`) steps `num_envs` episodes per engine call with
`AutoresetMode.SAME_STEP`: since every episode ends after its one step, `step` returns the observations of
freshly sampled episodes, with the observations the actions were taken on in `infos["final_obs"]` and the
step's outcome in `infos["final_info"]`. The outcome keys ("success", "held", "diverged", "max_lift",
"final_lift", "success_step") are also at the top level of `infos` (they are never reset keys), while "object",
"trajectory", "mass" and "friction" there describe the new episodes. `WarpEnv` (a `gymnasium.Env`) is one episode at a time, for
`gymnasium.utils.env_checker.check_env` and single-env code.

Sampling (`sampling=`): "uniform" (default): each sub-environment draws an object uniformly from the split
and a trajectory uniformly from that object's pool (the first `train.trajectory_pool` trajectories, 0 = all),
from its own generator (seed s gives sub-environment i the seed s + i, as Gymnasium's vector envs do);
"schedule": exactly `dexwarp train`'s episode list (`episodes.episode_schedule`, iteration 0 at reset, one
iteration per step; num_envs = objects × train.envs_per_object). Physics: the training physics
(`train.mass`, `train.friction`; unset: the engine's `object.default_mass` / `default_friction`; drawn per episode
under `train.dynamics` "hard" / "mix"), or `physics="hard"`: the hard evaluation track's per-episode draws.

This module imports gymnasium (`pip install "dexwarp[gym]"`); `import dexwarp_rs` does not import it.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

try:
    import gymnasium as gym
    from gymnasium import spaces
    from gymnasium.utils import seeding
    from gymnasium.vector import AutoresetMode, VectorEnv
    from gymnasium.vector.utils import batch_space
except ImportError as exc:  # an optional dependency: say how to get it
    raise ImportError(f"dexwarp_rs.learn.gym_env needs gymnasium: pip install 'dexwarp[gym]' ({exc})") from None

from ..core.config import ACTION_DIM, POSE_OBS_DIM, RunConfig, load_config
from ..core.engine import EngineFactory, easy_physics
from ..data.episodes import Observed, episode_reward, episode_schedule, hard_draws, observe, replay, training_physics
from .checkpoint import load_checkpoint
from .encoder import EmbeddingCache
from .train import setup_run

__all__ = ["ENV_ID", "WarpTask", "WarpEnv", "WarpVectorEnv", "SAMPLINGS", "SPLITS", "PHYSICS"]

ENV_ID = "dexwarp/Warp-v0"
SAMPLINGS = ("uniform", "schedule")
SPLITS = ("train", "held_out", "all")
PHYSICS = ("train", "hard")
# The per-episode outcome keys of a step's info (engine.rollout results, diverged episodes as failures).
OUTCOME_KEYS = ("success", "held", "diverged", "max_lift", "final_lift", "success_step")


def _config(config: RunConfig | str | Path | None, checkpoint: str | Path | None) -> tuple[RunConfig, dict | None]:
    if checkpoint is not None:
        if config is not None:
            raise ValueError("config and checkpoint: give one (a checkpoint carries its run's config)")
        ckpt = load_checkpoint(checkpoint, allow_model=True)
        return RunConfig.from_dict(ckpt["config"], source=f"checkpoint {checkpoint}").validate(), ckpt
    if config is None:
        return RunConfig().validate(), None
    if isinstance(config, RunConfig):
        return config.validate(), None
    if isinstance(config, (str, Path)):
        return load_config(config), None
    raise TypeError(f"config: expected a RunConfig, a TOML path or None, got {type(config).__name__}")


class WarpTask:
    """The one-decision task both environments step: a run's objects, demo, encoder and engine
    (`train.setup_run`), episode sampling, observations and rewards. No gymnasium types here.

    `config`: a `RunConfig`, a TOML file, or None for `dexwarp train`'s defaults (built-in objects, hand,
    demo and encoder). `checkpoint`: a checkpoint or exported model instead: its config, split, demo and
    encoder (checked against their identities), so a trained policy sees exactly what it was trained on.
    """

    def __init__(
        self,
        config: RunConfig | str | Path | None = None,
        *,
        checkpoint: str | Path | None = None,
        split: str = "train",
        physics: str = "train",
        engine_factory: EngineFactory | None = None,
    ):
        if split not in SPLITS:
            raise ValueError(f"split: {split!r} is not one of {list(SPLITS)}")
        if physics not in PHYSICS:
            raise ValueError(f"physics: {physics!r} is not one of {list(PHYSICS)}")
        self.cfg, ckpt = _config(config, checkpoint)
        setup = setup_run(self.cfg, ckpt, engine_factory)
        self.setup = setup
        self.embed = EmbeddingCache(setup.encoder, setup.data)
        data = setup.data
        self.names: tuple[str, ...] = {
            "train": data.train,
            "held_out": data.held_out,
            "all": tuple(data.objects.names),
        }[split]
        if not self.names:
            raise ValueError(
                f"split: the run has no {split!r} objects (train {list(data.train)}, held out {list(data.held_out)})"
            )
        self.split = split
        self.physics = physics
        pool = self.cfg.train.trajectory_pool
        self.pool = {
            n: data.trajectory_count(n) if pool == 0 else min(pool, data.trajectory_count(n)) for n in self.names
        }
        self.obs_dim = POSE_OBS_DIM + setup.encoder.latent_dim
        self.num_threads = self.cfg.train.num_threads or None
        self.train_physics = easy_physics(setup.engine, self.cfg.train.mass, self.cfg.train.friction)

    # -- spaces ------------------------------------------------------------------------------------
    def observation_space(self) -> spaces.Box:
        """Positions and the embedding are unbounded; quaternion components lie in [−1, 1], w in [0, 1]."""
        low = np.full(self.obs_dim, -np.inf)
        high = np.full(self.obs_dim, np.inf)
        for q in (slice(3, 7), slice(10, 14)):  # palm and object quaternions, xyzw
            low[q], high[q] = -1.0, 1.0
        low[[6, 13]] = 0.0  # pose_observation's w ≥ 0 hemisphere
        return spaces.Box(low, high, dtype=np.float64)

    @staticmethod
    def action_space() -> spaces.Box:
        return spaces.Box(-1.0, 1.0, shape=(ACTION_DIM,), dtype=np.float64)

    # -- episodes ----------------------------------------------------------------------------------
    def sample(self, rng: np.random.Generator) -> tuple[str, int]:
        """One episode: an object uniformly from the split, a trajectory uniformly from its pool."""
        name = self.names[int(rng.integers(len(self.names)))]
        return name, int(rng.integers(self.pool[name]))

    def schedule(self, iteration: int, num_envs: int) -> list[tuple[str, int]]:
        """`dexwarp train`'s episode list of one iteration (episodes.episode_schedule)."""
        tc = self.cfg.train
        expected = len(self.names) * tc.envs_per_object
        if num_envs != expected:
            raise ValueError(
                f"num_envs: sampling='schedule' replays dexwarp train's {len(self.names)} objects × {tc.envs_per_object} envs = {expected} episodes, got {num_envs}"
            )
        counts = {n: self.setup.data.trajectory_count(n) for n in self.names}
        return episode_schedule(self.names, counts, iteration, tc.envs_per_object, tc.rotate_every, tc.trajectory_pool)

    def check_episodes(self, episodes: Any, num_envs: int) -> list[tuple[str, int]]:
        """`reset(options={"episodes": ...})`: num_envs (object, trajectory index) pairs of the split."""
        try:
            out = [(str(name), int(t)) for name, t in episodes]
        except (TypeError, ValueError):
            raise ValueError(
                "options['episodes']: expected a sequence of (object name, trajectory index) pairs"
            ) from None
        if len(out) != num_envs:
            raise ValueError(f"options['episodes']: expected {num_envs} episodes, got {len(out)}")
        for name, t in out:
            if name not in self.pool:
                raise ValueError(
                    f"options['episodes']: object {name!r} is not in the {self.split!r} split {list(self.names)}"
                )
            count = self.setup.data.trajectory_count(name)
            if not 0 <= t < count:
                raise ValueError(f"options['episodes']: trajectory {t} of {name!r} is not in [0, {count})")
        return out

    def physics_of(self, rngs: Sequence[np.random.Generator]) -> tuple[np.ndarray, np.ndarray]:
        """(mass, friction) of one episode per generator: the training physics (`train.dynamics`), or
        hard-track draws."""
        tc, ec = self.cfg.train, self.cfg.evaluate
        if self.physics == "train":
            draws = [
                training_physics(
                    rng, 1, tc.dynamics, tc.hard_share, self.train_physics, ec.hard_mass_range, ec.hard_friction_range
                )
                for rng in rngs
            ]
        else:
            draws = [hard_draws(rng, 1, ec.hard_mass_range, ec.hard_friction_range) for rng in rngs]
        return np.array([m[0] for m, _ in draws]), np.array([f[0] for _, f in draws])

    # -- the two halves of an episode ---------------------------------------------------------------
    def observe(
        self, episodes: list[tuple[str, int]], mass: np.ndarray, friction: np.ndarray
    ) -> tuple[Observed, np.ndarray]:
        """(the observed episodes, their observations (N, 14 + D) float64)."""
        observed = observe(
            self.setup.engine,
            self.setup.data,
            self.setup.object_ids,
            episodes,
            mass,
            friction,
            num_threads=self.num_threads,
        )
        pose = observed.pose.copy()
        for q in (slice(3, 7), slice(10, 14)):  # a unit quaternion may exceed 1 by rounding: keep it in the space
            pose[:, q] = np.clip(pose[:, q], -1.0, 1.0)
        embedding = self.embed(observed.episodes).double().cpu().numpy()
        return observed, np.concatenate([pose, embedding], axis=1)

    def step(self, observed: Observed, actions: Any) -> tuple[np.ndarray, dict[str, np.ndarray]]:
        """(rewards (N,) float64, outcome arrays (N,) of OUTCOME_KEYS) of warp actions (N, 12)."""
        actions = np.asarray(actions, dtype=np.float64)
        n = len(observed.episodes)
        if actions.shape != (n, ACTION_DIM):
            raise ValueError(f"actions: expected shape ({n}, {ACTION_DIM}), got {actions.shape}")
        if not np.all(np.isfinite(actions)):
            raise ValueError(
                f"actions: non-finite values in episodes {np.flatnonzero(~np.all(np.isfinite(actions), axis=1)).tolist()}"
            )
        if np.any(np.abs(actions) > 1.0):
            raise ValueError(
                f"actions: outside [-1, 1] in episodes {np.flatnonzero(np.any(np.abs(actions) > 1.0, axis=1)).tolist()} (the action is tanh of the policy's sample)"
            )
        result = replay(self.setup.engine, self.setup.demo, observed, actions, num_threads=self.num_threads)
        reward = episode_reward(result, self.cfg.train.reward)
        diverged = np.asarray(result["status"]) != 0
        outcome = {
            "success": np.asarray(result["success"], dtype=bool) & ~diverged,
            "held": np.asarray(result["held"], dtype=bool) & ~diverged,
            "diverged": diverged,
            "max_lift": np.asarray(result["max_lift"], dtype=np.float64).copy(),
            "final_lift": np.asarray(result["final_lift"], dtype=np.float64).copy(),
            "success_step": np.asarray(result["success_step"], dtype=np.int64).copy(),
        }
        return reward, outcome


def _episode_info(episodes: list[tuple[str, int]]) -> dict[str, np.ndarray]:
    return {
        "object": np.array([n for n, _ in episodes], dtype=object),
        "trajectory": np.array([t for _, t in episodes], dtype=np.int64),
    }


def _sub_seeds(seed: int | Sequence[int] | None, n: int) -> list[int | None]:
    if seed is None:
        return [None] * n
    if isinstance(seed, (int, np.integer)):
        return [int(seed) + i for i in range(n)]  # Gymnasium's vector-env convention
    seeds = list(seed)
    if len(seeds) != n or not all(s is None or isinstance(s, (int, np.integer)) for s in seeds):
        raise ValueError(f"seed: expected None, an int or {n} ints (one per sub-environment), got {seed!r}")
    return [None if s is None else int(s) for s in seeds]


class WarpVectorEnv(VectorEnv):
    """`num_envs` warp episodes per step over one engine (see the module docstring).

    `num_envs` None = `dexwarp train`'s batch (objects of the split × train.envs_per_object). Other
    arguments: `WarpTask`'s, and `sampling` ("uniform" or "schedule").
    """

    metadata = {"autoreset_mode": AutoresetMode.SAME_STEP, "render_modes": []}

    def __init__(
        self,
        num_envs: int | None = None,
        config: RunConfig | str | Path | None = None,
        *,
        checkpoint: str | Path | None = None,
        split: str = "train",
        physics: str = "train",
        sampling: str = "uniform",
        engine_factory: EngineFactory | None = None,
    ):
        if sampling not in SAMPLINGS:
            raise ValueError(f"sampling: {sampling!r} is not one of {list(SAMPLINGS)}")
        if sampling == "schedule" and (split != "train" or physics != "train"):
            raise ValueError(
                "sampling='schedule' replays dexwarp train's episodes: it needs split='train' and physics='train'"
            )
        if num_envs is not None and (
            isinstance(num_envs, bool) or not isinstance(num_envs, (int, np.integer)) or num_envs < 1
        ):
            raise ValueError(f"num_envs: expected a positive integer or None, got {num_envs!r}")
        self.task = WarpTask(config, checkpoint=checkpoint, split=split, physics=physics, engine_factory=engine_factory)
        if num_envs is None:
            num_envs = len(self.task.names) * self.task.cfg.train.envs_per_object
        self.num_envs = int(num_envs)
        self.sampling = sampling
        if sampling == "schedule":
            self.task.schedule(0, self.num_envs)  # a wrong num_envs is an error now, not at the first reset
        self.single_observation_space = self.task.observation_space()
        self.single_action_space = self.task.action_space()
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self._rngs: list[np.random.Generator] | None = None
        self._iteration = 0
        self._observed: Observed | None = None
        self._obs: np.ndarray | None = None

    # -- episodes ----------------------------------------------------------------------------------
    def _new_episodes(self, episodes: list[tuple[str, int]] | None = None) -> tuple[np.ndarray, dict[str, Any]]:
        assert self._rngs is not None
        if episodes is None:
            if self.sampling == "schedule":
                episodes = self.task.schedule(self._iteration, self.num_envs)
            else:
                episodes = [self.task.sample(rng) for rng in self._rngs]
        mass, friction = self.task.physics_of(self._rngs)
        self._observed, self._obs = self.task.observe(episodes, mass, friction)
        info = dict(_episode_info(episodes), mass=mass, friction=friction)
        return self._obs.copy(), _with_masks(info, self.num_envs)

    def reset(
        self, *, seed: int | Sequence[int] | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """New episodes for every sub-environment. `seed`: an int (sub-environment i gets seed + i), one
        seed per sub-environment (None entries: fresh entropy), or None (the generators go on; fresh entropy
        on the first reset). Each sub-environment's generator is the one `WarpEnv.reset(seed=...)` makes.
        `options`: {"episodes": [(object, trajectory), ...]} chooses the episodes (one per sub-environment);
        {"iteration": k} starts sampling='schedule' at dexwarp train's iteration k (default 0)."""
        seeds = _sub_seeds(seed, self.num_envs)
        super().reset(seed=seed if isinstance(seed, (int, np.integer)) else None)
        if seed is not None or self._rngs is None:
            self._rngs = [seeding.np_random(s)[0] for s in seeds]
        options = dict(options or {})
        episodes = options.pop("episodes", None)
        iteration = options.pop("iteration", 0)
        if options:
            raise ValueError(f"options: unknown keys {sorted(options)} (known: 'episodes', 'iteration')")
        if isinstance(iteration, bool) or not isinstance(iteration, (int, np.integer)) or iteration < 0:
            raise ValueError(f"options['iteration']: expected an integer >= 0, got {iteration!r}")
        if iteration and self.sampling != "schedule":
            raise ValueError("options['iteration']: only sampling='schedule' follows dexwarp train's iterations")
        if episodes is not None:
            episodes = self.task.check_episodes(episodes, self.num_envs)
        self._iteration = int(iteration)
        return self._new_episodes(episodes)

    def step(self, actions: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        """Replay the warped demo for every sub-environment; all terminate and are reset in this call."""
        if self._observed is None or self._obs is None:
            raise RuntimeError("WarpVectorEnv.step before reset: call reset() first")
        reward, outcome = self.task.step(self._observed, actions)
        final_info = _with_masks(dict(_episode_info(self._observed.episodes), **outcome), self.num_envs)
        final_obs = np.empty(self.num_envs, dtype=object)  # Gymnasium's layout: one observation per sub-environment
        for i in range(self.num_envs):
            final_obs[i] = self._obs[i].copy()
        self._iteration += 1
        obs, info = self._new_episodes()
        # the outcome of the episodes that just ended (every one) also at the top level, where it is easiest to read
        info.update(_with_masks({k: v.copy() for k, v in outcome.items()}, self.num_envs))
        info.update(
            final_obs=final_obs,
            _final_obs=np.ones(self.num_envs, dtype=bool),
            final_info=final_info,
            _final_info=np.ones(self.num_envs, dtype=bool),
        )
        terminated = np.ones(self.num_envs, dtype=bool)
        truncated = np.zeros(self.num_envs, dtype=bool)
        return obs, reward.astype(np.float64), terminated, truncated, info


def _with_masks(info: dict[str, np.ndarray], n: int) -> dict[str, Any]:
    """Gymnasium's vector info layout: each key's array and `_key`, which sub-environments have it (all)."""
    out: dict[str, Any] = {}
    for key, value in info.items():
        out[key] = value
        out[f"_{key}"] = np.ones(n, dtype=bool)
    return out


class WarpEnv(gym.Env):
    """One warp episode at a time (see the module docstring): `reset` observes an episode, `step(action)`
    replays the warped demo and terminates; the observation it returns is the one the action was taken on
    (the episode has no later state). Sampling is `WarpVectorEnv`'s sub-environment 0 ("uniform")."""

    metadata = {"render_modes": []}

    def __init__(
        self,
        config: RunConfig | str | Path | None = None,
        *,
        checkpoint: str | Path | None = None,
        split: str = "train",
        physics: str = "train",
        engine_factory: EngineFactory | None = None,
    ):
        self.task = WarpTask(config, checkpoint=checkpoint, split=split, physics=physics, engine_factory=engine_factory)
        self.observation_space = self.task.observation_space()
        self.action_space = self.task.action_space()
        self._observed: Observed | None = None
        self._obs: np.ndarray | None = None

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """A new episode. `options`: {"episode": (object, trajectory)} to choose it."""
        super().reset(seed=seed)
        options = dict(options or {})
        episode = options.pop("episode", None)
        if options:
            raise ValueError(f"options: unknown keys {sorted(options)} (known: 'episode')")
        if episode is None:
            episode = self.task.sample(self.np_random)
        else:
            (episode,) = self.task.check_episodes([episode], 1)
        mass, friction = self.task.physics_of([self.np_random])
        self._observed, obs = self.task.observe([episode], mass, friction)
        self._obs = obs[0]
        return self._obs.copy(), {
            "object": episode[0],
            "trajectory": episode[1],
            "mass": float(mass[0]),
            "friction": float(friction[0]),
        }

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        if self._observed is None or self._obs is None:
            raise RuntimeError("WarpEnv.step: the episode has ended (or never began): call reset() first")
        action = np.asarray(action, dtype=np.float64)
        if action.shape != (ACTION_DIM,):
            raise ValueError(f"action: expected shape ({ACTION_DIM},), got {action.shape}")
        reward, outcome = self.task.step(self._observed, action[None])
        ((name, t),) = self._observed.episodes
        info = {"object": name, "trajectory": t} | {k: v[0].item() for k, v in outcome.items()}
        obs = self._obs.copy()
        self._observed = self._obs = None  # one step per episode
        return obs, float(reward[0]), True, False, info


def register() -> None:
    """Register `ENV_ID` with Gymnasium (done on import): `gymnasium.make("dexwarp/Warp-v0", config=...)`,
    `gymnasium.make_vec("dexwarp/Warp-v0", num_envs=N, vectorization_mode="vector_entry_point", ...)`."""
    if ENV_ID not in gym.registry:
        gym.register(
            id=ENV_ID,
            entry_point=f"{__name__}:WarpEnv",
            vector_entry_point=f"{__name__}:WarpVectorEnv",
            nondeterministic=False,
        )


register()
