"""The simulated Crazyflie fleet: firmware emulation + positioning + physics, vectorized.

```python
fleet = Fleet(n_drones=10, physics="numpy", rate_hz=500, localization="lps", seed=0)
fleet.send({0: Takeoff(0.5, 2.0), 3: GoTo(1.0, 0.5, 0.8, 0.0, duration=2.0)})
fleet.step(0.5)                       # simulated seconds, a whole number of physics steps
fleet.truth().pos, fleet.estimate().pos, fleet.status().crashed
fleet.close()
```

Each physics step (``1 / rate_hz`` s) runs, for all drones at once:
positioning estimate (:mod:`~mapf_envs.sim.positioning`, refreshed at ``lps.update_hz``)
-> firmware tick (:mod:`~mapf_envs.sim.firmware`: commander, watchdog, high-level
commander, PID cascade, mixer -> PWM) -> motor model (PWM -> force ``pwm / 65535 * 0.12 N``
-> rpm ``sqrt(F / kf)`` -> first-order lag) -> forces (thrust, ground effect, drag, bounded
downwash, gravity) -> integration and contacts (numba, or PyBullet).

``physics="numpy"``: the whole block of steps of one ``step()`` call is ONE numba kernel
(no return to Python; the positioning noise for the block is drawn beforehand from the
fleet's Generator). ``n_worlds > 1`` (numpy only) splits the drones into that many
independent worlds of ``n_drones // n_worlds`` drones each (downwash and drone contacts
stay inside a world; each world may have its own obstacles and arena): B worlds of N
drones step in one compiled call (:mod:`~mapf_envs.sim.step`).
``physics="pybullet"``: per step one numba call (estimate, firmware, motors, forces) and
the per-body PyBullet calls (see :mod:`~mapf_envs.sim.physics_pybullet`). Both backends
integrate identically: same commands give the same trajectories (tested: < 1e-6 m over a
3 s go_to flight with all effects on; the bound covers rounding differences only).

Commands (``send``) are validated as a whole before any is applied (``ValueError``:
unknown drone id, unknown command type, a limit of :class:`FleetLimits` exceeded); then
they are submitted in dict order at the current time. A crashed drone (floor impact,
obstacle, other drone, leaving the arena) is locked by the firmware (motors off), falls
and lies on the floor; it is reported by :meth:`status` and never affects the numbers of
the others. ``set_rpm`` is the low-level research path: rotor-speed commands that bypass
the firmware (the motor lag still applies).

Determinism: all randomness comes from ``numpy.random.default_rng(seed)``; the same seed
and the same calls give bit-identical trajectories, and cutting the same simulated time
into different ``step()`` calls gives the same result too.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from mapf_envs.commands import (
    Dispatch,
    FullStateSetpoint,
    GoTo,
    HighLevelStop,
    Land,
    NotifyStop,
    PositionSetpoint,
    RpmSetpoint,
    StartTrajectory,
    StopSetpoint,
    Takeoff,
    UploadTrajectory,
    VelocitySetpoint,
    goto_peak_speed,
    group,
)
from mapf_envs.sim.firmware import MOTOR_POSITIONS, MOTOR_SPIN, Firmware, FirmwareConfig
from mapf_envs.sim.params import CrazyflieParams, EffectFlags
from mapf_envs.sim.physics_numpy import REASON_NAMES, NumpyPhysics
from mapf_envs.sim.physics_pybullet import PyBulletPhysics
from mapf_envs.sim.positioning import (
    N_NOISE,
    LpsConfig,
    positioning_config,
    stationary_records,
    write_estimate_range,
)
from mapf_envs.sim.state import SimState
from mapf_envs.sim.step import (
    pybullet_absorb_prepare,
    pybullet_prepare,
    run_numpy_block,
    run_numpy_block_parallel,
)
from mapf_envs.vehicle import Estimate, FleetLimits, FleetStatus, State

__all__ = ["Estimate", "Fleet", "FleetLimits", "FleetStatus", "State"]


def default_starts(n: int, hovering: bool, spacing: float = 0.5) -> np.ndarray:
    """A row along x: drone i at (spacing (i + 1), spacing, 0), or z = 0.5 m if hovering."""
    starts = np.zeros((n, 3))
    starts[:, 0] = spacing * (np.arange(n) + 1)
    starts[:, 1] = spacing
    starts[:, 2] = 0.5 if hovering else 0.0
    return starts


class Fleet:
    """N simulated Crazyflies: firmware emulation + positioning + physics.

    Parameters (SI units):
        n_drones: number of drones (all worlds together).
        physics: ``"numpy"`` (numba, fused loop) or ``"pybullet"``.
        rate_hz: physics and firmware tick rate (default 500 Hz).
        localization: ``"lps"`` (Loco positioning model, ``lps``) or ``"perfect"``.
        seed: seed of the one ``numpy.random.Generator`` all noise comes from.
        starts: (N, 3) m start positions (default: :func:`default_starts`). Drones on the
            floor rest with their centre at half the collision height (0.0125 m).
        obstacles: (M, 2, 3) axis-aligned boxes (min corner, max corner), m, shared by all
            worlds; or per world a sequence of ``n_worlds`` box arrays (M_w, 2, 3) (or one
            (n_worlds, M, 2, 3) array). A crash's ``crash_other`` counts boxes within the
            drone's world.
        arena: optional ((xmin, ymin, zmin), (xmax, ymax, zmax)), or (n_worlds, 2, 3) one
            per world; leaving it is a crash.
        effects, params, lps, firmware, limits: configuration dataclasses.
        hovering: start airborne at ``starts``, rotors at hover speed, the high-level
            commander holding position (else on the floor, motors off).
        n_worlds: independent worlds (numpy physics only), ``n_drones`` must divide.
        parallel: step the worlds on numba's threads (``prange`` over worlds; bit-identical
            to the serial kernel). Default (None): when ``n_worlds > 1`` and numba has more
            than one thread (``numba.set_num_threads`` / ``NUMBA_NUM_THREADS``).
    """

    def __init__(
        self,
        n_drones: int = 10,
        physics: str = "pybullet",
        rate_hz: float = 500,
        localization: str = "lps",
        seed: int | None = 0,
        starts: np.ndarray | None = None,
        obstacles: np.ndarray | None = None,
        arena=None,
        effects: EffectFlags | None = None,
        params: CrazyflieParams | None = None,
        lps: LpsConfig | None = None,
        hovering: bool = False,
        firmware: FirmwareConfig | None = None,
        limits: FleetLimits | None = None,
        n_worlds: int = 1,
        parallel: bool | None = None,
    ) -> None:
        if not (isinstance(n_drones, (int, np.integer)) and n_drones >= 1):
            raise ValueError(f"n_drones must be an int >= 1, got {n_drones!r}")
        if physics not in ("numpy", "pybullet"):
            raise ValueError(f"physics must be 'numpy' or 'pybullet', got {physics!r}")
        if localization not in ("lps", "perfect"):
            raise ValueError(f"localization must be 'lps' or 'perfect', got {localization!r}")
        if not (math.isfinite(rate_hz) and rate_hz >= 100.0):
            raise ValueError(f"rate_hz must be >= 100, got {rate_hz!r}")
        if not (isinstance(n_worlds, (int, np.integer)) and n_worlds >= 1):
            raise ValueError(f"n_worlds must be an int >= 1, got {n_worlds!r}")
        if n_drones % n_worlds:
            raise ValueError(f"n_drones ({n_drones}) must be a multiple of n_worlds ({n_worlds})")
        if n_worlds > 1 and physics != "numpy":
            raise ValueError("n_worlds > 1 needs physics='numpy'")
        n = int(n_drones)
        self.n = n
        self.n_worlds = int(n_worlds)
        if parallel is None:
            parallel = self.n_worlds > 1 and numba.get_num_threads() > 1
        self.parallel = bool(parallel) and physics == "numpy"
        self.physics_name = physics
        self.rate_hz = float(rate_hz)
        self.dt = 1.0 / self.rate_hz
        self.params = params or CrazyflieParams()
        self.effects = effects or EffectFlags()
        self.limits = limits or FleetLimits()
        lps = lps or LpsConfig()
        if localization == "perfect" and not lps.perfect:
            lps = LpsConfig(**{**lps.__dict__, "perfect": True})
        self.lps = lps
        spu = self.rate_hz / lps.update_hz
        if abs(spu - round(spu)) > 1e-9 or round(spu) < 1:
            raise ValueError(
                f"lps.update_hz ({lps.update_hz}) must divide rate_hz ({self.rate_hz})"
            )
        self._spu = int(round(spu))
        self.rng = np.random.default_rng(seed)

        per_world = n // self.n_worlds
        if starts is None:
            starts = np.tile(default_starts(per_world, hovering), (self.n_worlds, 1))
        starts = np.array(starts, dtype=float)
        if starts.shape != (n, 3) or not np.all(np.isfinite(starts)):
            raise ValueError(f"starts must be finite with shape ({n}, 3), got {starts.shape}")
        if hovering and np.any(starts[:, 2] <= self.params.collision_height):
            raise ValueError("hovering=True needs starts above the floor")

        common = dict(
            rate_hz=self.rate_hz,
            params=self.params,
            effects=self.effects,
            obstacles=obstacles,
            arena=arena,
            motor_positions=MOTOR_POSITIONS,
            motor_torque_sign=MOTOR_SPIN,
        )
        if physics == "numpy":
            world = np.repeat(np.arange(self.n_worlds), per_world)
            self.physics: NumpyPhysics | PyBulletPhysics = NumpyPhysics(
                starts, world=world, **common
            )
        else:
            self.physics = PyBulletPhysics(starts, **common)
        body = self.physics.state
        if hovering:
            body.rpm[:] = self.params.hover_rpm

        self.firmware = Firmware(n, config=firmware or FirmwareConfig(rate_hz=self.rate_hz))
        if abs(self.firmware.config.rate_hz - self.rate_hz) > 1e-9:
            raise ValueError("firmware.rate_hz must equal rate_hz (one tick per physics step)")
        self.firmware.reset(body.pos, np.zeros(n), np.full(n, bool(hovering)))

        self._lps_config = positioning_config(lps, self._spu)
        self._positioning = stationary_records(n, lps, self.rng)
        write_estimate_range(self.physics.body, self._positioning, lps.perfect, True, 0, n)
        # drones on the floor: the HL has saved the estimate as its last setpoint (as at
        # every 100 Hz tick of an idle planner), so a first Takeoff plans from it
        idle = ~np.full(n, bool(hovering))
        self.firmware.state["hl_pos"][idle] = self._positioning["est"][idle, 0:3]
        self.firmware.state["hl_vel"][idle] = self._positioning["est"][idle, 3:6]
        self.firmware.state["hl_yaw"][idle] = self._positioning["est"][idle, 8]
        # views into the records (written in place by the kernels)
        self._est = self._positioning["est"]
        self._pwm = self.firmware.state["pwm"]
        self._rpm_mode = self.physics.body["rpm_mode"]
        self._rpm_override = self.physics.body["rpm_override"]
        self._locked_crash = np.zeros(n, dtype=np.bool_)
        self.steps = 0
        self._closed = False
        self._sim = self._bind_state()

    def _bind_state(self) -> SimState:
        """The :class:`~mapf_envs.sim.state.SimState` of the fused steps: the record arrays
        by reference. The kernels update them in place; code that replaces one of them
        (instead of writing into it) must bind again (``self._sim = self._bind_state()``)."""
        ph = self.physics
        return SimState(
            ph.body, ph.contact, self._positioning, self.firmware.state, ph.work, ph.new_pose,
            ph.worlds, ph.boxes, ph.config, self._lps_config, self.firmware.config_record,
        )  # fmt: skip

    # ------------------------------------------------------------------ properties
    @property
    def time(self) -> float:
        """Simulated seconds since construction."""
        return self.steps * self.dt

    def truth(self) -> State:
        """Ground truth (copies)."""
        s = self.physics.state
        return State(s.pos.copy(), s.vel.copy(), s.quat.copy(), s.omega.copy())

    def estimate(self) -> Estimate:
        """The estimate the firmware used at the latest tick (copies)."""
        s = self.physics.state
        est = self._est
        return Estimate(est[:, 0:3].copy(), est[:, 3:6].copy(), s.quat.copy(), s.omega.copy())

    def status(self) -> FleetStatus:
        """Per-drone motors, lock, crash and contact status."""
        c = self.physics.contacts
        fw_on = self.firmware.motors_on & ~self._rpm_mode
        rpm_on = self._rpm_mode & (self._rpm_override > 0.0).any(axis=1)
        crash_time = np.where(c.crashed, c.crash_step * self.dt, np.nan)
        return FleetStatus(
            motors_on=(fw_on | rpm_on) & ~c.crashed,
            locked=self.firmware.locked.copy(),
            crashed=c.crashed.copy(),
            crash_reason=tuple(REASON_NAMES[int(r)] for r in c.reason),
            crash_time=crash_time,
            crash_other=c.other.copy(),
            contacts=c.contact.copy(),
            rpm_mode=self._rpm_mode.copy(),
        )

    # ------------------------------------------------------------------ commands
    def _check_id(self, drone) -> int:
        if isinstance(drone, bool) or not isinstance(drone, (int, np.integer)):
            raise ValueError(f"unknown drone id {drone!r}: expected an int in 0..{self.n - 1}")
        if not 0 <= drone < self.n:
            raise ValueError(f"unknown drone id {drone!r}: expected an int in 0..{self.n - 1}")
        return int(drone)

    def _check_command(self, drone: int, cmd) -> None:
        """ValueError naming the drone and the command when ``cmd`` is of no command type
        or exceeds a limit of :class:`FleetLimits` (or the rotors' speed range)."""
        if not _FLEET_INTAKE.handles(cmd):
            raise ValueError(f"drone {drone}: unknown command type {type(cmd).__name__}")
        check, _ = _FLEET_INTAKE[cmd]
        msg = check(self, drone, cmd)
        if msg:
            raise ValueError(f"drone {drone}: {type(cmd).__name__} {msg}")

    def send(self, commands: dict) -> None:
        """Submit ``{drone_id: command}`` at the current time (all validated first).

        A drone driven by rotor speeds (:class:`~mapf_envs.commands.RpmSetpoint` or
        ``set_rpm``) returns to firmware control when it gets any other command. Commands
        to locked or crashed drones are refused by the firmware (its ``events``).
        """
        if not isinstance(commands, dict):
            raise ValueError(f"send() takes a dict {{drone_id: command}}, got {type(commands)}")
        checked = []
        for drone, cmd in commands.items():
            i = self._check_id(drone)
            self._check_command(i, cmd)
            checked.append((i, cmd))
        for i, cmd in checked:
            _FLEET_INTAKE[cmd][1](self, i, cmd)

    def _to_firmware(self, i: int, cmd) -> None:
        self._rpm_mode[i] = False
        self.firmware.submit(i, cmd, self.time, self._est)

    def _to_rotors(self, i: int, cmd: RpmSetpoint) -> None:
        self._rpm_mode[i] = True
        self._rpm_override[i] = cmd.rpm

    def set_rpm(self, rpm: dict) -> None:
        """Low-level path: ``{drone_id: (4,) rpm}`` rotor-speed commands for M1..M4 that
        bypass the firmware (held until changed; the motor lag still applies), or
        ``{drone_id: None}`` to hand the drone back to the firmware. Speeds must lie in
        [0, params.max_rpm] (19487 rpm, the 0.12 N motor limit). The firmware keeps
        ticking meanwhile (its watchdog may lock it: a drone handed back may be locked).
        The same as sending :class:`~mapf_envs.commands.RpmSetpoint` commands.
        """
        if not isinstance(rpm, dict):
            raise ValueError("set_rpm() takes a dict {drone_id: (4,) rpm or None}")
        checked = []
        for drone, value in rpm.items():
            i = self._check_id(drone)
            if value is None:
                checked.append((i, None))
                continue
            arr = np.asarray(value, dtype=float)
            if arr.shape != (4,) or not np.all(np.isfinite(arr)):
                raise ValueError(f"drone {i}: rpm must be 4 finite values, got {value!r}")
            if _rpm_range_error(self, arr):
                raise ValueError(f"drone {i}: {_rpm_range_error(self, arr)}")
            checked.append((i, RpmSetpoint(*(float(v) for v in arr))))
        for i, cmd in checked:
            if cmd is None:
                self._rpm_mode[i] = False
            else:
                self._to_rotors(i, cmd)

    # ------------------------------------------------------------------ time
    def steps_for(self, seconds: float) -> int:
        """Number of physics steps in ``seconds``; ValueError unless it is whole (to 1e-6)."""
        k = float(seconds) * self.rate_hz
        if not math.isfinite(k) or k < 0.0:
            raise ValueError(f"step() needs a finite duration >= 0 s, got {seconds!r}")
        kr = round(k)
        if abs(k - kr) > 1e-6:
            raise ValueError(
                f"step({seconds}) is not a whole number of physics steps of {self.dt} s "
                f"({k:.6f}); pass a multiple of 1 / rate_hz"
            )
        return int(kr)

    def step(self, seconds: float) -> None:
        """Advance ``seconds`` of simulated time: a whole number of physics steps, else
        ValueError (nothing is rounded away silently)."""
        self.step_n(self.steps_for(seconds))

    def step_n(self, k: int) -> None:
        """Advance ``k`` physics steps."""
        if self._closed:
            raise RuntimeError("Fleet is closed")
        k = int(k)
        if k <= 0:
            return
        n_upd = 0
        if not self.lps.perfect:
            n_upd = (self.steps + k - 1) // self._spu - (self.steps - 1) // self._spu
        if n_upd:
            noise = self.rng.standard_normal((n_upd, self.n, N_NOISE))
        else:  # draw nothing: the stream must not depend on how time is cut into calls
            noise = np.zeros((1, self.n, N_NOISE))
        if self.physics_name == "numpy":
            self._run_numpy(k, noise)
        else:
            self._run_pybullet(k, noise)
        self.steps += k
        self._after_block()

    def _run_numpy(self, k: int, noise: np.ndarray) -> None:
        kernel = run_numpy_block_parallel if self.parallel else run_numpy_block
        kernel(self._sim, k, self.steps, noise)
        self.physics.steps += k

    def _run_pybullet(self, k: int, noise: np.ndarray) -> None:
        """``k`` steps: per step the PyBullet calls (``push``) and one numba call that
        absorbs the poses and, in free flight, prepares the next step's wrenches."""
        ph = self.physics
        sim = self._sim
        step0 = self.steps
        u = pybullet_prepare(sim, step0, 0, noise)
        push = ph.push
        absorb_prepare = pybullet_absorb_prepare
        for j in range(k):
            push()
            # absorb step j and, unless a drone is near a contact, prepare step j + 1
            more = j + 1 < k
            u, n_near = absorb_prepare(sim, more, step0 + j + 1, u, noise)
            if n_near != 0:
                ph.after_absorb(n_near)
                if more:
                    u = pybullet_prepare(sim, step0 + j + 1, u, noise)

    def _after_block(self) -> None:
        """Lock the firmware of newly crashed drones; collect firmware events."""
        self.firmware.poll_events()
        crashed = self.physics.contacts.crashed
        new = crashed & ~self._locked_crash
        for i in np.flatnonzero(new):
            reason = REASON_NAMES[int(self.physics.contacts.reason[i])]
            t = float(self.physics.contacts.crash_step[i]) * self.dt
            self.firmware.lock(int(i), t, f"crash ({reason})")
            self._locked_crash[i] = True
            self._rpm_mode[i] = False

    def close(self) -> None:
        """Release the physics backend (idempotent)."""
        if not self._closed and isinstance(self.physics, PyBulletPhysics):
            self.physics.close()
        self._closed = True

    def __enter__(self) -> Fleet:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


# ----------------------------------------------------------------------------------------
# command intake: one table, command type -> (check, apply). A check returns '' or what is
# wrong (the caller prefixes "drone i: <Command>").


def _no_check(fleet: Fleet, drone: int, cmd) -> str:
    return ""


def _duration_error(lim: FleetLimits, cmd) -> str:
    if cmd.duration > lim.max_duration:
        return f"duration {cmd.duration} s exceeds max_duration {lim.max_duration} s"
    return ""


def _check_vertical(fleet: Fleet, drone: int, cmd: Takeoff | Land) -> str:
    lim = fleet.limits
    msg = _duration_error(lim, cmd)
    if not msg and not 0.0 <= cmd.height <= lim.max_height:
        msg = f"height {cmd.height} m outside [0, {lim.max_height}] m"
    return msg


def _check_goto(fleet: Fleet, drone: int, cmd: GoTo) -> str:
    lim = fleet.limits
    msg = _duration_error(lim, cmd)
    if msg:
        return msg
    target = np.array([cmd.x, cmd.y, cmd.z])
    if np.any(np.abs(target) > lim.max_abs_position):
        return f"target beyond max_abs_position {lim.max_abs_position} m"
    dist = float(np.linalg.norm(target if cmd.relative else target - fleet._est[drone, 0:3]))
    peak = goto_peak_speed(dist, cmd.duration, cmd.linear)
    if peak > lim.max_speed:
        return f"peak speed {peak:.2f} m/s exceeds max_speed {lim.max_speed} m/s"
    return ""


def _check_position(fleet: Fleet, drone: int, cmd: PositionSetpoint) -> str:
    lim = fleet.limits
    if max(abs(cmd.x), abs(cmd.y), abs(cmd.z)) > lim.max_abs_position:
        return f"target beyond max_abs_position {lim.max_abs_position} m"
    return ""


def _check_velocity(fleet: Fleet, drone: int, cmd: VelocitySetpoint) -> str:
    lim = fleet.limits
    if math.sqrt(cmd.vx**2 + cmd.vy**2 + cmd.vz**2) > lim.max_speed:
        return f"speed exceeds max_speed {lim.max_speed} m/s"
    if abs(cmd.yaw_rate) > lim.max_yaw_rate:
        return f"yaw rate exceeds max_yaw_rate {lim.max_yaw_rate} rad/s"
    return ""


def _check_full_state(fleet: Fleet, drone: int, cmd: FullStateSetpoint) -> str:
    lim = fleet.limits
    if max(abs(v) for v in cmd.pos) > lim.max_abs_position:
        return f"position beyond max_abs_position {lim.max_abs_position} m"
    if math.sqrt(sum(v * v for v in cmd.vel)) > lim.max_speed:
        return f"speed exceeds max_speed {lim.max_speed} m/s"
    if math.sqrt(sum(v * v for v in cmd.acc)) > lim.max_acceleration:
        return f"acceleration exceeds max_acceleration {lim.max_acceleration} m/s^2"
    if max(abs(cmd.roll_rate), abs(cmd.pitch_rate), abs(cmd.yaw_rate)) > lim.max_yaw_rate:
        return f"body rate exceeds max_yaw_rate {lim.max_yaw_rate} rad/s"
    return ""


def _rpm_range_error(fleet: Fleet, rpm) -> str:
    arr = np.asarray(rpm, dtype=float)
    if np.any(arr < 0.0) or np.any(arr > fleet.params.max_rpm):
        return f"rpm outside [0, {fleet.params.max_rpm:.0f}]"
    return ""


def _check_rpm(fleet: Fleet, drone: int, cmd: RpmSetpoint) -> str:
    return _rpm_range_error(fleet, cmd.rpm)


_FLEET_INTAKE: Dispatch[tuple] = Dispatch(
    "Fleet.send",
    {
        Takeoff: (_check_vertical, Fleet._to_firmware),
        Land: (_check_vertical, Fleet._to_firmware),
        GoTo: (_check_goto, Fleet._to_firmware),
        PositionSetpoint: (_check_position, Fleet._to_firmware),
        VelocitySetpoint: (_check_velocity, Fleet._to_firmware),
        FullStateSetpoint: (_check_full_state, Fleet._to_firmware),
        RpmSetpoint: (_check_rpm, Fleet._to_rotors),
        **group(
            (HighLevelStop, UploadTrajectory, StartTrajectory, StopSetpoint, NotifyStop),
            (_no_check, Fleet._to_firmware),
        ),
    },
)
