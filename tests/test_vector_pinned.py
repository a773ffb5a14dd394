"""The vector env's outputs pinned to the last bit: every array of ``step`` (observations,
rewards, terminations, truncations, every info, the final observations and infos of
autoreset worlds) over episodes with crashes, dead slots and autoresets. The digests were
taken before the step was fused into one compiled call: a speed-up must not move one bit."""

from __future__ import annotations

import hashlib

import numpy as np
import pytest

import mapf_envs

# (action, start, options) -> digest prefix
PINNED = {
    ("velocity", "hover", 120, ()): "5443ca736cee0a25",
    ("velocity", "hover", 120, (("end_on_crash", True),)): "ec4d30143258ff9b",
    ("position", "floor", 30, (("normalize_actions", True),)): "6c7498b3e0f7f95c",
}


def _update(h, key: str, v) -> None:
    if isinstance(v, dict):
        for k in sorted(v):
            _update(h, f"{key}.{k}", v[k])
        return
    a = np.asarray(v)
    h.update(f"{key}:{a.dtype.str}:{a.shape}".encode())
    h.update(np.ascontiguousarray(a).tobytes())


def _digest(action: str, start: str, cycles: int, options: tuple) -> str:
    venv = mapf_envs.vector_env(3, scenario="arena-1", action=action, start=start,
                                max_cycles=cycles, clip_actions=True, **dict(options))  # fmt: skip
    n = venv.n
    rng = np.random.default_rng(0)
    h = hashlib.sha256()
    obs, infos = venv.reset(seed=2)
    _update(h, "obs", obs)
    _update(h, "infos", infos)
    for _ in range(140 if action == "velocity" else 70):
        a = venv.reference_actions()
        a[n:] += rng.normal(0.0, 0.3, a[n:].shape).astype(np.float32)  # noisy, clipped
        if action == "velocity":
            a[n + 1] = [0.0, 0.0, 1.0, 0.0]  # world 1, agent 1 leaves the arena (~step 105)
        out = venv.step(a)
        for name, v in zip(("obs", "rew", "term", "trunc", "infos"), out):
            _update(h, name, v)
    venv.close()
    return h.hexdigest()[:16]


@pytest.mark.parametrize(
    "case", sorted(PINNED, key=repr), ids=lambda c: f"{c[0]}-{c[1]}-{len(c[3])}"
)
def test_vector_outputs_are_pinned_bit_for_bit(case):
    assert _digest(*case) == PINNED[case]


if __name__ == "__main__":
    for c in sorted(PINNED, key=repr):
        print(repr(c), _digest(*c))
