"""Flying the paper's arena with the plan as setpoints; the single-agent env and SB3."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

import mapf_envs
from mapf_envs.metrics import FlightLog, flight_metrics, summary_table
from mapf_envs.plots import plot_paths_3d, plot_positions, plot_tracking_error


def _fly(env, seed=0):
    env.reset(seed=seed)
    while env.agents:
        env.step(env.unwrapped.reference_actions())
    return env.unwrapped.flight_log()


def test_paper_arena_position_setpoints_reach_every_goal(tmp_path):
    """arena-1 on PyBullet, take-off from the floor, Loco positioning, position setpoints
    equal to the reference: every goal reached, no collision, a small error.
    Measured (seed 0): max error 0.21 m, avg 0.09 m (estimate vs plan)."""
    env = mapf_envs.parallel_env(scenario="arena-1", action="position", physics="pybullet")
    log = _fly(env)
    env.close()
    m = flight_metrics(log)
    assert m.success and m.crashes == 0 and m.collisions == 0
    assert m.max_error < 0.35 and m.avg_error < 0.15
    assert m.max_error_true < 0.6
    assert log.times[-1] == pytest.approx(env.unwrapped.episode_time, abs=0.03)
    print(summary_table([("position = reference", m)]))
    # the log goes to disk and back, and plots are written
    again = FlightLog.load(log.save(tmp_path / "flight.npz"))
    assert np.array_equal(again.est_pos, log.est_pos)
    assert flight_metrics(again) == m
    for fn in (plot_tracking_error, plot_positions, plot_paths_3d):
        out = fn(log, tmp_path / f"{fn.__name__}.png")
        assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


@pytest.mark.parametrize("action", ["velocity", "fullstate", "goto"])
def test_every_action_type_can_follow_the_plan(action):
    env = mapf_envs.parallel_env(scenario="arena-2", action=action, physics="numpy")
    m = flight_metrics(_fly(env, seed=1))
    assert m.success and m.collisions == 0 and m.max_error < 0.5


def test_single_agent_check_env():
    import gymnasium
    from gymnasium.utils.env_checker import check_env

    env = gymnasium.make(mapf_envs.GYM_ID, max_cycles=40)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        check_env(env.unwrapped, skip_render_check=True)
    obs, info = env.reset(seed=3)
    assert env.observation_space.contains(obs)
    assert info["plan_time"] == 0.0


def test_sb3_ppo_on_single_agent_env():
    pytest.importorskip("stable_baselines3")
    import gymnasium
    from stable_baselines3 import PPO

    env = gymnasium.make(mapf_envs.GYM_ID, scenario="arena-1", max_cycles=200)
    model = PPO("MlpPolicy", env, n_steps=512, batch_size=128, n_epochs=2, seed=0,
                device="cpu", verbose=0)  # fmt: skip
    model.learn(total_timesteps=2048)
    obs, _ = env.reset(seed=0)
    action, _ = model.predict(obs, deterministic=True)
    assert env.action_space.contains(action)


def test_sb3_ppo_through_supersuit():
    """PettingZoo's SB3 tutorial chain, verbatim: no wrapper of ours (episodes end by
    truncation and, with max_cycles=40, often; black_death needs the empty step)."""
    ss = pytest.importorskip("supersuit")
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import VecMonitor

    par = mapf_envs.parallel_env(
        scenario="arena-1", physics="numpy", start="hover", normalize_actions=True,
        clip_actions=True, max_cycles=40,
    )  # fmt: skip
    par = ss.black_death_v3(par)
    v = ss.pettingzoo_env_to_vec_env_v1(par)
    v = ss.concat_vec_envs_v1(v, 2, num_cpus=0, base_class="stable_baselines3")
    v = VecMonitor(v)
    model = PPO("MlpPolicy", v, n_steps=128, batch_size=128, n_epochs=1, device="cpu",
                verbose=0)  # fmt: skip
    model.learn(total_timesteps=1536)
    assert len(model.ep_info_buffer) >= 6  # several episodes ended and were reset
    v.close()
