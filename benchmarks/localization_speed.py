"""Cost of the onboard estimator: real-time factor of the Kalman filter over each positioning
system, for 10 drones whose truth comes at the 500 Hz physics rate.

Run: ``python benchmarks/localization_speed.py`` (about half a minute; ``--quick``: 10 s).

It prints, each the best of ``--repeat`` runs (the machine may be shared; compile time is
excluded, every configuration is warmed up first):

* ``fleet (statistical)``: ``Fleet(physics="numpy", localization="lps")``, today's
  statistical positioning model, stepped in 0.1 s chunks (physics + firmware emulation);
* ``ekf <system> @ <block>``: :class:`mapf_envs.sim.localization.Estimator` alone (IMU
  predict at 100 Hz, the system's updates at their rates, 1 kHz task loop) for drones
  flying slow circles, advanced in blocks of 10 ms / 100 ms / 500 ms of physics steps;
* ``fleet + loco-tdoa2 EKF @ 100 / 10 ms (predicted)``: the serial composition of the
  two, ``1 / (1 / fleet + 1 / ekf@block)``, against the target of >= 50x real time. (The
  Fleet does not call the estimator yet; this is what it will cost once it does, the
  fleet's own figure being that of 0.1 s steps.)

Real-time factor = simulated seconds / seconds of this process's CPU time
(``time.process_time``: one core, and robust to other processes sharing the machine);
``--wall`` uses wall-clock time instead.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from mapf_envs.commands import GoTo
from mapf_envs.sim import Fleet
from mapf_envs.sim.localization import SYSTEMS, Estimator

N_DRONES = 10
RATE_HZ = 500
DT = 1.0 / RATE_HZ
clock = time.process_time


def circle_truth(n: int, k: int, t0: float, rng_seed: int = 0):
    """(pos, vel, quat, omega) (k, n, ...) of drones on 0.3 m circles at 0.5 rad/s, level."""
    rng = np.random.default_rng(rng_seed)
    centre = rng.uniform(0.5, 1.5, (n, 3))
    t = t0 + DT * np.arange(1, k + 1)[:, None]
    w, r = 0.5, 0.3
    pos = centre[None] + np.stack([r * np.cos(w * t), r * np.sin(w * t), 0 * t], -1)
    vel = np.stack([-r * w * np.sin(w * t), r * w * np.cos(w * t), 0 * t], -1)
    vel = np.broadcast_to(vel, (k, n, 3)).copy()
    quat = np.zeros((k, n, 4))
    quat[..., 3] = 1.0
    return pos, vel, quat, np.zeros((k, n, 3))


def ekf_rtf(system: str, block_s: float, seconds: float) -> float:
    """Real-time factor of the estimator alone, advanced in blocks of ``block_s`` s."""
    k = int(round(block_s / DT))
    est = Estimator(system, N_DRONES)
    truth = circle_truth(N_DRONES, k, 0.0)
    est.reset(truth[0][0], rng=np.random.default_rng(1))
    est.advance(*truth, DT)  # warm up
    n_blocks = max(1, int(round(seconds / block_s)))
    t0 = clock()
    for _ in range(n_blocks):
        est.advance(*truth, DT)
    return n_blocks * block_s / (clock() - t0)


def fleet_rtf(seconds: float) -> float:
    """Real-time factor of the numpy fleet with the statistical positioning model."""
    fleet = Fleet(n_drones=N_DRONES, physics="numpy", rate_hz=RATE_HZ, localization="lps",
                  seed=0, hovering=True)  # fmt: skip
    fleet.step(0.02)
    start = fleet.truth().pos
    fleet.send({i: GoTo(*(start[i] + [0.2, 0.1, 0.1]), 0.0, duration=1.0) for i in range(10)})
    t0 = clock()
    for _ in range(max(1, int(round(seconds / 0.1)))):
        fleet.step(0.1)
    elapsed = clock() - t0
    fleet.close()
    return seconds / elapsed


def main() -> None:
    """Print the figures (see the module docstring)."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="short runs")
    ap.add_argument("--repeat", type=int, default=None, help="runs per figure (default 3, 2)")
    ap.add_argument("--wall", action="store_true", help="wall-clock instead of CPU time")
    args = ap.parse_args()
    global clock
    clock = time.perf_counter if args.wall else time.process_time
    repeat = args.repeat or (2 if args.quick else 3)
    seconds = 2.0 if args.quick else 5.0
    kind = "wall-clock" if args.wall else "CPU time"
    print(f"{N_DRONES} drones, physics at {RATE_HZ} Hz, best of {repeat} (real-time factor, "
          f"{kind})")  # fmt: skip
    fleet = max(fleet_rtf(seconds) for _ in range(repeat))
    print(f"  fleet (statistical)            {fleet:8.0f}x")
    ekf = {}
    for system in SYSTEMS:
        for block in (0.01, 0.1, 0.5):
            ekf[system, block] = max(ekf_rtf(system, block, seconds) for _ in range(repeat))
            print(f"  ekf {system:<11} @ {block * 1000:4.0f} ms   {ekf[system, block]:8.0f}x")
    for block in (0.1, 0.01):
        combined = 1.0 / (1.0 / fleet + 1.0 / ekf["loco-tdoa2", block])
        verdict = "ok" if combined >= 50 else "BELOW TARGET"
        print(f"  fleet + loco-tdoa2 EKF @ {block * 1000:3.0f} ms (predicted) {combined:6.0f}x "
              f"(target >= 50x: {verdict})")  # fmt: skip


if __name__ == "__main__":
    main()
