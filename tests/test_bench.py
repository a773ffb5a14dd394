"""The benchmark runner (metric, aggregation, CSV, resume, determinism, Ray), the
protection-zone calibration and the ``mapf-envs bench`` command."""

from __future__ import annotations

import csv
import importlib.util
import math

import numpy as np
import pytest

import controllers
from controllers import bench
from controllers import calibration as cal
from mapf_envs.metrics import FlightLog, flight_metrics
from planners.geometry import Shape
from planners.plan import Plan

SHORT = {"max_cycles": 120}  # 2.4 s of plan time: enough for the CSV and determinism tests


def _plan() -> Plan:
    """Two agents: one flies 1 m along x in 1 s, the other hovers 1 m away."""
    w0 = np.array([[0.0, 0.0, 0.0, 1.0], [1.0, 1.0, 0.0, 1.0]])
    w1 = np.array([[0.0, 0.0, 2.0, 1.0], [1.0, 0.0, 2.0, 1.0]])
    return Plan(("cf_0", "cf_1"), (w0, w1), (Shape(0.2, 0.75),) * 2)


def _log(errors0, errors1, times=(0.0, 0.5, 1.0, 1.5)) -> FlightLog:
    """Estimates offset from the plan by the given errors (m) per sample: agent 0 along
    y, agent 1 along z."""
    plan = _plan()
    t = np.array(times)
    ref = np.stack([plan.position(i, t) for i in range(2)], axis=1)
    est = ref.copy()
    est[:, 0, 1] += errors0
    est[:, 1, 2] += errors1
    return FlightLog(times=t, est_pos=est, plan=plan, true_pos=est.copy())


def test_error_metric_and_aggregation_match_hand_values():
    logs = [_log([0.1, 0.2, 0.3, 0.0], [0.0, 0.0, 0.05, 0.05]),
            _log([0.4, 0.0, 0.0, 0.0], [0.1, 0.1, 0.1, 0.1])]  # fmt: skip
    rows = []
    for seed, log in enumerate(logs):
        m = flight_metrics(log)
        spec = bench.RunSpec("bhl", "synthetic", seed)
        extra = {"makespan": 1.0, "commands": {}, "crash_time": [math.nan] * 2}
        rows += bench.result_rows(spec, m, extra)
    # per agent and run: max over the samples, time average (uniform samples)
    assert [r["max_error"] for r in rows] == pytest.approx([0.3, 0.05, 0.4, 0.1])
    assert [r["avg_error"] for r in rows] == pytest.approx([0.15, 0.025, 0.1, 0.1])
    (s,) = bench.summarize(rows)
    assert s.runs == 2 and s.agent_runs == 4
    assert s.max_error == pytest.approx((0.3 + 0.05 + 0.4 + 0.1) / 4)
    assert s.worst_max_error == pytest.approx(0.4)
    assert s.avg_error == pytest.approx((0.15 + 0.025 + 0.1 + 0.1) / 4)
    assert s.success_rate == 1.0 and s.collisions == 0 and s.violations == 0
    # closest: second run, t = 0: dxy = 2 - 0.4 = 1.6 m over r_i + r_j = 0.4 m
    assert s.min_separation == pytest.approx(1.6 / 0.4)
    assert "0.213" in bench.summary_markdown([s])  # (0.3 + 0.05 + 0.4 + 0.1) / 4 = 0.2125


def _numbers(rows):
    """Rows without the wall time, NaN as None (so that equal rows compare equal)."""

    def clean(v):
        return None if isinstance(v, float) and math.isnan(v) else v

    return [{k: clean(v) for k, v in r.items() if k != "wall_time"} for r in rows]


def test_sweep_csv_one_row_per_run_and_agent_and_resume(tmp_path):
    out = tmp_path / "bench.csv"
    res = bench.sweep(["bll"], ["arena-1"], runs=2, out=out, jobs=1, env_options=SHORT,
                      progress=False)  # fmt: skip
    assert res.flown == 2 and res.skipped == 0 and not res.errors
    rows = bench.read_csv(out)
    assert len(rows) == 2 * 3  # runs x agents
    assert {(r["seed"], r["agent"]) for r in rows} == {
        (s, a) for s in (0, 1) for a in ("cf_0", "cf_1", "cf_2")
    }
    with open(out, newline="") as f:
        assert tuple(next(csv.reader(f))) == bench.CSV_FIELDS
    res2 = bench.sweep(["bll"], ["arena-1"], runs=3, out=out, jobs=1, env_options=SHORT,
                       resume=True, progress=False)  # fmt: skip
    assert res2.flown == 1 and res2.skipped == 2
    rows2 = bench.read_csv(out)
    assert len(rows2) == 3 * 3
    assert sorted({r["seed"] for r in rows2}) == [0, 1, 2]
    assert _numbers(rows2[:6]) == _numbers(rows)  # the finished runs were kept as they were
    assert len(res2.rows) == 9
    # overwrite starts the CSV over
    bench.sweep(["bll"], ["arena-1"], runs=1, out=out, jobs=1, env_options=SHORT, progress=False,
                overwrite=True)  # fmt: skip
    assert len(bench.read_csv(out)) == 3


def test_interrupted_sweep_keeps_finished_runs(tmp_path, monkeypatch):
    out = tmp_path / "bench.csv"
    real = bench.specs.run_spec

    def interrupt_second(spec):
        if spec.seed == 1:
            raise KeyboardInterrupt
        return real(spec)

    monkeypatch.setattr(bench.specs, "run_spec", interrupt_second)
    with pytest.raises(KeyboardInterrupt):
        bench.sweep(["bll"], ["arena-1"], runs=3, out=out, jobs=1, env_options=SHORT,
                    progress=False)  # fmt: skip
    assert {r["seed"] for r in bench.read_csv(out)} == {0}  # run 0 was flushed
    monkeypatch.setattr(bench.specs, "run_spec", real)
    res = bench.sweep(["bll"], ["arena-1"], runs=3, out=out, jobs=1, env_options=SHORT,
                      resume=True, progress=False)  # fmt: skip
    assert res.skipped == 1 and res.flown == 2 and len(bench.read_csv(out)) == 9


def test_sweep_is_deterministic_across_jobs(tmp_path):
    kw = dict(runs=2, env_options=SHORT, progress=False)
    one = bench.sweep(["bll", "vll"], ["arena-1"], jobs=1, **kw)
    two = bench.sweep(["bll", "vll"], ["arena-1"], jobs=2, out=tmp_path / "b.csv", **kw)
    assert len(one.rows) == 2 * 2 * 3
    assert _numbers(one.rows) == _numbers(two.rows)
    assert _numbers(bench.read_csv(tmp_path / "b.csv")) != []
    assert sorted(map(str, _numbers(bench.read_csv(tmp_path / "b.csv")))) == sorted(
        map(str, _numbers(two.rows))
    )
    # different seeds give different numbers (the test can fail)
    other = bench.sweep(["bll", "vll"], ["arena-1"], jobs=1, seed=7, **kw)
    assert [r["max_error"] for r in other.rows] != [r["max_error"] for r in one.rows]


@pytest.mark.skipif(importlib.util.find_spec("ray") is None, reason="Ray is not installed "
                    "(optional extra: pip install 'mapf-envs[ray]')")  # fmt: skip
def test_sweep_on_local_ray_matches_local():
    kw = dict(runs=2, env_options=SHORT, progress=False)
    local = bench.sweep(["bll"], ["arena-1"], jobs=1, **kw)
    on_ray = bench.sweep(["bll"], ["arena-1"], jobs=2, executor="ray", ray_address="local", **kw)
    assert not on_ray.errors
    assert _numbers(on_ray.rows) == _numbers(local.rows)


@pytest.mark.skipif(importlib.util.find_spec("ray") is None, reason="Ray is not installed "
                    "(optional extra: pip install 'mapf-envs[ray]')")  # fmt: skip
def test_local_ray_listens_on_loopback_only_and_wants_the_token():
    """--ray local: every listening socket of the instance (this process and the Ray
    processes it started) is on the loopback interface, and a client without the token
    is refused."""
    import ipaddress
    import os
    import subprocess
    import sys

    import psutil
    import ray

    from controllers.bench import executors

    with executors.local_ray(ray, 1):  # a first instance, as an earlier sweep
        pass
    with executors.local_ray(ray, 1):
        me = psutil.Process()
        procs = [me, *me.children(recursive=True)]
        pids = {p.pid for p in procs}
        listening = [c.laddr for c in psutil.net_connections("inet")
                     if c.status == psutil.CONN_LISTEN and c.pid in pids]  # fmt: skip
        gcs = ray.get_runtime_context().gcs_address
        env = {k: v for k, v in os.environ.items() if not k.startswith("RAY_AUTH")}
        code = f"import ray; ray.init(address={gcs!r}); print('CONNECTED')"
        stranger = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True,
                                  text=True, timeout=120)  # fmt: skip
    assert len(listening) >= 3  # GCS, raylet, workers...
    exposed = [a for a in listening
               if not ipaddress.ip_address(a.ip.removeprefix("::ffff:")).is_loopback]  # fmt: skip
    assert not exposed, exposed
    assert gcs.startswith("127.0.0.1:")
    assert "CONNECTED" not in stranger.stdout and stranger.returncode != 0


def test_ray_missing_is_a_clear_error(monkeypatch):
    import builtins

    real_import = builtins.__import__

    def no_ray(name, *args, **kwargs):
        if name == "ray":
            raise ImportError("no ray")
        return real_import(name, *args, **kwargs)

    monkeypatch.setattr(builtins, "__import__", no_ray)
    with pytest.raises(RuntimeError, match=r"mapf-envs\[ray\]"):
        bench.sweep(["bll"], ["arena-1"], runs=1, executor="ray", progress=False)


def test_bad_sweep_arguments():
    with pytest.raises(ValueError, match="unknown controller"):
        bench.sweep(["nope"], runs=1, progress=False)
    with pytest.raises(ValueError, match="physics"):
        bench.sweep(["bll"], runs=1, physics="mujoco", progress=False)
    with pytest.raises(ValueError, match="runs"):
        bench.sweep(["bll"], runs=0, progress=False)


# ------------------------------------------------------------------------------ calibration
def _calibration_log() -> FlightLog:
    """Agent 0: horizontal errors up to 0.1 m (along a 3-4-5 diagonal), vertical up to
    0.05 m; agent 1 exact, then a crash after which its (huge) errors must be ignored."""
    plan = _plan()
    t = np.linspace(0.0, 1.5, 7)
    ref = np.stack([plan.position(i, t) for i in range(2)], axis=1)
    e_xy = np.array([0.0, 0.03, 0.05, 0.1, 0.02, 0.0, 0.07])
    e_z = np.array([0.0, 0.01, -0.05, 0.02, 0.0, 0.0, 0.0])
    true = ref.copy()
    true[:, 0, 0] += 0.6 * e_xy
    true[:, 0, 1] += 0.8 * e_xy
    true[:, 0, 2] += e_z
    true[5:, 1, :] = [5.0, 5.0, 0.0]  # the crash: on the floor far away
    return FlightLog(times=t, est_pos=true.copy(), plan=plan, true_pos=true,
                     crash_reason=("", "drone"), crash_time=np.array([np.nan, t[5]]))  # fmt: skip


def test_calibration_matches_hand_computed_cylinder():
    log = _calibration_log()
    exy, ez = cal.position_errors(log)
    assert len(exy) == 7 + 5  # agent 1's samples from its crash on are dropped
    body = Shape(0.06, 0.025)
    c = cal.calibrate([log], margin=0.02, quantile=1.0, body=body, round_to=0.0)
    assert c.e_xy_max == pytest.approx(0.1)
    assert c.e_z_max == pytest.approx(0.05)
    assert c.recommended.radius == pytest.approx(0.06 + 0.1 + 0.02)
    assert c.recommended.height == pytest.approx(0.025 + 2 * (0.05 + 0.02))
    rounded = cal.calibrate([log], margin=0.02, body=body, round_to=0.01)
    assert rounded.recommended.radius == pytest.approx(0.18)
    assert rounded.recommended.height == pytest.approx(0.17)  # 0.165 rounded up
    assert c.current == Shape(0.2, 0.75)
    # nothing beyond the current budget (0.14 m, 0.3625 m)
    assert c.outside_current == 0.0
    # closest at t = 0.25 s: agent 0 at (0.25 + 0.018, 0.024, 1.01), agent 1 at (0, 2, 1):
    # centres hypot(0.268, 1.976, 0.01) apart; |dz| < h_b, so the bodies dxy - 2 r_b
    assert c.min_center_distance == pytest.approx(math.hypot(0.268, 1.976, 0.01))
    assert c.min_body_gap == pytest.approx(math.hypot(0.268, 1.976) - 0.12)


def test_the_common_lag_is_found_and_taken_out_of_the_errors():
    """Drones that follow the plan 0.4 s late: the lag found is 0.4 s, and the errors from
    the delayed plan vanish (the errors from the plan itself do not)."""
    plan = _plan()
    t = np.linspace(0.0, 3.0, 151)
    true = np.stack([plan.position(i, t - 0.4) for i in range(2)], axis=1)
    log = FlightLog(times=t, est_pos=true.copy(), plan=plan, true_pos=true)
    assert cal.common_delay([log], max_delay=0.6, step=0.1) == pytest.approx(0.4)
    assert cal.position_errors(log)[0].max() > 0.1
    c = cal.calibrate([log], delay=0.4, quantile=1.0, body=Shape(0.06, 0.025))
    assert c.delay == 0.4 and c.e_xy_max < 1e-9 and c.e_z_max < 1e-9
    with pytest.raises(ValueError, match=r"common_delay: max_delay must be >= 0 and step > 0"):
        cal.common_delay([log], step=0.0)


def test_body_gap_by_hand():
    body = Shape(0.06, 0.025)
    gap = cal.body_gap(np.array([0.5, 0.10, 0.12, 0.0, 0.15]),
                       np.array([0.0, 0.0, 0.02, 0.1, 0.125]), body)  # fmt: skip
    np.testing.assert_allclose(gap, [0.38, -0.02, 0.0, 0.075, math.hypot(0.03, 0.1)], atol=1e-12)


def test_replan_check_reports_infeasible_and_valid():
    bad = cal.replan_check("arena-1", Shape(0.47, 0.4), label="big", fit=False)
    assert not bad.solved and "overlap" in bad.message
    assert "needs starts and goals 0.94 m apart" in bad.message


def test_a_cylinder_the_starts_cannot_hold_is_a_finding_flown_at_the_largest_they_allow():
    # arena-1's closest starts are hypot(0.5, 0.5) = 0.707 m apart at one height
    assert cal.largest_feasible_shape(cal.get_scenario("arena-1"), Shape(0.62, 0.7)) == Shape(
        0.35, 0.7
    )
    log = _calibration_log()  # horizontal errors up to 0.1 m, vertical 0.05 m
    k = cal.replan_check("arena-1", Shape(0.62, 0.7), label="big", logs=[log])
    assert k.requested == Shape(0.62, 0.7) and k.shape == Shape(0.35, 0.7)
    assert k.solved and k.valid and math.isfinite(k.makespan)
    assert "needs starts and goals 1.24 m apart" in k.message
    assert "largest these starts allow is r = 0.35 m" in k.message
    assert k.outside == 0.0  # budget 0.35 - 0.06 m holds every sample of the log
    text = cal.calibration_markdown([cal.calibrate([log])], [k])
    assert "0.35 x 0.70 (asked 0.62 x 0.70)" in text and "nan" not in text.split("Re-planned")[1]
    # budget 0.12 - 0.06 = 0.06 m: exceeded by the 0.1 and 0.07 m samples of agent 0
    assert cal.share_outside([log], Shape(0.12, 0.7)) == pytest.approx(2 / 12)
    ok = cal.replan_check("arena-1", cal.get_scenario("arena-1").shapes[0], label="same")
    assert ok.solved and ok.valid and ok.makespan == pytest.approx(ok.original_makespan)


def test_replan_check_flies_the_new_plan():
    k = cal.replan_check("arena-1", Shape(0.25, 0.5), label="wider", controller="bll", runs=1,
                         jobs=1)  # fmt: skip
    assert k.solved and k.valid and k.flights == 1
    assert k.collisions == 0 and k.min_body_gap > 0.0 and k.min_separation > 0.0


# ------------------------------------------------------------------------------ CLI
def test_cli_bench_tiny_sweep(tmp_path, capsys):
    from mapf_cli import main

    out = tmp_path / "b"
    rc = main(["bench", "--scenario", "arena-1", "--controllers", "bhl,bll", "--runs", "2",
               "--physics", "numpy", "--jobs", "1", "--out", str(out)])  # fmt: skip
    assert rc == 0
    text = capsys.readouterr().out
    assert "| bhl |" in text and "| bll |" in text
    rows = bench.read_csv(out / "bench.csv")
    assert len(rows) == 2 * 2 * 3
    assert (out / "summary.md").read_text().count("| bll |") == 1
    assert len(list((out / "logs").glob("*.npz"))) == 4
    assert sorted(p.name for p in (out / "figures").glob("*.png")) == sorted(
        f"{c}_0_{k}.png" for c in ("bhl", "bll") for k in ("error", "positions", "paths3d")
    )
    # resume: nothing left to fly
    rc = main(["bench", "--controllers", "bhl,bll", "--runs", "2", "--physics", "numpy",
               "--jobs", "1", "--out", str(out), "--resume"])  # fmt: skip
    assert rc == 0 and "flew 0 runs, resumed 4" in capsys.readouterr().out


def test_cli_calibration_says_what_it_does_before_each_check(tmp_path, capsys):
    """The demo's calibration ran ~55 s without a word: each re-plan and check flight is
    announced on stderr before it starts."""
    from mapf_cli import main

    rc = main(["bench", "--controllers", "bll", "--runs", "1", "--physics", "numpy",
               "--jobs", "1", "--calibrate", "--check-runs", "1", "--figures", "none",
               "--out", str(tmp_path / "c")])  # fmt: skip
    assert rc == 0
    err = capsys.readouterr().err
    assert "calibration 1/1 (bll): re-planning with r = " in err and "flying 1 runs" in err


class _Hold(controllers.Controller):
    """A user's own controller: hold the plan's position (a test of custom classes)."""

    action_type = "position"
    name = "hold"

    def act(self, obs, t):
        return np.array([*self.plan.position(self.index, t), 0.0])


def test_sweep_takes_a_controller_class(tmp_path):
    res = bench.sweep([_Hold], ["arena-1"], runs=1, out=tmp_path / "b.csv", jobs=1,
                      progress=False)  # fmt: skip
    assert not res.errors
    assert {r["controller"] for r in res.rows} == {"hold"}
    assert "| hold |" in bench.summary_markdown(bench.summarize(res.rows))


# ------------------------------------------------------------------------------ never lose data
def _fake_run_spec(spec):
    """A run without flying: rows that depend only on the spec (as real runs do), with a
    params column that needs CSV quoting."""
    agents = spec.agents
    rows = []
    for i, a in enumerate(agents):
        r = {k: 0.0 for k in bench.CSV_FIELDS}
        r.update(controller=spec.controller_name, scenario=spec.scenario_name,
                 seed=int(spec.seed), agent=a, physics=spec.physics,
                 localization=spec.localization, onboard=spec.onboard,
                 max_error=spec.seed / 7 + i / 3,
                 avg_error=math.pi * (i + 1) / (spec.seed + 3), success=i % 2 == 0,
                 crashed=False, crash_reason="", crash_time=math.nan, commands=10 * i + 1,
                 wall_time=0.123, params='{"gain": 1.5, "name": "a,b"}')  # fmt: skip
        rows.append(r)
    from mapf_envs.scenario import get_scenario

    sc = get_scenario(spec.scenario)
    starts = sc.start_positions()
    wps = tuple(np.array([[0.0, *p], [1.0, *p]]) for p in starts)
    t = np.array([0.0, 0.5, 1.0])
    est = np.repeat(starts[None], len(t), axis=0)
    log = FlightLog(times=t, est_pos=est, plan=Plan(agents, wps, sc.shapes), true_pos=est)
    return bench.RunResult(spec, rows, log, None, {})


def _sorted_numbers(rows):
    return sorted(map(str, _numbers(rows)))


@pytest.fixture
def fake_runs(monkeypatch):
    monkeypatch.setattr(bench.specs, "run_spec", _fake_run_spec)


SWEEP = dict(controllers=["bll", "vll"], scenarios=["arena-1"], runs=2, jobs=1, progress=False)


def test_a_sweep_killed_at_any_byte_resumes_to_the_same_rows(tmp_path, fake_runs):
    full = tmp_path / "full.csv"
    ref = bench.sweep(out=full, **SWEEP)
    data = full.read_bytes()
    assert ref.flown == 4 and len(ref.rows) == 12 and data.endswith(b"\n")
    newlines = [i for i, b in enumerate(data) if b == ord("\n")]
    offsets = set(range(0, len(data) + 1, 7)) | {
        k for n in newlines for k in range(n - 2, n + 3) if 0 <= k <= len(data)
    }
    cut = tmp_path / "cut.csv"
    for k in sorted(offsets):
        cut.write_bytes(data[:k])
        res = bench.sweep(out=cut, resume=True, **SWEEP)
        assert not res.errors
        assert _sorted_numbers(res.rows) == _sorted_numbers(ref.rows), k
        assert _sorted_numbers(bench.read_csv(cut)) == _sorted_numbers(ref.rows), k
        text = cut.read_bytes()
        assert text.endswith(b"\n") and text.count(b"\n") == 13, k  # header + 12 rows
        assert res.flown <= 4


def test_resume_flies_again_only_a_run_cut_off_mid_write(tmp_path, fake_runs):
    out = tmp_path / "b.csv"
    bench.sweep(out=out, **SWEEP)
    lines = out.read_bytes().split(b"\n")
    # drop the middle agent row of the second run: that run alone is incomplete
    assert b"bll,arena-1,1,cf_1" in lines[5]
    out.write_bytes(b"\n".join(lines[:5] + lines[6:]))
    res = bench.sweep(out=out, resume=True, **SWEEP)
    assert res.flown == 1 and res.skipped == 3
    rows = bench.read_csv(out)
    assert len(rows) == 12 and rows[-1]["agent"] == "cf_1" and rows[-1]["seed"] == 1


def test_the_reader_skips_a_torn_line_and_the_sink_never_glues_onto_it(tmp_path, fake_runs):
    out = tmp_path / "b.csv"
    bench.sweep(out=out, **SWEEP)
    data = out.read_bytes()
    out.write_bytes(data[: len(data) - 40])  # the last row cut mid-value
    assert len(bench.read_csv(out)) == 11  # no crash, the torn row left out
    sink = bench.storage.CsvSink(out, append=True)
    sink.write([_fake_run_spec(bench.RunSpec("bhl", "arena-1", 9)).rows[0]])
    sink.close()
    rows = bench.read_csv(out)
    assert len(rows) == 12 and rows[-1]["controller"] == "bhl"
    assert all(len(r) == len(bench.CSV_FIELDS) for r in rows)


def test_existing_results_are_never_replaced_without_overwrite(tmp_path, fake_runs):
    out = tmp_path / "b.csv"
    bench.sweep(out=out, **SWEEP)
    before = out.read_bytes()
    with pytest.raises(ValueError, match="--overwrite"):
        bench.sweep(out=out, **SWEEP)
    assert out.read_bytes() == before
    res = bench.sweep(out=out, overwrite=True, **{**SWEEP, "runs": 1})
    assert res.flown == 2 and len(bench.read_csv(out)) == 6
    out.write_text("some,other,file\n1,2,3\n")  # not ours: refused, unless replaced explicitly
    for kw in ({}, {"resume": True}):
        with pytest.raises(ValueError, match="not a benchmark CSV"):
            bench.sweep(out=out, **SWEEP, **kw)
    bench.sweep(out=out, overwrite=True, **SWEEP)
    assert len(bench.read_csv(out)) == 12


@pytest.mark.parametrize("bad", [dict(controllers=["bll", "bl"]), dict(scenarios=["arena-9"])])
def test_a_typo_truncates_nothing(tmp_path, fake_runs, bad):
    out = tmp_path / "b.csv"
    bench.sweep(out=out, **SWEEP)
    before = out.read_bytes()
    for kw in (dict(overwrite=True), dict(resume=True), {}):
        with pytest.raises(ValueError, match="unknown"):
            bench.sweep(out=out, **{**SWEEP, **bad, **kw})
        assert out.read_bytes() == before


# ------------------------------------------------------------------------------ CLI errors
def _cli_error(capsys, argv):
    from mapf_cli import main

    rc = main(argv)
    err = capsys.readouterr().err
    assert rc == 2, err
    lines = [x for x in err.splitlines() if x.strip()]
    assert len(lines) == 1 and lines[0].startswith("error: ") and "Traceback" not in err, err
    return lines[0]


def test_cli_bench_bad_input_is_one_line(tmp_path, capsys):
    assert "names no controller" in _cli_error(capsys, ["bench", "--controllers", ","])
    assert "unknown bl" in _cli_error(capsys, ["bench", "--controllers", "bll,bl"])
    assert "arena-9" in _cli_error(capsys, ["bench", "--scenario", "arena-9"])
    blocker = tmp_path / "a_file"
    blocker.write_text("x")
    line = _cli_error(capsys, ["bench", "--controllers", "bll", "--out", str(blocker / "d")])
    assert str(blocker) in line and "not a directory" in line.lower()
    line = _cli_error(capsys, ["bench", "--ray-dashboard", "--controllers", "bll"])
    assert "--ray local" in line


def test_cli_bench_keeps_existing_results(tmp_path, capsys, fake_runs):
    from mapf_cli import main

    out = tmp_path / "b"
    argv = ["bench", "--controllers", "bll", "--runs", "1", "--jobs", "1", "--out", str(out),
            "--figures", "none"]  # fmt: skip
    assert main(argv) == 0
    capsys.readouterr()
    before = (out / "bench.csv").read_bytes()
    assert "--overwrite" in _cli_error(capsys, argv)
    assert (out / "bench.csv").read_bytes() == before
    assert main([*argv, "--resume"]) == 0 and "flew 0 runs, resumed 1" in capsys.readouterr().out
    assert main([*argv, "--overwrite"]) == 0 and "flew 1 runs" in capsys.readouterr().out
    assert "mapf-envs bench --controllers bll" in (out / "summary.md").read_text()


def test_ray_auto_without_a_cluster_is_one_line(monkeypatch, capsys, tmp_path):
    import sys
    import types

    def init(**kw):
        raise ConnectionError("Could not find any running Ray instance. Please specify ...")

    fake = types.SimpleNamespace(is_initialized=lambda: False, init=init)
    monkeypatch.setitem(sys.modules, "ray", fake)
    line = _cli_error(capsys, ["bench", "--controllers", "bll", "--runs", "1", "--ray",
                               "--out", str(tmp_path / "b")])  # fmt: skip
    assert "no Ray cluster at 'auto'" in line and "--ray local" in line
    assert not (tmp_path / "b").exists()


def test_ray_local_is_private_and_remote_is_explicit():
    from controllers.bench import executors

    kw = executors.ray_init_kwargs("local", 2)
    assert kw["include_dashboard"] is False and "address" not in kw
    assert executors.ray_init_kwargs("local", 2, dashboard=True)["dashboard_host"] == "127.0.0.1"
    assert executors.ray_init_kwargs("auto", 2)["address"] == "auto"
    import os

    before = dict(os.environ)
    with executors._private_ray_token():
        token = os.environ["RAY_AUTH_TOKEN_PATH"]
        assert os.environ["RAY_AUTH_MODE"] == "token"
        assert os.stat(token).st_mode & 0o077 == 0 and len(open(token).read()) == 64
    assert dict(os.environ) == before
    with executors._private_ray_token():  # Ray's client keeps one token per process
        assert os.environ["RAY_AUTH_TOKEN_PATH"] == token


def test_a_script_without_main_guard_sweeps_in_parallel(tmp_path):
    """The README's snippet as a script: a controller class of its own, no ``__main__``
    guard, worker processes. Workers must not re-run the script (BrokenProcessPool and a
    header-only CSV before); the script's own class flies in the parent."""
    import subprocess
    import sys

    script = tmp_path / "mine.py"
    script.write_text(
        "import numpy as np\n"
        "from controllers import Controller\n"
        "from controllers.bench import sweep\n"
        "class Hold(Controller):\n"
        "    action_type = 'position'\n"
        "    name = 'hold'\n"
        "    def act(self, obs, t):\n"
        "        return np.array([*self.plan.position(self.index, t), 0.0])\n"
        f"r = sweep([Hold, 'bll'], ['arena-1'], runs=1, out='b.csv', jobs=2, progress=False,\n"
        f"          env_options={SHORT!r})\n"
        "print('FLOWN', r.flown, len(r.errors))\n"
    )
    import os
    from pathlib import Path

    env = {**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[1])}
    p = subprocess.run([sys.executable, str(script)], cwd=tmp_path, capture_output=True,
                       text=True, timeout=600, env=env)  # fmt: skip
    assert p.returncode == 0, p.stderr[-2000:]
    assert p.stdout.count("FLOWN") == 1 and "FLOWN 2 0" in p.stdout
    rows = bench.read_csv(tmp_path / "b.csv")
    assert sorted({r["controller"] for r in rows}) == ["bll", "hold"] and len(rows) == 6


def test_the_cli_reaches_up_only_inside_its_subcommands():
    """The CLI stands above the four packages (lint-imports' layers), and imports controllers
    and real only inside the subcommands that need them (module-level imports would load
    them, and torch and cflib with them, for every command)."""
    import ast
    from pathlib import Path

    import mapf_cli

    tree = ast.parse(Path(mapf_cli.__file__).read_text())
    top = [n for n in tree.body if isinstance(n, ast.Import | ast.ImportFrom)]
    names = [a.name for n in top if isinstance(n, ast.Import) for a in n.names]
    names += [n.module or "" for n in top if isinstance(n, ast.ImportFrom)]
    assert names and not [m for m in names if m.split(".")[0] in ("controllers", "real")]


def test_ctrl_c_during_a_parallel_sweep_is_one_line_and_keeps_the_rows(tmp_path):
    """SIGINT to the whole process group of ``mapf-envs bench -j 2`` (what Ctrl-C does)
    once the first run is in the CSV: exit 130, "interrupted", no worker tracebacks, and
    the CSV holds only complete runs."""
    import os
    import signal
    import subprocess
    import sys
    import time
    from pathlib import Path

    out = tmp_path / "b"
    env = {**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[1])}
    p = subprocess.Popen(
        [sys.executable, "-m", "mapf_cli", "bench", "--controllers", "bll", "--runs", "8",
         "--jobs", "2", "--out", str(out), "--figures", "none"],
        env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        start_new_session=True,
        # SIGINT as a terminal delivers it: a test run started in the background of a
        # non-interactive shell ignores SIGINT, the child would inherit that, and Python
        # then installs no KeyboardInterrupt handler (the sweep would run to the end)
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )  # fmt: skip
    csv_path = out / "bench.csv"
    deadline = time.monotonic() + 600
    while time.monotonic() < deadline and p.poll() is None:
        if csv_path.exists() and len(bench.read_csv(csv_path)) >= 3:
            break
        time.sleep(0.2)
    assert p.poll() is None, p.communicate()[1][-2000:]
    os.killpg(p.pid, signal.SIGINT)
    _, err = p.communicate(timeout=300)
    assert p.returncode == 130, err[-2000:]
    assert "Traceback" not in err and "interrupted" in err
    rows = bench.read_csv(csv_path)
    assert len(rows) % 3 == 0 and 3 <= len(rows) < 24
