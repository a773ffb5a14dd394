"""The one-time "compiling kernels" notice reads the cache and says so only when it is cold."""

from __future__ import annotations

import io
import os

import pytest
from test_jitcache import _run, _write_demo

from mapf_envs import compile_notice
from planners import jitcache


@pytest.fixture
def demo(tmp_path, monkeypatch):
    """A package of two kernels served by the locator, as the command "demo-kernels"."""
    _write_demo(tmp_path, 3.0)
    jitcache.add_root(tmp_path / "jcdemo")
    cache = tmp_path / "cache"
    monkeypatch.setenv("MAPF_ENVS_CACHE_DIR", str(cache))
    monkeypatch.setattr(compile_notice, "_ROOT", tmp_path)
    monkeypatch.setattr(compile_notice, "_shown", set())
    modules = ("jcdemo/a.py", "jcdemo/b.py", "jcdemo/not_there.py")
    monkeypatch.setitem(compile_notice.COMMAND_MODULES, "demo-kernels", modules)
    monkeypatch.setitem(compile_notice.COMPILE_SECONDS, "jcdemo/a.py", 12.0)
    return tmp_path, cache


def test_a_cold_cache_is_announced_once_with_an_estimate(demo):
    out = io.StringIO()
    assert compile_notice.cold_modules("demo-kernels") == ["jcdemo/a.py", "jcdemo/b.py"]
    # a.py measured (12 s), b.py estimated per kernel; the missing module is skipped
    expected = 12.0 + compile_notice.SECONDS_PER_KERNEL
    assert compile_notice.notice("demo-kernels", out) == pytest.approx(expected)
    assert out.getvalue().startswith("compiling kernels, one-time, about 15 s (jcdemo/a.py")
    assert compile_notice.notice("demo-kernels", out) == 0.0  # once per process
    assert out.getvalue().count("compiling") == 1


def test_a_warm_cache_says_nothing_until_a_kernel_module_changes(demo):
    tmp, cache = demo
    _run(tmp, cache)  # compiles and caches both kernels
    out = io.StringIO()
    assert compile_notice.cold_modules("demo-kernels") == []
    assert compile_notice.notice("demo-kernels", out) == 0.0
    assert out.getvalue() == ""
    _write_demo(tmp, 5.0)  # an edit of b.py makes both modules stale
    assert compile_notice.cold_modules("demo-kernels") == ["jcdemo/a.py", "jcdemo/b.py"]


def test_unknown_command_is_named():
    with pytest.raises(ValueError, match="unknown command 'nope'"):
        compile_notice.cold_modules("nope")


def test_prepare_fills_a_cold_cache_in_helper_processes(demo, monkeypatch):
    tmp, _ = demo
    (tmp / "jcwarm.py").write_text(
        "import sys\nfrom planners import jitcache\n"
        f"jitcache.add_root({str(tmp / 'jcdemo')!r})\n\n\n"
        "def run():\n    from jcdemo.a import outer\n    outer(2.0)\n"
    )
    monkeypatch.setenv("PYTHONPATH", f"{tmp}{os.pathsep}{os.environ.get('PYTHONPATH', '')}")
    monkeypatch.setattr(compile_notice, "WARM_PLANNER", "jcwarm:run")
    monkeypatch.setitem(compile_notice.WARM_FLEET, "pybullet", "jcwarm:run")
    out = io.StringIO()
    assert compile_notice.prepare("demo-kernels", stream=out, jobs=1) > 0.0
    assert out.getvalue().startswith("compiling kernels, one-time")
    assert compile_notice.cold_modules("demo-kernels") == []  # the helpers compiled them
    assert compile_notice.prepare("demo-kernels", stream=out) == 0.0  # warm: nothing to do
    with pytest.raises(ValueError, match="physics must be one of"):
        compile_notice.prepare("demo-kernels", physics="mujoco")
