"""The vector env: many worlds of Crazyflies flying their plans in one batched fleet.

```python
venv = mapf_envs.vector_env(64, scenario="arena-1", action="velocity", start="hover")
obs, infos = venv.reset(seed=0)               # (64 * 3, D): slot w * N + j = agent j of world w
obs, rewards, terminations, truncations, infos = venv.step(actions)   # actions (64 * 3, 4)
infos["live"], infos["world"], infos["tracking_error"]               # arrays, one per slot
```

A :class:`gymnasium.vector.VectorEnv` whose sub-envs are agent *slots*: ``num_envs =
num_worlds x N`` (N the scenario's agents), one shared policy for every drone, as
SuperSuit's ``pettingzoo_env_to_vec_env_v1`` does for one ParallelEnv. Everything else is
the ParallelEnv's (:mod:`mapf_envs.env`: the same options, actions, observations, rewards,
terminations, truncations, computed by the same array functions
(:func:`mapf_envs.observations.observe_worlds`)). All drones of all worlds step in one
batched :class:`mapf_envs.sim.Fleet` (numpy physics; worlds share the scenario's
obstacles and arena, never their drones).

Spaces: ``single_observation_space`` / ``single_action_space`` are the ParallelEnv's
per-agent spaces (flat observations only); ``observation_space`` / ``action_space`` their
batches of ``num_envs``.

Seeding: ``reset(seed=s)`` seeds world i with ``s + i`` (or ``seed=[s_0, ...]`` one per
world); world i's episodes are then those of ``parallel_env(...).reset(seed=s + i)``
followed by seedless resets. World 0 reproduces ``parallel_env(seed=s)`` step for step,
to the last bit (tested); the other worlds are the same up to their firmware clocks,
which start at world 0's (take-off is flown per world before its episode, see below).

Episodes and autoreset (``metadata["autoreset_mode"]`` is SAME_STEP): a slot's agent
terminates when its drone crashes (terminated True once); the slot is then *dead* until
its world resets: observation zeros, reward 0, terminated and truncated False,
``infos["live"]`` False, its actions ignored (the black-death convention). A world ends
when it truncates (plan time past ``makespan + time_margin``, or ``max_cycles`` steps:
every live slot truncated) or when no drone of it flies any more (or, with
``end_on_crash=True``, at the first crash: the crashed slots terminated, the others
truncated). An ended world is reset in the same step: its slots return the new episode's
first observation, and ``infos["final_obs"]`` (with the mask ``infos["_final_obs"]``) holds
the observations the ended episode finished with (``infos["final_plan_time"]`` their plan
times, s; ``infos["final_info"]`` the infos of that last step, arrays as below).

Resets never stall the batch for long: every world's next episode (its seed, its scenario
from ``scenario`` if that is a sampler, the CCBS plan from the plan cache, its drones
hovering at the starts or, with ``start="floor"``, taken off in a one-world fleet exactly
as the ParallelEnv does) is prepared ahead by :class:`EpisodePool` in a background thread
and copied into the batch (:meth:`mapf_envs.sim.Fleet.load_worlds`) when needed.
``scenario`` may be a sampler ``f(rng) -> Scenario or name`` called per world episode
with that world's Generator: its scenarios must keep the first one's agents, shapes,
obstacles and arena (the batch shares them). ``stats()`` reports the reset stall.

Infos (arrays of ``num_envs``, every step): ``live`` (the slot's agent flew this step),
``world``, ``agent`` (index in the world), ``tracking_error``, ``tracking_error_true``
(m), ``min_separation``, ``violation``, ``crashed``, ``reached_goal``, ``plan_time`` (s).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass

import numpy as np
from gymnasium import spaces
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode, VectorEnv

from mapf_envs import actions as act
from mapf_envs import observations as ob
from mapf_envs.backend import SimBackend, take_off
from mapf_envs.env import START_MODES, CrazyflieMapfEnv
from mapf_envs.rewards import step_rewards
from mapf_envs.scenarios import DEFAULT_SCENARIO, Scenario, get_scenario, plan_scenario
from planners.plan import Plan

ScenarioSpec = str | Scenario | Callable[[np.random.Generator], "str | Scenario"]


@dataclass
class Episode:
    """A world's next episode, ready to fly: its scenario, plan and a one-world fleet at
    the plan's start (hovering at the starts, or taken off from the floor)."""

    scenario: Scenario
    plan: Plan
    fleet: object
    seed: int


class EpisodePool:
    """Prepares episodes ahead in ``threads`` background threads: :meth:`request` starts a
    preparation for a world, :meth:`take` returns it (waiting only if it is not ready yet;
    the wait is added to ``stall`` s and counted in ``takes``)."""

    def __init__(self, prepare: Callable[..., Episode], threads: int = 1) -> None:
        self._prepare = prepare
        self._executor = ThreadPoolExecutor(max_workers=threads, thread_name_prefix="episodes")
        self._futures: dict[int, Future] = {}
        self.stall = 0.0
        self.takes = 0
        self.max_stall = 0.0

    def request(self, world: int, *args) -> None:
        """Start preparing world ``world``'s next episode (``prepare(*args)``)."""
        self._futures[world] = self._executor.submit(self._prepare, *args)

    def take(self, world: int) -> Episode:
        """The prepared episode of ``world`` (waits for it; errors of the preparation raise)."""
        fut = self._futures.pop(world)
        t = time.perf_counter()
        ep = fut.result()
        wait = time.perf_counter() - t
        self.stall += wait
        self.max_stall = max(self.max_stall, wait)
        self.takes += 1
        return ep

    def cancel(self) -> None:
        """Forget every pending preparation."""
        for f in self._futures.values():
            f.cancel()
        self._futures = {}

    def close(self) -> None:
        """Stop the threads (pending preparations are dropped)."""
        self.cancel()
        self._executor.shutdown(wait=True, cancel_futures=True)


class CrazyflieMapfVectorEnv(VectorEnv):
    """``num_worlds`` worlds of the ParallelEnv as one VectorEnv of agent slots (module
    docstring). ``env_options`` are the ParallelEnv's (:class:`mapf_envs.env.
    CrazyflieMapfEnv`; not ``backend``, ``render_mode`` or ``obs_type="dict"``), plus
    ``end_on_crash`` (bool, default False), ``pool_threads`` (int, default 1) and
    ``parallel_worlds`` (bool, default False: the fleet's serial kernel; True spreads the
    worlds over numba's threads, which pays only on an otherwise idle machine)."""

    metadata = {"autoreset_mode": AutoresetMode.SAME_STEP, "render_modes": []}

    def __init__(
        self,
        num_worlds: int,
        scenario: ScenarioSpec = DEFAULT_SCENARIO,
        action: str = "position",
        physics: str = "numpy",
        end_on_crash: bool = False,
        pool_threads: int = 1,
        parallel_worlds: bool = False,
        **env_options,
    ) -> None:
        if isinstance(num_worlds, bool) or not isinstance(num_worlds, (int, np.integer)):
            raise ValueError(f"num_worlds must be an int >= 1, got {num_worlds!r}")
        if num_worlds < 1:
            raise ValueError(f"num_worlds must be an int >= 1, got {num_worlds!r}")
        if physics != "numpy":
            raise ValueError(f"vector_env steps its worlds in one batch: physics must be "
                             f"'numpy', got {physics!r}")  # fmt: skip
        for bad in ("backend", "n_worlds", "parallel"):
            if bad in env_options:
                raise ValueError(f"vector_env does not take {bad}=")
        if env_options.get("render_mode") is not None:
            raise ValueError("vector_env has no rendering (render_mode must be None)")
        if env_options.get("obs_type", "flat") != "flat":
            raise ValueError("vector_env batches flat observations only (obs_type='flat')")
        self.sampler = scenario if callable(scenario) else None
        first = self.sampler(np.random.default_rng(0)) if self.sampler else scenario
        proto = CrazyflieMapfEnv(scenario=first, action=action, physics=physics, **env_options)
        self._proto = proto
        self.scenario = proto.scenario
        self.num_worlds = int(num_worlds)
        self.n = proto.n
        self.num_envs = self.num_worlds * self.n
        self.action_type = action
        self.end_on_crash = bool(end_on_crash)
        self.parallel_worlds = bool(parallel_worlds)
        self.single_observation_space = proto.observation_space(proto.possible_agents[0])
        self.single_action_space = proto.action_space(proto.possible_agents[0])
        self.observation_space = spaces.Box(
            np.tile(self.single_observation_space.low, (self.num_envs, 1)),
            np.tile(self.single_observation_space.high, (self.num_envs, 1)),
            dtype=np.float32,
        )
        self.action_space = spaces.Box(
            np.tile(self.single_action_space.low, (self.num_envs, 1)),
            np.tile(self.single_action_space.high, (self.num_envs, 1)),
            dtype=np.float32,
        )
        self.render_mode = None
        self.dt = proto.dt
        be: SimBackend = proto.backend
        self._backend_args = dict(
            n=self.n, physics="numpy", rate_hz=be.rate_hz, localization=be.localization,
            obstacles=be.obstacles, arena=be.arena, **be.fleet_kwargs,
        )  # fmt: skip
        b, n = self.num_worlds, self.n
        self.fleet = None
        self._rngs: list[np.random.Generator] | None = None
        self._plans: list[Plan] = [proto.plan] * b
        self._tables = ob.WorldTables.from_plans(self._plans)
        self._t0 = np.zeros(b)
        self._episode_time = np.full(b, proto.episode_time)
        self._cycles = np.zeros(b, dtype=np.int64)
        self._alive = np.zeros((b, n), dtype=bool)
        self._reached = np.zeros((b, n), dtype=bool)
        self._start = proto.start_mode
        self._pool = EpisodePool(self._prepare, threads=pool_threads)
        self._world_of_slot = np.repeat(np.arange(b), n)
        self._agent_of_slot = np.tile(np.arange(n), b)
        self._act_low = proto._act_low
        self._act_high = proto._act_high
        self.closed = False
        self.episodes = 0

    # ------------------------------------------------------------------ episodes
    def _draw(self, w: int, start: str) -> tuple:
        """What world ``w``'s next episode is, drawn from its Generator here (in order):
        (fleet seed, scenario spec, start)."""
        rng = self._rngs[w]
        seed = int(rng.integers(2**31 - 1))
        spec = self.sampler(rng) if self.sampler else self.scenario
        return seed, spec, start

    def _prepare(self, seed: int, spec, start: str) -> Episode:
        """Plan (cached) and place one world's drones as the ParallelEnv's reset does."""
        sc = get_scenario(spec)
        if sc is not self.scenario:
            self._check_compatible(sc)
        plan = plan_scenario(sc, self._proto.planner_config)
        starts = sc.start_positions()
        backend = SimBackend(**self._backend_args)
        if start == "hover":
            backend.reset(starts, True, seed)
        else:
            floor = starts.copy()
            floor[:, 2] = 0.0
            backend.reset(floor, False, seed)
            take_off(backend, starts, sc.takeoff_height)
        return Episode(sc, plan, backend.fleet, seed)

    def _check_compatible(self, sc: Scenario) -> None:
        ref = self.scenario
        same = (
            sc.n_agents == ref.n_agents
            and np.array_equal(np.asarray(sc.arena, float), np.asarray(ref.arena, float))
            and len(sc.obstacles) == len(ref.obstacles)
            and np.array_equal(np.asarray(sc.obstacles), np.asarray(ref.obstacles))
            and [(s.radius, s.height) for s in sc.shapes]
            == [(s.radius, s.height) for s in ref.shapes]
        )
        if not same:
            raise ValueError(
                f"vector_env: scenario {sc.name!r} differs from {ref.name!r} in its agents, "
                f"shapes, obstacles or arena; the worlds of one batch share those"
            )

    def _begin(self, worlds: list[int], episodes: list[Episode]) -> None:
        """Bookkeeping of new episodes in ``worlds`` (their fleets are loaded)."""
        for w, ep in zip(worlds, episodes):
            if ep.plan is not self._plans[w]:
                self._plans[w] = ep.plan
                k = max(len(wp) for wp in ep.plan.waypoints)
                if k > self._tables.times.shape[2]:
                    self._tables = ob.WorldTables.from_plans(self._plans)
                else:
                    self._tables.set_world(w, ep.plan)
                self._episode_time[w] = ep.plan.makespan + self._proto.time_margin
        idx = np.asarray(worlds)
        self._t0[idx] = self.fleet.time
        self._cycles[idx] = 0
        self._alive[idx] = True
        self._reached[idx] = False
        self.episodes += len(worlds)

    def reset(self, *, seed: int | Sequence[int] | None = None, options: dict | None = None):
        """VectorEnv reset: every world starts a new episode (world i seeded ``seed + i``);
        returns (observations (num_envs, D), infos). ``options``: ``{"start": "floor" |
        "hover"}`` as the ParallelEnv's."""
        options = dict(options or {})
        start = options.pop("start", self._start)
        if options:
            raise ValueError(f"reset(): unknown options {sorted(options)}; known: ['start']")
        if start not in START_MODES:
            raise ValueError(f"start must be one of {START_MODES}, got {start!r}")
        b = self.num_worlds
        if seed is not None:
            seeds = [seed + i for i in range(b)] if np.isscalar(seed) else list(seed)
            if len(seeds) != b:
                raise ValueError(f"reset(seed=[...]) needs {b} seeds, got {len(seeds)}")
            self._rngs = [seeding.np_random(int(s))[0] for s in seeds]
        elif self._rngs is None:
            self._rngs = [seeding.np_random(None)[0] for _ in range(b)]
        self._start = start
        self._pool.cancel()
        for w in range(b):
            self._pool.request(w, *self._draw(w, start))
        episodes = [self._pool.take(w) for w in range(b)]
        if self.fleet is not None:
            self.fleet.close()
        self.fleet = self._new_fleet([ep.seed for ep in episodes])
        self.fleet.load_worlds(list(range(b)), [ep.fleet for ep in episodes], adopt_clock=True)
        self._begin(list(range(b)), episodes)
        for w in range(b):
            self._pool.request(w, *self._draw(w, start))
        frame = self._observe(np.arange(b))
        obs = frame.flat.reshape(self.num_envs, -1)
        return obs, self._infos(frame, np.ones(self.num_envs, dtype=bool))

    def _new_fleet(self, seeds: list[int]):
        from mapf_envs.sim import Fleet

        a = dict(self._backend_args)
        n = a.pop("n")
        starts = np.tile(self.scenario.start_positions(), (self.num_worlds, 1))
        # serial by default: at one env step per call (10 physics steps) numba's thread pool
        # cost more than it gained on the shared 2-core machine (1.2 M vs 0.17 M drone-steps/s)
        return Fleet(n * self.num_worlds, seed=seeds, starts=starts, hovering=True,
                     n_worlds=self.num_worlds, parallel=self.parallel_worlds, **a)  # fmt: skip

    # ------------------------------------------------------------------ stepping
    def step(self, actions):
        """VectorEnv step: (num_envs, d) actions (dead slots' are ignored); returns
        (observations, rewards, terminations, truncations, infos), ended worlds reset."""
        if self.fleet is None:
            raise RuntimeError("step() called before reset()")
        a = np.asarray(actions)
        if a.dtype.kind not in "biuf":
            raise ValueError(f"step(): actions must be real numbers, got dtype {a.dtype}")
        d = len(self._act_low)
        if a.shape != (self.num_envs, d):
            raise ValueError(f"step(): actions must have shape ({self.num_envs}, {d}), got "
                             f"{a.shape}")  # fmt: skip
        b, n = self.num_worlds, self.n
        live = self._alive.reshape(-1).copy()
        ids = np.flatnonzero(live)
        p = self._proto
        low, high = (-np.ones(d), np.ones(d)) if p.normalize_actions else (
            self._act_low, self._act_high)  # fmt: skip
        names = _SlotNames(ids)
        u = act.check_actions(a[ids].astype(float), low, high, names, self.action_type,
                              p.clip_actions)  # fmt: skip
        if p.normalize_actions:
            u = act.denormalize(u, self._act_low, self._act_high)
        self._send(u, ids)
        self.fleet.step(self.dt)
        self._cycles += 1
        frame = self._observe(np.arange(b))
        alive = self._alive
        crashed_now = frame.crashed & alive
        rew = step_rewards(frame.error, frame.violation, crashed_now, frame.reached_now,
                           self.dt, p.reward_weights)  # fmt: skip
        rew = np.where(alive, rew, 0.0)
        t = self.fleet.time - self._t0
        trunc_world = t >= self._episode_time - 1e-9
        if p.max_cycles is not None:
            trunc_world |= self._cycles >= p.max_cycles
        self._alive = alive & ~crashed_now
        ended = trunc_world | ~self._alive.any(axis=1)
        if self.end_on_crash:
            ended |= crashed_now.any(axis=1)
        terminated = crashed_now
        # the ParallelEnv truncates every agent that flew the step; a world ended otherwise
        # (end_on_crash, or nobody left) truncates the slots still flying
        truncated = alive & (trunc_world[:, None] | (ended[:, None] & ~crashed_now))
        obs = np.where(alive[:, :, None], frame.flat, np.float32(0.0)).reshape(self.num_envs, -1)
        infos = self._infos(frame, live)
        done_worlds = np.flatnonzero(ended)
        if len(done_worlds):
            infos["final_obs"] = obs.copy()
            infos["_final_obs"] = np.repeat(ended, n)
            infos["final_plan_time"] = infos["plan_time"].copy()
            infos["final_info"] = {k: v.copy() for k, v in infos.items() if k[0] != "_"
                                   and not k.startswith("final")}  # fmt: skip
            self._reset_worlds(done_worlds.tolist(), obs, infos)
        return (obs, rew.reshape(-1).astype(np.float64), terminated.reshape(-1),
                truncated.reshape(-1), infos)  # fmt: skip

    def _reset_worlds(self, worlds: list[int], obs: np.ndarray, infos: dict) -> None:
        episodes = [self._pool.take(w) for w in worlds]
        self.fleet.load_worlds(worlds, [ep.fleet for ep in episodes])
        self._begin(worlds, episodes)
        for w in worlds:
            self._pool.request(w, *self._draw(w, self._start))
        idx = np.asarray(worlds)
        frame = self._observe(idx)
        rows = (idx[:, None] * self.n + np.arange(self.n)).reshape(-1)
        obs[rows] = frame.flat.reshape(len(rows), -1)
        fresh = self._infos(frame, np.ones(len(rows), dtype=bool), idx)
        for key, v in fresh.items():
            infos[key][rows] = v

    def _send(self, u: np.ndarray, ids: np.ndarray) -> None:
        kind = self.action_type
        ids_l = ids.tolist()
        if kind == "rpm":
            self.fleet.set_rpm(act.rpm_targets(u, ids_l))
            return
        if kind in ("position", "velocity", "fullstate"):
            # one array write for all drones: the firmware state send() of the commands gives
            self.fleet.send_setpoints(kind, ids, u)
            return
        est = self.fleet.estimate().pos[ids]
        cmds = act.goto_commands(u, ids_l, est, self._proto._goto_speed)
        if cmds:
            self.fleet.send(cmds)

    # ------------------------------------------------------------------ observing
    def _observe(self, worlds: np.ndarray) -> ob.Frame:
        """The frame of ``worlds`` (indices); updates their goal flags."""
        b, n = self.num_worlds, self.n
        est = self.fleet.estimate()
        truth = self.fleet.truth()
        # the crash flags without status(): that one names every drone's crash reason
        crashed = self.fleet.physics.contacts.crashed.reshape(b, n)[worlds]
        shape = (b, n)
        t = self.fleet.time - self._t0[worlds]
        tb = self._tables
        tables = ob.WorldTables(tb.times[worlds], tb.pos[worlds], tb.vel[worlds],
                                tb.goal[worlds], tb.arrival[worlds])  # fmt: skip
        p = self._proto
        f = ob.observe_worlds(
            est.pos.reshape(*shape, 3)[worlds], est.vel.reshape(*shape, 3)[worlds],
            est.quat.reshape(*shape, 4)[worlds], truth.pos.reshape(*shape, 3)[worlds],
            crashed, t, tables, p._radius, p._height, p.k_nearest, p._obs_low, p._obs_high,
            self._alive[worlds], self._reached[worlds], p.goal_tolerance, p.goal_window,
        )  # fmt: skip
        self._reached[worlds] |= f.reached_now
        self._last_t = t
        return f

    def _infos(self, f: ob.Frame, live: np.ndarray, worlds: np.ndarray | None = None) -> dict:
        worlds = np.arange(self.num_worlds) if worlds is None else worlds
        n = self.n
        t = self.fleet.time - self._t0[worlds]
        return {
            "live": live.copy(),
            "world": np.repeat(worlds, n),
            "agent": np.tile(np.arange(n), len(worlds)),
            "tracking_error": f.error.reshape(-1),
            "tracking_error_true": f.error_true.reshape(-1),
            "min_separation": f.sep.reshape(-1),
            "violation": f.violation.reshape(-1),
            "crashed": f.crashed.reshape(-1).copy(),
            "reached_goal": self._reached[worlds].reshape(-1).copy(),
            "plan_time": np.repeat(t, n),
        }

    # ------------------------------------------------------------------ helpers
    @property
    def plan_time(self) -> np.ndarray:
        """(num_worlds,) s since each world's plan started."""
        return self.fleet.time - self._t0

    @property
    def plans(self) -> list[Plan]:
        """The current plan of every world."""
        return list(self._plans)

    def reference_actions(self) -> np.ndarray:
        """(num_envs, d) actions of the built-in plan follower (:func:`mapf_envs.actions.
        follow_plan`; position, velocity and fullstate), normalised if the env is."""
        if self.action_type not in ("position", "velocity", "fullstate"):
            raise ValueError(f"reference_actions: not for action type {self.action_type!r}")
        b, n = self.num_worlds, self.n
        tb = self._tables
        ref_p, ref_v = ob._table_rows(
            tb.times.reshape(b * n, -1), tb.pos.reshape(b * n, -1, 3),
            tb.vel.reshape(b * n, -1, 3), np.repeat(self.plan_time, n),
        )  # fmt: skip
        est = self.fleet.estimate().pos
        p = self._proto
        a = act.follow_plan(self.action_type, ref_p, ref_v, est, limits=p.action_limits)
        a = np.clip(a, self._act_low, self._act_high)
        if p.normalize_actions:
            a = act.normalize(a, self._act_low, self._act_high)
        return a.astype(np.float32)

    def stats(self, restart: bool = False) -> dict:
        """Reset statistics: episodes started, the pool's takes, total and largest stall (s)
        since construction or the last ``restart=True`` (which zeroes the pool's counters
        after reading them)."""
        out = {"episodes": self.episodes, "resets": self._pool.takes,
                "stall_s": self._pool.stall, "max_stall_s": self._pool.max_stall}  # fmt: skip
        if restart:
            self._pool.stall, self._pool.max_stall, self._pool.takes = 0.0, 0.0, 0
        return out

    def close_extras(self, **kwargs) -> None:
        """VectorEnv close: stop the pool, release the fleet."""
        self._pool.close()
        if self.fleet is not None:
            self.fleet.close()
            self.fleet = None


def vector_env(
    num_worlds: int,
    scenario: ScenarioSpec = DEFAULT_SCENARIO,
    action: str = "position",
    physics: str = "numpy",
    **env_options,
) -> CrazyflieMapfVectorEnv:
    """``num_worlds`` worlds of ``parallel_env(scenario=..., action=..., **env_options)``
    as one gymnasium VectorEnv of agent slots (:mod:`mapf_envs.vector`)."""
    return CrazyflieMapfVectorEnv(num_worlds, scenario=scenario, action=action,
                                  physics=physics, **env_options)  # fmt: skip


class _SlotNames:
    """Slot labels for error messages, made only when one is needed."""

    def __init__(self, ids: np.ndarray) -> None:
        self.ids = ids

    def __getitem__(self, r: int) -> str:
        return f"slot {int(self.ids[r])}"
