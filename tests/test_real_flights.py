"""Whole flights through real.parallel_env over cflib and the simulated link: the paper's
BHL and BLL on arena-1 against the same scenario in mapf_envs, and the fault responses.

Tolerance of the comparison: the mean tracking error (estimate vs plan, all agents) of
the flight through cflib is within 0.04 m of the mapf_envs flight with the same
controller, seed and Loco model, and the max within 0.25 m (single 10 ms Loco outliers;
real time on a loaded machine adds a few ms of jitter). Measured: BLL 0.155 vs 0.154 m,
BHL 0.151 vs 0.150 m mean.
"""

from __future__ import annotations

import time

import numpy as np
import pytest

pytest.importorskip("cflib")

import controllers  # noqa: E402
import real  # noqa: E402
from controllers import bench  # noqa: E402
from mapf_envs.metrics import FlightLog, flight_metrics  # noqa: E402
from mapf_envs.scenarios import get_scenario  # noqa: E402
from real.fleet_config import sim_fleet  # noqa: E402
from real.recorder import load_events  # noqa: E402

SCENARIO = "arena-1"
MARGIN = 1.0  # s of episode after the makespan (keeps the CI flights short)


def _world(seed=0):
    sc = get_scenario(SCENARIO)
    floor = sc.start_positions().copy()
    floor[:, 2] = 0.0
    return sc, real.simlink.configure(n_drones=sc.n_agents, starts=floor, seed=seed)


def _fly(ctrl_name, tmp_path, inject=None, **safety):
    """One flight; ``inject(world, plan_time)`` is called every step. Returns (env, infos,
    world)."""
    from real.safety import SafetyLimits

    sc, world = _world()
    fleet = sim_fleet(sc.agents, sc.arena, SafetyLimits(**safety))
    cls = controllers.CONTROLLERS[ctrl_name]
    env = real.parallel_env(fleet, scenario=SCENARIO, action=cls.action_type,
                            log_dir=tmp_path, log_name=ctrl_name, time_margin=MARGIN)  # fmt: skip
    obs, infos = env.reset(seed=0)
    ctrls = {a: cls(env.unwrapped.plan, a) for a in env.agents}
    while env.agents:
        t = infos[env.agents[0]]["plan_time"]
        if inject is not None:
            inject(world, t)
        obs, _, _, _, infos = env.step({a: ctrls[a].act(obs[a], infos[a]["plan_time"])
                                        for a in env.agents})  # fmt: skip
    env.close()
    return env, infos, world


def _all_down(world, timeout=4.0):
    end = time.time() + timeout
    while time.time() < end:
        if not world.status().motors_on.any():
            return True
        time.sleep(0.05)
    return False


@pytest.fixture(autouse=True)
def _clean_world():
    yield
    real.simlink.shutdown()


@pytest.mark.parametrize("ctrl", ["bhl", "bll"])
def test_flight_matches_simulation(ctrl, tmp_path):
    env, infos, world = _fly(ctrl, tmp_path)
    assert not any(i["crashed"] for i in infos.values()), infos
    npz, js = env.unwrapped.last_log
    log = FlightLog.load(npz)  # the benchmark's format
    real_m = flight_metrics(log)
    _, sim_m, _ = bench.run_episode(ctrl, SCENARIO, seed=0, physics="numpy",
                                    env_options={"time_margin": MARGIN})  # fmt: skip
    assert abs(real_m.avg_error - sim_m.avg_error) < 0.04, (real_m.avg_error, sim_m.avg_error)
    assert abs(real_m.max_error - sim_m.max_error) < 0.25, (real_m.max_error, sim_m.max_error)
    assert np.median(np.diff(log.times)) == pytest.approx(0.01, abs=0.002)  # 10 ms samples
    kinds = {e.kind for e in load_events(js)}
    assert {"connect", "estimator", "arm", "land"} <= kinds
    assert _all_down(world)
    assert np.all(world.truth().pos[:, 2] < 0.1)
    assert world.lag < 0.5


def _fault_flight(tmp_path, ctrl, when, **faults):
    drone = faults.pop("drone", 1)
    done = []

    def inject(world, t):
        if t >= when and not done:
            world.set_faults(drone, **faults)
            done.append(t)

    env, infos, world = _fly(ctrl, tmp_path, inject=inject)
    events = load_events(env.unwrapped.last_log[1])
    return env, infos, world, events


@pytest.mark.parametrize(
    "fault, ctrl, expect",
    [
        ({"log_stalled": True}, "bhl", "no estimate"),
        ({"vbat": 3.0}, "bhl", "low battery"),
        ({"latency": 0.2}, "bll", "latency"),
        ({"link_down": True}, "bll", "no estimate"),
    ],
)  # fmt: skip
def test_fault_lands_everyone_with_an_event(fault, ctrl, expect, tmp_path):
    env, infos, world, events = _fault_flight(tmp_path, ctrl, 0.5, **fault)
    safety = [e for e in events if e.kind == "safety"]
    assert any(expect in e.text for e in safety), safety
    assert all(i["crashed"] and i["crash_reason"].startswith("abort:") for i in infos.values())
    # every drone landed, or (a lost link while streaming) stopped by the watchdog
    assert _all_down(world, timeout=4.0)
    assert np.all(world.truth().pos[:, 2] < 0.1)
    if fault.get("link_down"):
        assert any("watchdog" in t for _, i, t in world.events() if i == 1)


def test_packet_loss_is_survived_and_logged(tmp_path):
    env, infos, world, events = _fault_flight(tmp_path, "bll", 0.2, loss=0.4)
    assert any(e.kind == "link" and "degraded" in e.text for e in events), events
    assert not any(i["crashed"] for i in infos.values())
    assert _all_down(world)
