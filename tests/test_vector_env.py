"""The vector env (``mapf_envs.vector_env``) and the batched Fleet's per-world seeds and
resets it stands on: world w of a batch is what a one-world fleet / ParallelEnv seeded
like it would do, bit for bit (numpy physics)."""

from __future__ import annotations

import numpy as np
import pytest

from mapf_envs.commands import GoTo, Takeoff, VelocitySetpoint
from mapf_envs.sim import Fleet

PER = 3
SEEDS = [5, 7, 11]


def _starts(w: int, hover: bool = True) -> np.ndarray:
    s = np.zeros((PER, 3))
    s[:, 0] = 0.5 + 0.6 * np.arange(PER) + 0.05 * w
    s[:, 1] = 1.0 + 0.1 * w
    s[:, 2] = 0.8 if hover else 0.0
    return s


def _commands(w: int, t: int) -> dict:
    """A different command script per world (drone index within the world)."""
    if t == 0:
        return {0: GoTo(1.0 + 0.1 * w, 2.0, 1.0, 0.0, duration=2.0)}
    if t == 20:
        return {1: VelocitySetpoint(0.1 * (w + 1), 0.0, 0.05, 0.0)}
    return {}


def _fly_one(seed: int, w: int, steps: int) -> list[np.ndarray]:
    f = Fleet(PER, physics="numpy", seed=seed, starts=_starts(w), hovering=True)
    out = []
    for t in range(steps):
        f.send(_commands(w, t))
        f.step(0.02)
        out.append(np.concatenate([f.truth().pos, f.estimate().pos, f.truth().quat], axis=1))
    return out


def test_world_w_of_a_seeded_batch_is_a_one_world_fleet_bit_for_bit():
    b = len(SEEDS)
    starts = np.concatenate([_starts(w) for w in range(b)])
    batch = Fleet(PER * b, physics="numpy", seed=SEEDS, starts=starts, hovering=True, n_worlds=b)
    got = []
    for t in range(40):
        cmds = {}
        for w in range(b):
            cmds.update({w * PER + i: c for i, c in _commands(w, t).items()})
        batch.send(cmds)
        batch.step(0.02)
        got.append(
            np.concatenate([batch.truth().pos, batch.estimate().pos, batch.truth().quat], axis=1)
        )
    for w, seed in enumerate(SEEDS):
        want = _fly_one(seed, w, 40)
        for t in range(40):
            np.testing.assert_array_equal(got[t][w * PER : (w + 1) * PER], want[t])


def test_reset_worlds_restarts_one_world_and_leaves_the_others():
    b = len(SEEDS)
    starts = np.concatenate([_starts(w) for w in range(b)])
    batch = Fleet(PER * b, physics="numpy", seed=SEEDS, starts=starts, hovering=True, n_worlds=b)
    ref = Fleet(PER * b, physics="numpy", seed=SEEDS, starts=starts, hovering=True, n_worlds=b)
    for f in (batch, ref):
        f.send({0: Takeoff(1.2, 1.0), 4: VelocitySetpoint(0.2, 0.0, 0.0, 0.0)})
        f.step(0.5)
    batch.reset_worlds([1], _starts(1, hover=True)[None] + [0.2, 0.0, 0.1], [99], hovering=True)
    fresh = Fleet(PER, physics="numpy", seed=99, starts=_starts(1) + [0.2, 0.0, 0.1],
                  hovering=True)  # fmt: skip
    for f in (batch, ref, fresh):
        f.step(1.0)
    one = slice(PER, 2 * PER)
    others = np.r_[0:PER, 2 * PER : 3 * PER]
    # the other worlds never noticed; the reset world is a fresh fleet seeded 99 (hovering
    # with no command, its numbers do not depend on the absolute time)
    np.testing.assert_array_equal(batch.truth().pos[others], ref.truth().pos[others])
    np.testing.assert_array_equal(batch.estimate().pos[one], fresh.estimate().pos)
    np.testing.assert_array_equal(batch.truth().pos[one], fresh.truth().pos)
    # a floor reset lies on the floor, motors off, and can take off again
    batch.reset_worlds([2], _starts(2, hover=False)[None], [3], hovering=False)
    st = batch.status()
    assert not st.motors_on[2 * PER :].any() and np.all(batch.truth().pos[2 * PER :, 2] < 0.02)
    batch.send({2 * PER + i: Takeoff(0.5, 1.0) for i in range(PER)})
    batch.step(2.0)
    assert np.all(batch.truth().pos[2 * PER :, 2] > 0.35)  # airborne (Loco noise: +-0.1 m)


def test_load_worlds_continues_a_take_off_flown_elsewhere():
    b = 2
    starts = np.concatenate([_starts(w, hover=False) for w in range(b)])
    batch = Fleet(PER * b, physics="numpy", seed=[1, 2], starts=starts, n_worlds=b)
    src = Fleet(PER, physics="numpy", seed=8, starts=_starts(1, hover=False))
    src.send({i: Takeoff(0.6, 1.0) for i in range(PER)})
    src.step(0.6)  # mid-climb
    batch.step(3.0)  # the batch is elsewhere in time
    twin = Fleet(PER, physics="numpy", seed=8, starts=_starts(1, hover=False))
    twin.send({i: Takeoff(0.6, 1.0) for i in range(PER)})
    twin.step(0.6)
    batch.load_worlds([1], [src])
    batch.step(1.0)
    twin.step(1.0)
    np.testing.assert_allclose(batch.truth().pos[PER:], twin.truth().pos, atol=1e-9)


def test_per_world_seeds_are_checked():
    with pytest.raises(ValueError, match="one seed per world"):
        Fleet(6, physics="numpy", seed=[1, 2, 3], n_worlds=2)
    with pytest.raises(ValueError, match="one seed per world"):
        Fleet(6, physics="numpy", seed=1, n_worlds=2).load_worlds([0], [])
