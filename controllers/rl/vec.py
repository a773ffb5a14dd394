"""An SB3 ``VecEnv`` over ``mapf_envs.parallel_env``: one sub-env per agent slot.

```python
vec = PlanTrackingVecEnv(["arena-1", "arena-2"], n_slots=6, seed=0)
obs = vec.reset()                       # (6, F) policy features (controllers.rl.spaces)
obs, rew, done, infos = vec.step(u)     # u (6, d) policy outputs in [-1, 1]
vec.set_scenarios(["arena-3"])          # curriculum: takes effect at the next step
```

Why our own adapter (and not SuperSuit): SB3 needs a fixed number of sub-envs, and the
env removes crashed agents; SuperSuit's ``black_death`` ends an episode only when every
agent is dead (see tests/test_env_flight.py). Here:

* **Lanes.** ``n_slots`` sub-envs (default: the most agents of any scenario) are packed
  with *lanes*, each a ParallelEnv of a scenario whose agents take consecutive slots:
  scenarios are drawn at random from the current set while one fits the slots left
  (arena-1 + arena-1 in 6 slots, arena-2 + arena-3, ...). Slots no scenario fits are
  *masked*: observation 0, reward 0, never done, ``info["mask"] = False`` (the
  black-death convention; they carry no signal).
* **Episodes.** A lane's episode ends for all its agents together: when the env
  truncates (plan time past makespan + ``time_margin``) or when any of its drones
  crashes (the crashed agents are terminated, the others truncated, with
  ``info["TimeLimit.truncated"]`` so SB3 bootstraps them). ``terminal_observation`` is
  the final features; the lane then resets (auto-reset) on a scenario of the same agent
  count drawn from the current set, with a fresh seed from the VecEnv's generator.
* **Curriculum.** :meth:`set_scenarios` swaps the scenario set: at the next step every
  lane ends (truncated) and the slots are packed anew.
* **Spaces.** Observations are the policy features of :mod:`controllers.rl.spaces`
  (Box(-clip, clip, F)); actions Box(-1, 1, d) decoded to SI actions of the env's
  ``action`` type (``velocity`` or ``fullstate``).
* **Infos** per live slot: ``tracking_error`` (m), ``min_separation``, ``crashed``,
  ``scenario``, ``agent``, ``plan_time`` (s), ``mask`` True, and with ``expert`` set
  ``expert_u``: the expert controller's action encoded as a policy output (for DAgger).

Env defaults for training (override with ``env_options``): numpy physics, ``start=
"hover"`` (no take-off per episode), ``time_margin=1`` s, ``k_nearest=0``,
``clip_actions=True``, no command log, rewards :data:`TRAIN_REWARD`.

:class:`SubprocPlanVecEnv` runs several of these in worker processes and concatenates
their slots; :func:`make_vec_env` picks one or the other.
"""

from __future__ import annotations

import multiprocessing as mp
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import gymnasium
import numpy as np
from stable_baselines3.common.vec_env.base_vec_env import VecEnv

from controllers.rl.spaces import (
    ActionSpec,
    FeatureSpec,
    decode_action,
    encode_action,
    features_batch,
)
from mapf_envs.observations import ReferenceTable
from mapf_envs.rewards import RewardWeights

#: training rewards: per step -tracking * e * dt, so 50 makes 0.1 m of error cost 0.1 per
#: step at 50 Hz; separation violations and crashes cost more; no goal bonus (the tracking
#: term already says where to be).
TRAIN_REWARD = RewardWeights(tracking=50.0, violation=50.0, crash=20.0, goal=0.0)

TRAIN_ENV_OPTIONS: dict[str, Any] = {
    "physics": "numpy",
    "start": "hover",
    "time_margin": 1.0,
    "k_nearest": 0,
    "clip_actions": True,
    "log_commands": False,
    "reward_weights": TRAIN_REWARD,
}


@dataclass
class _Lane:
    env: Any
    scenario: str
    offset: int
    n: int
    table: ReferenceTable
    agents: list[str]
    experts: dict | None = None


def scenario_agents(scenario) -> int:
    """Number of drones of a scenario (name, random-<seed>, YAML or Scenario)."""
    from mapf_envs.scenarios import get_scenario

    return get_scenario(scenario).n_agents


class _OneObjectVecEnv(VecEnv):
    """The generic VecEnv plumbing for a VecEnv whose slots are all this one object
    (attributes and methods live here, not in per-slot envs or workers)."""

    def get_attr(self, attr_name: str, indices=None) -> list[Any]:
        """VecEnv get_attr: this object's attribute, once per index."""
        return [getattr(self, attr_name) for _ in self._get_indices(indices)]

    def set_attr(self, attr_name: str, value: Any, indices=None) -> None:
        """VecEnv set_attr: set the attribute on this object (shared by all slots)."""
        setattr(self, attr_name, value)

    def env_method(self, method_name: str, *args, indices=None, **kwargs) -> list[Any]:
        """VecEnv env_method: call this object's method, once per index."""
        return [getattr(self, method_name)(*args, **kwargs) for _ in self._get_indices(indices)]

    def env_is_wrapped(self, wrapper_class, indices=None) -> list[bool]:
        """VecEnv env_is_wrapped: always False per index (no gymnasium wrappers)."""
        return [False for _ in self._get_indices(indices)]


class PlanTrackingVecEnv(_OneObjectVecEnv):
    """Agent slots over ParallelEnvs (module docstring)."""

    def __init__(
        self,
        scenarios: Sequence[str],
        n_slots: int | None = None,
        action: str = "velocity",
        features: FeatureSpec | None = None,
        action_spec: ActionSpec | None = None,
        env_options: dict | None = None,
        seed: int = 0,
        expert: str | type | None = None,
        expert_params: dict | None = None,
    ) -> None:
        self.features = features or FeatureSpec()
        self.action_spec = action_spec or ActionSpec(action)
        if self.action_spec.action_type != action:
            raise ValueError(f"action {action!r} != action_spec {self.action_spec.action_type!r}")
        self.action_type = action
        self.env_options = {**TRAIN_ENV_OPTIONS, **(env_options or {})}
        self.env_options["normalize_actions"] = False
        self.expert, self.expert_params = expert, dict(expert_params or {})
        self._sizes: dict[str, int] = {}
        self.scenarios = self._check_scenarios(scenarios)
        most = max(self._sizes[s] for s in self.scenarios)
        self.n_slots = int(n_slots or most)
        if self.n_slots < min(self._sizes[s] for s in self.scenarios):
            raise ValueError(f"n_slots={self.n_slots} fits none of {self.scenarios}")
        c = self.features.clip
        obs_space = gymnasium.spaces.Box(-c, c, (self.features.size,), dtype=np.float32)
        act_space = gymnasium.spaces.Box(-1.0, 1.0, (self.action_spec.size,), dtype=np.float32)
        self.render_mode = None
        super().__init__(self.n_slots, obs_space, act_space)
        self.rng = np.random.default_rng(seed)
        self._pool: dict[str, list] = {}
        self._lanes: list[_Lane] = []
        self._pending: Sequence[str] | None = None
        self._actions: np.ndarray | None = None
        self.episodes = 0

    # ------------------------------------------------------------------ scenarios, lanes
    def _check_scenarios(self, scenarios: Sequence[str]) -> list[str]:
        if isinstance(scenarios, str):
            scenarios = [scenarios]
        out = list(scenarios)
        if not out:
            raise ValueError("no scenarios")
        for s in out:
            if s not in self._sizes:
                self._sizes[s] = scenario_agents(s)
        return out

    def set_scenarios(self, scenarios: Sequence[str]) -> None:
        """Fly ``scenarios`` from the next step on (every lane ends then, truncated)."""
        new = self._check_scenarios(scenarios)
        if min(self._sizes[s] for s in new) > self.n_slots:
            raise ValueError(f"none of {new} fits {self.n_slots} slots")
        self._pending = new

    def _env(self, scenario: str):
        free = self._pool.setdefault(scenario, [])
        if free:
            return free.pop()
        import mapf_envs

        return mapf_envs.parallel_env(
            scenario=scenario, action=self.action_type, **self.env_options
        )

    def _release(self, lane: _Lane) -> None:
        self._pool.setdefault(lane.scenario, []).append(lane.env)

    def _experts(self, env) -> dict | None:
        if self.expert is None:
            return None
        from controllers import CONTROLLERS

        cls = CONTROLLERS[self.expert] if isinstance(self.expert, str) else self.expert
        if cls.action_type != self.action_type:
            raise ValueError(
                f"expert {cls.__name__} flies {cls.action_type!r}, the env {self.action_type!r}"
            )
        plan = env.unwrapped.plan
        return {a: cls(plan, a, **self.expert_params) for a in env.unwrapped.possible_agents}

    def _start_lane(self, scenario: str, offset: int, obs_out: np.ndarray, infos: list) -> _Lane:
        env = self._env(scenario)
        obs, inf = env.reset(seed=int(self.rng.integers(2**31 - 1)))
        raw = env.unwrapped
        lane = _Lane(
            env,
            scenario,
            offset,
            raw.n,
            ReferenceTable.from_plan(raw.plan),
            list(raw.possible_agents),
            self._experts(env),
        )
        if lane.experts:
            for c in lane.experts.values():
                c.reset()
        self.episodes += 1
        self._write(lane, obs, inf, obs_out, infos)
        return lane

    def _pack(self, obs_out: np.ndarray, infos: list) -> None:
        for lane in self._lanes:
            self._release(lane)
        self._lanes = []
        obs_out[:] = 0.0
        for k in range(self.n_slots):
            infos[k] = {"mask": False}
        left = self.n_slots
        while True:
            fits = [s for s in self.scenarios if self._sizes[s] <= left]
            if not fits:
                break
            s = fits[int(self.rng.integers(len(fits)))]
            self._lanes.append(self._start_lane(s, self.n_slots - left, obs_out, infos))
            left -= self._sizes[s]

    def _write(
        self,
        lane: _Lane,
        obs: dict,
        inf: dict,
        obs_out: np.ndarray,
        infos: list,
        keep: dict | None = None,
    ) -> None:
        """Features and infos of a lane's agents into the slot arrays."""
        flat = np.stack([obs[a] for a in lane.agents])
        t = float(inf[lane.agents[0]]["plan_time"])
        feats = features_batch(self.features, flat, lane.table, t)
        obs_out[lane.offset : lane.offset + lane.n] = feats
        for j, a in enumerate(lane.agents):
            i = inf[a]
            d = {
                "mask": True,
                "scenario": lane.scenario,
                "agent": a,
                "plan_time": t,
                "tracking_error": i["tracking_error"],
                "min_separation": i["min_separation"],
                "crashed": i["crashed"],
            }
            if lane.experts:
                si = lane.experts[a].act(obs[a], t)
                d["expert_u"] = encode_action(self.action_spec, si, i["ref_pos"])
            if keep:
                d.update(keep.get(a, {}))
            infos[lane.offset + j] = d

    # ------------------------------------------------------------------ VecEnv API
    def reset(self):
        """VecEnv reset: pack the slots with fresh lanes; returns the (n_slots, F) features."""
        if self._seeds[0] is not None:
            self.rng = np.random.default_rng(self._seeds[0])
        self._reset_seeds()
        if self._pending is not None:
            self.scenarios, self._pending = self._pending, None
        obs = np.zeros((self.n_slots, self.features.size), dtype=np.float32)
        infos: list[dict] = [{} for _ in range(self.n_slots)]
        self._pack(obs, infos)
        self.reset_infos = infos
        return obs

    def step_async(self, actions: np.ndarray) -> None:
        """VecEnv step_async: store the (n_slots, d) policy outputs for step_wait."""
        self._actions = np.asarray(actions, dtype=float)

    def step_wait(self):
        """VecEnv step_wait: step every lane, auto-reset ended ones; returns (obs, rewards, dones,
        infos)."""
        u = self._actions
        n = self.n_slots
        obs = np.zeros((n, self.features.size), dtype=np.float32)
        rew = np.zeros(n, dtype=np.float32)
        dones = np.zeros(n, dtype=bool)
        infos: list[dict] = [{"mask": False} for _ in range(n)]
        ended: list[_Lane] = []
        for lane in self._lanes:
            sl = slice(lane.offset, lane.offset + lane.n)
            ref = lane.table.at(lane.env.unwrapped.plan_time)[0]
            si = decode_action(self.action_spec, u[sl], ref)
            o, r, term, trunc, inf = lane.env.step(dict(zip(lane.agents, si)))
            rew[sl] = [r[a] for a in lane.agents]
            over = any(term.values()) or all(trunc.values())
            keep = None
            if over:
                keep = {a: {"TimeLimit.truncated": not term[a]} for a in lane.agents}
            self._write(lane, o, inf, obs, infos, keep)
            if over:
                dones[sl] = True
                for k in range(lane.offset, lane.offset + lane.n):
                    infos[k]["terminal_observation"] = obs[k].copy()
                ended.append(lane)
        if self._pending is not None:  # curriculum: end every lane, pack anew
            self.scenarios, self._pending = self._pending, None
            for lane in self._lanes:
                for k in range(lane.offset, lane.offset + lane.n):
                    if not dones[k]:
                        dones[k] = True
                        infos[k]["terminal_observation"] = obs[k].copy()
                        infos[k]["TimeLimit.truncated"] = True
            live = [k for k in range(n) if infos[k].get("mask")]
            fresh: list[dict] = [{} for _ in range(n)]
            self._pack(obs, fresh)
            for k in range(n):
                infos[k] = {**infos[k], "reset_info": fresh[k]} if k in live else fresh[k]
            return obs, rew, dones, infos
        for lane in ended:  # auto-reset: a scenario of the same agent count
            same = [s for s in self.scenarios if self._sizes[s] == lane.n] or [lane.scenario]
            s = same[int(self.rng.integers(len(same)))]
            self._release(lane)
            fresh = [{} for _ in range(n)]
            self._lanes[self._lanes.index(lane)] = self._start_lane(s, lane.offset, obs, fresh)
            for k in range(lane.offset, lane.offset + lane.n):
                infos[k]["reset_info"] = fresh[k]
        return obs, rew, dones, infos

    def close(self) -> None:
        """VecEnv close: close every env of the lanes and the pool."""
        for lane in self._lanes:
            self._release(lane)
        self._lanes = []
        for envs in self._pool.values():
            for e in envs:
                e.close()
        self._pool = {}


# ---------------------------------------------------------------------- processes
def _worker(remote, parent, kwargs: dict) -> None:
    parent.close()
    vec = PlanTrackingVecEnv(**kwargs)
    try:
        while True:
            cmd, data = remote.recv()
            if cmd == "step":
                vec.step_async(data)
                remote.send(vec.step_wait())
            elif cmd == "reset":
                if data is not None:
                    vec.seed(data)
                remote.send((vec.reset(), vec.reset_infos))
            elif cmd == "set_scenarios":
                vec.set_scenarios(data)
                remote.send(None)
            elif cmd == "episodes":
                remote.send(vec.episodes)
            elif cmd == "close":
                vec.close()
                remote.send(None)
                break
    except KeyboardInterrupt:  # pragma: no cover
        pass


class SubprocPlanVecEnv(_OneObjectVecEnv):
    """``workers`` :class:`PlanTrackingVecEnv` in worker processes (seeds ``seed + w``),
    their slots concatenated; same API (``set_scenarios`` reaches all workers)."""

    def __init__(self, workers: int, start_method: str | None = None, **kwargs) -> None:
        if workers < 1:
            raise ValueError(f"workers must be >= 1, got {workers}")
        probe = PlanTrackingVecEnv(**kwargs)  # checks the arguments, gives the spaces
        self.n_per = probe.n_slots
        probe.close()
        method = start_method or (
            "forkserver" if "forkserver" in mp.get_all_start_methods() else "spawn"
        )
        ctx = mp.get_context(method)
        seed = int(kwargs.pop("seed", 0))
        self.remotes, self.procs = [], []
        for w in range(workers):
            a, b = ctx.Pipe()
            p = ctx.Process(
                target=_worker,
                args=(b, a, {**kwargs, "seed": seed + w, "n_slots": self.n_per}),
                daemon=True,
            )
            p.start()
            b.close()
            self.remotes.append(a)
            self.procs.append(p)
        self.render_mode = None
        super().__init__(workers * self.n_per, probe.observation_space, probe.action_space)
        self.closed = False

    def set_scenarios(self, scenarios: Sequence[str]) -> None:
        """Swap the scenario set in every worker (curriculum; takes effect at the next step)."""
        for r in self.remotes:
            r.send(("set_scenarios", list(scenarios)))
        for r in self.remotes:
            r.recv()

    @property
    def episodes(self) -> int:
        """Episodes started so far, summed over the workers."""
        for r in self.remotes:
            r.send(("episodes", None))
        return sum(r.recv() for r in self.remotes)

    def reset(self):
        """VecEnv reset: reset every worker (seed + w); returns their features concatenated."""
        for w, r in enumerate(self.remotes):
            s = self._seeds[0]
            r.send(("reset", None if s is None else s + w))
        self._reset_seeds()
        out = [r.recv() for r in self.remotes]
        self.reset_infos = [i for _, infos in out for i in infos]
        return np.concatenate([o for o, _ in out])

    def step_async(self, actions: np.ndarray) -> None:
        """VecEnv step_async: send each worker its slice of the actions."""
        for w, r in enumerate(self.remotes):
            r.send(("step", actions[w * self.n_per : (w + 1) * self.n_per]))

    def step_wait(self):
        """VecEnv step_wait: the workers' (obs, rewards, dones, infos), concatenated."""
        out = [r.recv() for r in self.remotes]
        obs = np.concatenate([o[0] for o in out])
        rew = np.concatenate([o[1] for o in out])
        dones = np.concatenate([o[2] for o in out])
        infos = [i for o in out for i in o[3]]
        return obs, rew, dones, infos

    def close(self) -> None:
        """VecEnv close: close the workers and join their processes (idempotent)."""
        if self.closed:
            return
        for r in self.remotes:
            try:
                r.send(("close", None))
                r.recv()
            except (BrokenPipeError, EOFError):  # pragma: no cover
                pass
        for p in self.procs:
            p.join(timeout=5)
        self.closed = True


def make_vec_env(scenarios: Sequence[str], workers: int = 1, **kwargs) -> VecEnv:
    """:class:`PlanTrackingVecEnv` in this process (``workers <= 1``) or
    :class:`SubprocPlanVecEnv` over ``workers`` processes."""
    if workers <= 1:
        return PlanTrackingVecEnv(scenarios, **kwargs)
    return SubprocPlanVecEnv(workers, scenarios=scenarios, **kwargs)
