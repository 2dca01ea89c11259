"""Fixtures shared by every test: the environment of child processes, a loopback router, `mrta` children.

Children are started with the process supervisor the launcher uses (mrta.launch.supervisor):
stdout and stderr kept, awaited by their ready line, stopped (SIGINT, then SIGKILL) at the end.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

import pytest
from hypothesis import settings

from mrta.launch.supervisor import KEEP, Child, shutdown

# CI draws the same hypothesis examples every run (derived from each test), so a clone's CI result is
# reproducible; `pytest` elsewhere explores new ones. A failing example is printed with its blob either way.
# No per-example deadline in either: hypothesis's 200 ms is a timed assertion, and a loaded host failed a 48 ms
# example with it (test_bench_perturb, 499 ms at load ~30: FlakyFailure).
settings.register_profile("ci", derandomize=True, print_blob=True, deadline=None)
settings.register_profile("dev", deadline=None)
settings.load_profile(os.environ.get("MRTA_HYPOTHESIS_PROFILE", "dev"))

CHILD_ENV = dict(os.environ, OPENBLAS_NUM_THREADS="1", MPLBACKEND="Agg", PYTHONUNBUFFERED="1")
CLI = [sys.executable, "-m", "mrta.cli"]
# s a test's child (and a launcher's children, `--grace`) have to exit after a stop signal: a hang guard, not a
# speed bound (a quiet machine needs ~0.2 s, a loaded one several s). A test asserts a clean exit (status 0,
# its exit stats, nobody killed); only a process that hangs runs into this and fails it.
GRACE = 30.0

# pytest-xdist (`make test` runs `-n 2 --dist loadgroup`): each test file is one group, run whole by one worker
# (a module-scoped run is made once), except files that must share a worker: one expensive run read by
# several files, or a host-wide resource two workers would both take (ROS 2 domain ids, namespaces and bridges).
SHARED_GROUPS = {
    "tests/system/test_experiments.py": "experiments",  # test_online.py reads exp1's baseline run from it
    "tests/system/test_online.py": "experiments",
    "tests/system/test_network_faults.py": "netns",  # both build network namespaces and bridges
    "tests/system/test_secure.py": "netns",
}
# The longest groups first, so that the other worker fills in with the many short files (the ones named here take
# minutes; the order of the rest is the collection order).
FIRST = ("experiments", "tests/ros2", "netns", "tests/system/test_faults.py", "tests/system/test_track.py")


def _group(item) -> str:
    path = Path(str(item.fspath)).resolve().relative_to(Path(__file__).resolve().parents[1]).as_posix()
    if path.startswith(("tests/ros2/", "tests/system/ros2/")):
        return "tests/ros2"  # one ROS 2 domain allocator (tests/ros2_kit.py) for all of them
    return SHARED_GROUPS.get(path, path)


def pytest_configure(config):
    """The compiled kernels compiled (or, as a rule, just loaded: ~2 s) once, before any test and before
    pytest-xdist starts its workers: a child that compiles them itself (a fresh clone, an edited kernel:
    mrta/run/kernels.py) takes minutes on a loaded machine, past its ready wait or a lock-step run's wait for
    Psi, and fails a test while the code is right. Here, outside every test, no test's timeout counts it."""
    if not hasattr(config, "workerinput"):  # the controller (or a run without xdist), not each worker
        from mrta.run.kernels import compile_in_child

        compile_in_child()


SYSTEM = "tests/system/"  # the folder decides: a test under it launches processes (marker `system`), no other does
SYSTEM_TIMEOUT = 900  # s, a system test's hang guard (whole launches on a loaded machine); pyproject's 600 for the rest


@pytest.hookimpl(tryfirst=True)  # before `-m` deselects by marker
def pytest_collection_modifyitems(config, items):
    root = Path(__file__).resolve().parents[1]
    for item in items:
        in_system = Path(str(item.fspath)).resolve().relative_to(root).as_posix().startswith(SYSTEM)
        if not in_system and item.get_closest_marker("system") is not None:
            raise pytest.UsageError(f"{item.nodeid}: marked system outside {SYSTEM} (the folder decides)")
        if in_system:
            item.add_marker(pytest.mark.system)
            if item.get_closest_marker("timeout") is None:
                item.add_marker(pytest.mark.timeout(SYSTEM_TIMEOUT))
    groups = {id(item): _group(item) for item in items}
    rank = {g: i for i, g in enumerate(FIRST)}
    items.sort(key=lambda item: rank.get(groups[id(item)], len(FIRST)))  # stable: the rest keep their order
    for item in items:
        item.add_marker(pytest.mark.xdist_group(groups[id(item)]))


@pytest.fixture(scope="session")
def child_env() -> dict:
    """The environment of an mrta child process: one BLAS thread, no display, unbuffered output (copy to change)."""
    return CHILD_ENV


@pytest.fixture(scope="session")
def grace() -> float:
    """GRACE: the hang guard of a stop (pass it to `mrta launch --grace` too)."""
    return GRACE


@pytest.fixture
def router():
    """A zenoh router (a router-mode session of this process) on a free loopback port: (endpoint, session)."""
    from mrta.wire.session import loopback_endpoint, open_router

    ep = loopback_endpoint()
    with open_router(ep) as r:
        yield ep, r


@pytest.fixture
def mrta_child(child_env):
    """Start `mrta <args>` children: mrta_child(args, name, env=None) -> Child (stdout and stderr kept).

    A child has GRACE s to exit after a signal (Child.stop; a hang guard); every child still running
    when the test ends gets SIGINT, then SIGKILL after GRACE.
    """
    started: list[Child] = []

    def start(args: list, name: str | None = None, env: dict | None = None) -> Child:
        c = Child(
            name or args[0],
            CLI + list(args),
            env if env is not None else child_env,
            echo=False,
            stderr=KEEP,
            grace=GRACE,
        )
        started.append(c)
        return c

    yield start
    shutdown(started, GRACE)


def _child_pids(pid: int) -> list[int]:
    out = []
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                fields = (d / "stat").read_text().rsplit(")", 1)[1].split()
            except OSError:
                continue
            if int(fields[1]) == pid:
                out.append(int(d.name))
    return out


@pytest.fixture
def child_pids():
    """child_pids(pid) -> the pids whose parent is pid (read from /proc: no psutil)."""
    if not Path("/proc/self/stat").exists():
        pytest.skip("needs /proc")
    return _child_pids
