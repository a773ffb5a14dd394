"""CCBS plans as the expert: an expert-action wrapper, an expert velocity law, a recorder.

* :class:`LeadVelocity`: the velocity twin of :class:`~controllers.feedforward.
  LeadPosition`: ``v = s'(t + advance) + gain * (s(t + advance) - est_pos)`` along the
  smoothed plan ``s`` (clipped to the velocity limits; yaw rate ``-yaw_gain * yaw``).
  The firmware's velocity loop then needs no position error to move, so there is no
  v / Kp lag: 0.041 m average error on arena-1 (numpy physics, Loco noise, seeds 0-2),
  against VLL's 0.138 m. The default expert for velocity policies.
* :class:`ExpertInfoWrapper`: wraps a ParallelEnv; every agent's info gets
  ``expert_action`` (the chosen controller's action for that observation and plan time,
  in the env's action space, normalised if the env is) and ``expert_action_si``. The
  controller's action type must be the env's.
* :func:`record_dataset`: flies episodes and records (policy features, expert action as a
  policy output) pairs as a :class:`Dataset`; with ``behaviour`` (a function of the
  features) the drones fly that policy instead and the expert only labels (DAgger).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from pettingzoo.utils.wrappers import BaseParallelWrapper

from controllers.base import Controller, check_params, field
from controllers.feedforward import shared_smooth_plan
from controllers.rl.spaces import ActionSpec, FeatureSpec, encode_action, features_batch
from mapf_envs import actions as act
from mapf_envs.observations import ReferenceTable
from planners.plan import Plan


class LeadVelocity(Controller):
    """Feed-forward + proportional velocity along the smoothed plan (module docstring)."""

    action_type = "velocity"
    name = "lead_velocity"

    def __init__(
        self,
        plan: Plan,
        agent: int | str,
        gain: float = 1.0,
        advance: float = 0.1,
        window: float = 1.0,
        yaw_gain: float = 1.0,
        max_speed: float = 1.0,
    ) -> None:
        super().__init__(plan, agent)
        check_params(
            "LeadVelocity",
            gain=gain,
            advance=advance,
            window=window,
            yaw_gain=yaw_gain,
            max_speed=max_speed,
        )
        self.gain, self.advance, self.yaw_gain, self.max_speed = gain, advance, yaw_gain, max_speed
        self.trajectory = shared_smooth_plan(plan, window)[self.index]

    def act(self, obs, t: float) -> np.ndarray:
        """Velocity action: smoothed-plan velocity plus ``gain`` * position error (m/s, clipped to
        +-max_speed), yaw rate toward yaw 0 (rad/s, +-1)."""
        ta = t + self.advance
        p, v = self.trajectory.position(ta), self.trajectory.velocity(ta)
        cmd = np.clip(v + self.gain * (p - field(obs, "est_pos")), -self.max_speed, self.max_speed)
        yaw_rate = float(np.clip(-self.yaw_gain * field(obs, "rpy")[2], -1.0, 1.0))
        return np.array([*cmd, yaw_rate])


def _controller_cls(controller: str | type[Controller]) -> type[Controller]:
    if isinstance(controller, str):
        if controller == LeadVelocity.name:
            return LeadVelocity
        from controllers import CONTROLLERS

        try:
            return CONTROLLERS[controller]
        except KeyError:
            raise ValueError(
                f"unknown expert {controller!r}; known: lead_velocity, {', '.join(CONTROLLERS)}"
            ) from None
    return controller


class ExpertInfoWrapper(BaseParallelWrapper):
    """Adds the expert's action to every agent's info (module docstring); ``controller``
    a registry name, ``"lead_velocity"`` or a Controller class, ``params`` its keywords."""

    def __init__(self, env, controller: str | type[Controller] = "lead_velocity", **params) -> None:
        super().__init__(env)
        self.controller_cls = _controller_cls(controller)
        raw = env.unwrapped
        if self.controller_cls.action_type != raw.action_type:
            raise ValueError(
                f"the expert {self.controller_cls.__name__} flies "
                f"{self.controller_cls.action_type!r}, the env "
                f"{raw.action_type!r}"
            )
        self.params = params
        self.experts: dict[str, Controller] = {}

    def _label(self, obs: dict, infos: dict) -> dict:
        raw = self.env.unwrapped
        for a, o in obs.items():
            if a not in infos:
                continue
            si = np.asarray(self.experts[a].act(o, infos[a]["plan_time"]), dtype=float)
            si = np.clip(si, raw._act_low, raw._act_high)
            infos[a]["expert_action_si"] = si
            infos[a]["expert_action"] = (
                act.normalize(si, raw._act_low, raw._act_high).astype(np.float32)
                if raw.normalize_actions
                else si.astype(np.float32)
            )
        return infos

    def reset(self, seed: int | None = None, options: dict | None = None):
        """PettingZoo reset: reset the env, build one expert per agent; infos carry the experts'
        actions."""
        obs, infos = self.env.reset(seed=seed, options=options)
        plan = self.env.unwrapped.plan
        self.experts = {
            a: self.controller_cls(plan, a, **self.params)
            for a in self.env.unwrapped.possible_agents
        }
        for c in self.experts.values():
            c.reset()
        return obs, self._label(obs, infos)

    def step(self, actions: dict):
        """PettingZoo step: step the env; infos carry the experts' actions for the new
        observations."""
        obs, rew, term, trunc, infos = self.env.step(actions)
        return obs, rew, term, trunc, self._label(obs, infos)


@dataclass
class Dataset:
    """Recorded (features, expert output) pairs: ``obs`` (M, F) and ``actions`` (M, d)
    float32 (policy features, expert actions as policy outputs in [-1, 1]),
    ``tracking_error`` (M,) m of the flown state, ``episode`` (M,) int; the specs say how
    the features and actions were made."""

    obs: np.ndarray
    actions: np.ndarray
    tracking_error: np.ndarray
    episode: np.ndarray
    features: FeatureSpec
    action: ActionSpec

    def __len__(self) -> int:
        return len(self.obs)

    def __add__(self, other: Dataset) -> Dataset:
        if other.features != self.features or other.action != self.action:
            raise ValueError("datasets of different feature/action specs")
        off = int(self.episode.max()) + 1 if len(self) else 0
        return Dataset(
            np.concatenate([self.obs, other.obs]),
            np.concatenate([self.actions, other.actions]),
            np.concatenate([self.tracking_error, other.tracking_error]),
            np.concatenate([self.episode, other.episode + off]),
            self.features,
            self.action,
        )

    def save(self, path: str | Path) -> None:
        """Write the dataset and its specs to a compressed ``.npz`` file."""
        import json

        np.savez_compressed(
            path,
            obs=self.obs,
            actions=self.actions,
            tracking_error=self.tracking_error,
            episode=self.episode,
            spec=json.dumps({"features": self.features.to_dict(), "action": self.action.to_dict()}),
        )

    @classmethod
    def load(cls, path: str | Path) -> Dataset:
        """Read a dataset written by :meth:`save`."""
        import json

        z = np.load(path)
        spec = json.loads(str(z["spec"]))
        return cls(
            z["obs"],
            z["actions"],
            z["tracking_error"],
            z["episode"],
            FeatureSpec.from_dict(spec["features"]),
            ActionSpec.from_dict(spec["action"]),
        )


class DatasetRecorder:
    """Accumulates (features, expert output) rows step by step; :meth:`dataset` stacks
    them."""

    def __init__(self, features: FeatureSpec, action: ActionSpec) -> None:
        self.features, self.action = features, action
        self._obs: list[np.ndarray] = []
        self._act: list[np.ndarray] = []
        self._err: list[np.ndarray] = []
        self._ep: list[np.ndarray] = []

    def add(
        self, feats: np.ndarray, expert_u: np.ndarray, errors: np.ndarray, episode: int
    ) -> None:
        """Rows of one step: features (n, F), expert outputs (n, d), errors (n,) m."""
        self._obs.append(np.asarray(feats, dtype=np.float32))
        self._act.append(np.asarray(expert_u, dtype=np.float32))
        self._err.append(np.asarray(errors, dtype=np.float32))
        self._ep.append(np.full(len(feats), episode, dtype=np.int32))

    def dataset(self) -> Dataset:
        """The rows recorded so far stacked into a :class:`Dataset`."""
        f, d = self.features.size, self.action.size
        cat = lambda xs, shape: np.concatenate(xs) if xs else np.zeros(shape, np.float32)  # noqa: E731
        return Dataset(
            cat(self._obs, (0, f)),
            cat(self._act, (0, d)),
            cat(self._err, (0,)),
            cat(self._ep, (0,)).astype(np.int32),
            self.features,
            self.action,
        )


def record_dataset(
    scenarios: Sequence[str],
    episodes: int,
    expert: str | type[Controller] = "lead_velocity",
    expert_params: dict | None = None,
    features: FeatureSpec | None = None,
    action: ActionSpec | None = None,
    behaviour: Callable[[np.ndarray], np.ndarray] | None = None,
    seed: int = 0,
    env_options: dict | None = None,
    start_jitter: float = 0.0,
) -> Dataset:
    """Fly ``episodes`` episodes (scenarios in turn, seeds ``seed + k``) and record every
    live agent's features and the expert's action as a policy output. The drones fly the
    expert, or ``behaviour`` (features (n, F) -> outputs (n, d)) when given (DAgger).
    ``start_jitter`` (m): the first ``start_jitter / 0.5`` s fly a random constant
    velocity offset so the data covers recoveries from larger errors too."""
    import mapf_envs
    from controllers.rl.spaces import decode_action
    from controllers.rl.vec import TRAIN_ENV_OPTIONS

    features = features or FeatureSpec()
    action = action or ActionSpec("velocity")
    rec = DatasetRecorder(features, action)
    rng = np.random.default_rng(seed)
    opts = {**TRAIN_ENV_OPTIONS, **(env_options or {}), "normalize_actions": False}
    envs: dict[str, ExpertInfoWrapper] = {}
    try:
        for k in range(episodes):
            sc = scenarios[k % len(scenarios)]
            if sc not in envs:
                par = mapf_envs.parallel_env(scenario=sc, action=action.action_type, **opts)
                envs[sc] = ExpertInfoWrapper(par, expert, **(expert_params or {}))
            env = envs[sc]
            obs, infos = env.reset(seed=seed + k)
            raw = env.unwrapped
            table = ReferenceTable.from_plan(raw.plan)
            kick = rng.normal(0.0, 1.0, (raw.n, action.size)) * 0.5
            kick_steps = int(round(start_jitter / 0.5 * raw.control_hz))
            step = 0
            while env.agents:
                live = env.agents
                t = infos[live[0]]["plan_time"]
                flat = np.stack([obs[a] for a in live])
                idx = [raw._index[a] for a in live]
                feats = _rows(features, flat, table, t, idx)
                ref = np.stack([infos[a]["ref_pos"] for a in live])
                u_exp = encode_action(
                    action, np.stack([infos[a]["expert_action_si"] for a in live]), ref
                )
                err = np.array([infos[a]["tracking_error"] for a in live])
                rec.add(feats, u_exp, err, k)
                u = behaviour(feats) if behaviour is not None else u_exp
                if step < kick_steps:
                    u = np.clip(u + kick[idx], -1.0, 1.0)
                si = decode_action(action, u, ref)
                si = np.clip(si, raw._act_low, raw._act_high)
                obs, _, _, _, infos = env.step(dict(zip(live, si)))
                step += 1
    finally:
        for e in envs.values():
            e.close()
    return rec.dataset()


def _rows(
    spec: FeatureSpec, flat: np.ndarray, table: ReferenceTable, t: float, idx: list[int]
) -> np.ndarray:
    """Features of a subset of agents (some crashed): the preview rows of ``idx``."""
    sub = ReferenceTable(table.times[idx], table.pos[idx], table.vel[idx])
    return features_batch(spec, flat, sub, t)
