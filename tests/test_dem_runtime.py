"""dem.runtime: the Taichi pool is sized to the cores this process may use."""

import os
import subprocess
import sys

import pytest

from dem import runtime


@pytest.mark.parametrize("line,cores", [("150000 100000", 1.5), ("200000 100000", 2.0),
                                        ("max 100000", None), ("", None)])
def test_cgroup_cpu_max_is_read_as_cores(line, cores):
    assert runtime.cpu_quota(line) == cores


def test_usable_cores_within_affinity():
    assert 1 <= runtime.usable_cores() <= len(os.sched_getaffinity(0))


@pytest.mark.skipif(len(os.sched_getaffinity(0)) < 2, reason="needs two usable cores")
def test_pool_follows_the_affinity_of_a_pinned_process():
    """Pinned to one core, the pool has one thread (two would spin against each other:
    317 instead of 4684 steps/s measured at N = 3000)."""
    script = ("import os; os.sched_setaffinity(0, {min(os.sched_getaffinity(0))})\n"
              "import dem.runtime as r; r.init(); assert r.threads() == 1, r.threads()\n")
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    env = {k: v for k, v in os.environ.items() if k != "RAINSLIDE_THREADS"}
    subprocess.run([sys.executable, "-c", script], check=True, cwd=root, env=env, timeout=120)


def test_available_arches_needs_driver_and_device(monkeypatch):
    """GPU backends are offered only with a loadable driver and a device node, and the
    check never initialises Taichi (ti.init on a GPU arch without a GPU can crash)."""
    monkeypatch.setattr(runtime, "_loadable", lambda names: False)
    assert runtime.available_arches() == ("cpu",)
    assert "libcuda" in runtime.arch_unavailable_reason("cuda")
    assert "libvulkan" in runtime.arch_unavailable_reason("vulkan")
    assert runtime.arch_unavailable_reason("cpu") is None
    monkeypatch.setattr(runtime, "_loadable", lambda names: "libcuda.so.1" in names)
    monkeypatch.setattr(runtime, "_device_nodes", lambda patterns: False)
    assert "/dev/nvidia" in runtime.arch_unavailable_reason("cuda")
    monkeypatch.setattr(runtime, "_device_nodes", lambda patterns: True)
    assert runtime.available_arches() == ("cpu", "cuda", "gpu")
    assert runtime.arch() in (None, "cpu")
