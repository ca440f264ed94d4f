"""Environments in lock-step and the semi-MDP bookkeeping of skills (SPEC stage 5).

:class:`EnvBatch` steps ``E`` Gymnasium environments together, resets finished ones at once and
keeps the real last observation of every finished episode (for bootstrapping truncations).

:class:`SMDPCollector` runs high-level choices ``u`` on the batch: an *executor* turns ``u`` and
the current observation into an action and a termination probability (the frozen skill decoder,
batched over all environments; or the identity with ``k = 1`` for flat SAC). A choice ends when
the termination head fires, after ``H`` steps, or with the episode; the environment is then
flagged to decide again **before its very next step**. Each finished choice yields one transition
``(s, u, R = sum_{i<k} gamma^i r_i, s', k, done)`` with ``s`` the observation where ``u`` was
chosen. ``done`` is a true terminal; a time-limit truncation has ``done = 0`` and ``s'`` the
episode's last observation, so the critic bootstraps it.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable, Optional

import gymnasium as gym
import numpy as np


def split_obs(obs: np.ndarray | dict, where: str = "observation") -> tuple[np.ndarray, Optional[np.ndarray]]:
    """``(state, view)`` from a Box observation or a Dict with ``state`` (and ``view``)."""
    if isinstance(obs, dict):
        if "state" not in obs:
            raise ValueError(f"{where}: a Dict observation needs a 'state' key (and optionally 'view'); "
                             f"got keys {sorted(obs)}")
        return np.asarray(obs["state"], np.float32), (np.asarray(obs["view"]) if "view" in obs else None)
    return np.asarray(obs, np.float32), None


class EnvBatch:
    """``E`` environments stepped together, with automatic reset. ``workers``: 0 builds them in
    this process; ``W >= 1`` in ``W`` worker processes (:mod:`nbdi.rl.env_workers`; the same
    numbers, for physics-bound environments)."""

    def __init__(self, make_env: Callable[[int], gym.Env], n: int, seed: int, *, batched: bool = True,
                 workers: int = 0):
        self.n = n
        self.remote = None
        if workers:
            from .env_workers import EnvWorkers

            self.remote = EnvWorkers(make_env, n, workers)
            self.envs: list = []
            space = self.remote.action_space
        else:
            self.envs = [make_env(i) for i in range(n)]
            space = self.envs[0].action_space
        # PointMazes of one maze: one batched view rasterisation per step instead of E
        from ..envs.point_maze_batch import PointMazeStepper, batchable

        self.stepper = PointMazeStepper(self.envs) if batched and self.envs and batchable(self.envs) else None
        self.seed = int(seed)
        if not isinstance(space, gym.spaces.Box):
            raise ValueError(f"SAC needs a continuous (Box) action space; the environment has {space}")
        self.action_low, self.action_high = space.low.astype(np.float64), space.high.astype(np.float64)
        self._episode = 0
        self.state = self.view = None

    def _stack(self, obs_list):
        parts = [split_obs(o) for o in obs_list]
        state = np.stack([p[0] for p in parts])
        view = np.stack([p[1] for p in parts]) if parts[0][1] is not None else None
        return state, view

    def reset(self, episode_offset: int = 0) -> tuple[np.ndarray, Optional[np.ndarray]]:
        """Reset all; episode ``j`` of the run is seeded ``seed + j`` (reproducible, resumable)."""
        self._episode = int(episode_offset)
        obs = [o for o, _ in self._reset([(i, self._next_seed()) for i in range(self.n)])]
        if self.stepper is not None:
            for i, o in enumerate(obs):
                self.stepper.sync(i, o["view"])
        self.state, self.view = self._stack(obs)
        return self.state, self.view

    def first_observation(self) -> np.ndarray | dict:
        """Environment 0's observation after ``reset(seed=0)`` (to read shapes before a run)."""
        return self.first_reset()[0]

    def first_reset(self) -> tuple[np.ndarray | dict, dict]:
        """Environment 0's ``reset(seed=0)``: its observation and info (an info with ``score`` says
        that the environment scores its episodes)."""
        return self._reset([(0, 0)])[0]

    def _next_seed(self) -> int:
        self._episode += 1
        return self.seed + self._episode - 1

    def _reset(self, requests: list[tuple[int, int]]) -> list[tuple]:
        if self.remote is not None:
            return self.remote.reset(requests)
        return [self.envs[i].reset(seed=seed) for i, seed in requests]

    def scale_action(self, u: np.ndarray) -> np.ndarray:
        """``[-1, 1]`` -> the action space's box."""
        return self.action_low + (np.asarray(u, np.float64) + 1.0) * 0.5 * (self.action_high - self.action_low)

    def step(self, actions: np.ndarray) -> tuple[np.ndarray, Optional[np.ndarray], np.ndarray, np.ndarray, np.ndarray,
             list[dict]]:
        """Step every environment. Returns ``reward, terminated, truncated, final_state,
        final_view, infos``; ``self.state`` / ``self.view`` become the next observations (a reset
        one where an episode ended), ``final_*`` hold the true last observations."""
        n = self.n
        if self.stepper is not None:
            final_state, final_view, reward, terminated, truncated, infos = self.stepper.step(actions)
        else:
            reward = np.zeros(n)
            terminated = np.zeros(n, bool)
            truncated = np.zeros(n, bool)
            obs, infos = [], []
            results = self.remote.step(actions) if self.remote is not None else \
                (env.step(actions[i]) for i, env in enumerate(self.envs))
            for i, (o, r, te, tr, info) in enumerate(results):
                reward[i], terminated[i], truncated[i] = r, te, tr
                obs.append(o)
                infos.append(info)
            final_state, final_view = self._stack(obs)
        ended = np.flatnonzero(terminated | truncated)
        # the next observations: the last ones, but for reset environments (copies only then)
        self.state = final_state.copy() if len(ended) else final_state
        self.view = final_view.copy() if (len(ended) and final_view is not None) else final_view
        # (seeds in environment order, as one loop over the ended ones; one round trip to workers)
        for i, (o, _) in zip(ended, self._reset([(int(i), self._next_seed()) for i in ended])):
            s, v = split_obs(o)
            self.state[i] = s
            if v is not None:
                self.view[i] = v
                if self.stepper is not None:
                    self.stepper.sync(i, v)
        return reward, terminated, truncated, final_state, final_view, infos

    def close(self) -> None:
        for env in self.envs:
            env.close()
        if self.remote is not None:
            self.remote.close()


@dataclass
class TransitionNovelty:
    """The novelty of the transitions the agent takes, as a method uses it while acting.

    ``score(state, action, next_state, view, next_view) -> chi (E,)`` on raw observations and the
    executed actions (:meth:`nbdi.novelty.train.NoveltyModel.score_transitions`); ``threshold``: the
    labels' decision-point threshold. ``end_skills``: a skill ends after a transition scored at or
    above it (``nbdi-notermdistr``). ``intrinsic_scale`` > 0: the reward gets
    ``intrinsic_scale * min(chi / threshold, intrinsic_cap)`` (``sac-novelty``): novelty in units
    of the demonstrations' decision-point threshold, capped so that the ICM's extrapolation on a
    state far from the data cannot swamp the task's reward.
    """

    score: Callable[..., np.ndarray]
    threshold: float
    end_skills: bool = False
    intrinsic_scale: float = 0.0
    intrinsic_cap: float = 10.0

    def __post_init__(self) -> None:
        if not (np.isfinite(self.threshold) and self.threshold > 0):
            raise ValueError(f"novelty threshold must be a positive finite number, got {self.threshold}")

    def intrinsic_reward(self, chi: np.ndarray) -> np.ndarray:
        return self.intrinsic_scale * np.minimum(np.asarray(chi, np.float64) / self.threshold, self.intrinsic_cap)


@dataclass
class EpisodeStats:
    returns: list = field(default_factory=list)
    lengths: list = field(default_factory=list)
    successes: list = field(default_factory=list)
    # the environment's episode score: the last step's info["score"] (e.g. blocks stacked), NaN without
    scores: list = field(default_factory=list)
    envs: list = field(default_factory=list)  # which environment each episode ran in


class SMDPCollector:
    """Runs choices ``u`` on an :class:`EnvBatch`; see the module docstring.

    ``executor(u, state, view) -> (actions in [-1, 1], p_terminate)`` for all environments;
    ``preprocess(state) -> state`` (e.g. the skill model's normaliser), applied to what is stored.
    ``horizon``: H (1 for flat SAC). ``sample_termination``: Bernoulli instead of ``p > 0.5``.
    ``min_skill_length``: the termination head is ignored until a skill has run this many steps
    (1: it may end a skill after its first step, as the SPEC has it).

    ``novelty``: the novelty of each transition an environment just took, for the methods that
    use it while acting (:class:`TransitionNovelty`): an intrinsic reward added to the stored
    reward (never to the episode returns, which stay the task's), and / or the end of the skill
    when the transition's novelty reaches the threshold (the termination head is then ignored).
    """

    def __init__(self, envs: EnvBatch, executor: Callable, *, horizon: int, gamma: float, choice_dim: int,
                 preprocess: Callable[[np.ndarray], np.ndarray] = lambda s: s,
                 sample_termination: bool = False, rng: Optional[np.random.Generator] = None,
                 min_skill_length: int = 1, novelty: Optional[TransitionNovelty] = None):
        if not 1 <= int(min_skill_length) <= int(horizon):
            raise ValueError(f"min_skill_length must be in [1, H = {horizon}], got {min_skill_length}")
        self.novelty = novelty
        self.envs, self.executor, self.horizon, self.gamma = envs, executor, int(horizon), float(gamma)
        self.min_skill_length = int(min_skill_length)
        self.preprocess = preprocess
        self.sample_termination = sample_termination
        self.rng = rng or np.random.default_rng(0)
        n = envs.n
        self.choice = np.zeros((n, choice_dim), np.float32)
        self.need_choice = np.ones(n, bool)
        self.k = np.zeros(n, np.int64)
        self.ret = np.zeros(n)  # discounted return of the running choice
        self.start_state = None
        self.start_view = None
        self.ep_return = np.zeros(n)
        self.ep_length = np.zeros(n, np.int64)
        self.stats = EpisodeStats()
        self.skill_lengths: list[int] = []
        self._none = None  # the (empty) transitions of a lock-step that ends no choice

    def reset(self, episode_offset: int = 0) -> None:
        self.envs.reset(episode_offset)
        self.need_choice[:] = True
        self.k[:] = 0
        self.ret[:] = 0
        self.ep_return[:] = 0
        self.ep_length[:] = 0
        s = self.preprocess(self.envs.state)
        self.start_state = np.zeros_like(s)
        self.start_view = np.zeros_like(self.envs.view) if self.envs.view is not None else None

    @property
    def state(self) -> np.ndarray:
        """Preprocessed current states ``(E, d)``."""
        return self.preprocess(self.envs.state)

    @property
    def view(self) -> Optional[np.ndarray]:
        return self.envs.view

    def set_choices(self, envs_idx: np.ndarray, u: np.ndarray) -> None:
        """New choices for the environments ``envs_idx`` (those with ``need_choice``)."""
        self.choice[envs_idx] = u
        self.need_choice[envs_idx] = False
        self.k[envs_idx] = 0
        self.ret[envs_idx] = 0.0
        self.start_state[envs_idx] = self.preprocess(self.envs.state[envs_idx])  # only those chosen
        if self.start_view is not None:
            self.start_view[envs_idx] = self.envs.view[envs_idx]

    def step(self) -> dict[str, np.ndarray]:
        """One lock-step of all environments; returns the transitions of the choices that ended
        (possibly none). Every environment must hold a choice."""
        if self.need_choice.any():
            raise RuntimeError("SMDPCollector.step: environments without a choice: call set_choices first")
        state = self.state
        actions, p_end = self.executor(self.choice, state, self.envs.view)
        # np.minimum / np.maximum: np.clip, minus its overhead
        env_actions = self.envs.scale_action(np.minimum(np.maximum(actions, -1.0), 1.0))
        if self.novelty is not None:  # the observations before the step (the env batch may reuse its buffers)
            raw_before = self.envs.state.copy()
            view_before = self.envs.view.copy() if self.envs.view is not None else None
        reward, terminated, truncated, final_state, final_view, infos = self.envs.step(env_actions)
        stored_reward = reward
        if self.novelty is not None:
            chi = self.novelty.score(raw_before, env_actions, final_state, view_before, final_view)
            if self.novelty.intrinsic_scale:
                stored_reward = reward + self.novelty.intrinsic_reward(chi)
            if self.novelty.end_skills:
                p_end = (chi >= self.novelty.threshold).astype(np.float32)
        self.ret += (self.gamma ** self.k) * stored_reward
        self.k += 1
        self.ep_return += reward
        self.ep_length += 1
        # (the novelty's p_end is 0 or 1: a Bernoulli draw of it is the rule itself)
        fire = self.rng.random(len(p_end)) < p_end if self.sample_termination else p_end > 0.5
        if self.min_skill_length > 1:
            fire &= self.k >= self.min_skill_length
        ended_episode = terminated | truncated
        end = fire | (self.k >= self.horizon) | ended_episode
        idx = np.flatnonzero(end)
        if not len(idx):  # most lock-steps end no choice (and so no episode either)
            if self._none is None:
                self._none = self._transitions(idx, terminated, fire, ended_episode, final_state, final_view)
            return dict(self._none)
        out = self._transitions(idx, terminated, fire, ended_episode, final_state, final_view)
        self.skill_lengths.extend(self.k[idx].tolist())
        for i in np.flatnonzero(ended_episode):
            self.stats.returns.append(float(self.ep_return[i]))
            self.stats.lengths.append(int(self.ep_length[i]))
            self.stats.successes.append(float(infos[i].get("success", np.nan)))
            self.stats.scores.append(float(infos[i].get("score", np.nan)))
            self.stats.envs.append(int(i))
            self.ep_return[i] = 0.0
            self.ep_length[i] = 0
        self.need_choice[idx] = True
        return out

    def _transitions(self, idx, terminated, fire, ended_episode, final_state, final_view) -> dict:
        """The transitions of the choices ``idx`` that ended at this lock-step."""
        out = {"state": self.start_state[idx].copy(), "action": self.choice[idx].copy(),
               "reward": self.ret[idx].astype(np.float32), "k": self.k[idx].astype(np.float32),
               "done": terminated[idx].astype(np.float32), "next_state": self.preprocess(final_state[idx]),
               "env": idx, "terminated_by_skill": (fire & ~ended_episode)[idx]}
        if self.start_view is not None:
            out["image"] = self.start_view[idx].copy()
            out["next_image"] = final_view[idx]
        return out
