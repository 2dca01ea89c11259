"""A real (not editable) install: one import namespace, and the scenarios shipped as package data.

The wheel installs only `mrta` (its folders agents/, allocator/, learner/, sim/ as
mrta.agents, ...): the venv also holds unrelated packages named `agents`,
`allocator` and `learner`, as the package index has, and both keep working.
The test builds this repository's wheel, installs it into a fresh venv and runs
the installed `mrta` from an unrelated directory, with PYTHONPATH cleared, so
nothing can be found through the source tree. The venv gets its dependencies
(numpy, scipy, zenoh, ...) from the running interpreter's site-packages by a
.pth line, which adds that directory only: its own .pth files (the editable
install of a development checkout) are not processed, and the venv's own
site-packages, holding the wheel, comes first.
"""

from __future__ import annotations

import csv
import json
import os
import shutil
import subprocess
import sys
import sysconfig
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
RIVALS = ("agents", "allocator", "learner")  # names other projects on the package index install
SHIPPED = sorted(p.stem for p in (REPO / "mrta" / "config" / "scenarios").glob("*.toml"))
# Built from a copy: building in place would leave build/ and *.egg-info in the checkout.
_NOT_SOURCE = shutil.ignore_patterns(
    ".git", ".venv", "out", "build", "*.egg-info", "__pycache__", ".pytest_cache", ".hypothesis", "*.rrd"
)


def _run(cmd, cwd, env=None, timeout=300) -> subprocess.CompletedProcess:
    proc = subprocess.run([str(c) for c in cmd], cwd=cwd, env=env, capture_output=True, text=True, timeout=timeout)
    assert proc.returncode == 0, f"{cmd} -> {proc.returncode}\n{proc.stdout}\n{proc.stderr}"
    return proc


@pytest.fixture(scope="module")
def installed(tmp_path_factory):
    """(venv bin dir, env, an unrelated cwd) with this repository's wheel installed."""
    tmp = tmp_path_factory.mktemp("install")
    src, wheels, venv = tmp / "src", tmp / "wheels", tmp / "venv"
    shutil.copytree(REPO, src, ignore=_NOT_SOURCE, symlinks=True)
    _run(
        [
            sys.executable,
            "-m",
            "pip",
            "wheel",
            "-q",
            "--no-deps",
            "--no-build-isolation",
            "--no-index",
            "-w",
            wheels,
            src,
        ],
        cwd=tmp,
    )
    (wheel,) = wheels.glob("mrta-*.whl")
    _run([sys.executable, "-m", "venv", "--without-pip", venv], cwd=tmp)
    python = venv / "bin" / "python"
    _run([sys.executable, "-m", "pip", "--python", python, "install", "-q", "--no-deps", "--no-index", wheel], cwd=tmp)
    site = _run([python, "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"], cwd=tmp).stdout.strip()
    for rival in RIVALS:  # what `pip install agents allocator learner` would put there
        Path(site, rival).mkdir()
        Path(site, rival, "__init__.py").write_text(f"WHO = {rival!r}\n")
    # every site-packages directory this interpreter reads (its venv's, and those a .pth line of it adds)
    deps = {sysconfig.get_paths()["purelib"], sysconfig.get_paths()["platlib"]}
    deps |= {p for p in sys.path if p.endswith("site-packages")}
    Path(site, "_mrta_test_deps.pth").write_text("".join(f"{d}\n" for d in sorted(deps)))
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    env.update(MRTA_CACHE=str(tmp / "cache"), OPENBLAS_NUM_THREADS="1", MPLBACKEND="Agg")
    elsewhere = tmp / "elsewhere"
    elsewhere.mkdir()
    # the installed copy's compiled kernels, compiled once here (minutes on a loaded machine) and not inside a
    # command below, which then only loads them, as after `make setup`
    _run([venv / "bin" / "python", "-m", "mrta.run.kernels"], cwd=elsewhere, env=env, timeout=1200)
    return venv / "bin", env, elsewhere


def test_the_installed_packages_come_from_the_wheel(installed):
    bin_dir, env, cwd = installed
    venv = bin_dir.parent.resolve()
    out = _run(
        [
            bin_dir / "python",
            "-c",
            "import mrta; from mrta import agents, allocator, learner, sim; from mrta.config import SCENARIO_DIR; "
            "print(agents.__file__, allocator.__file__, learner.__file__, mrta.__file__, sim.__file__, "
            "SCENARIO_DIR)",
        ],
        cwd=cwd,
        env=env,
    ).stdout.split()
    assert len(out) == 6
    for path in out:
        assert Path(path).resolve().is_relative_to(venv), f"{path} is not inside the fresh venv {venv}"


def test_the_wheel_installs_nothing_generic_at_the_top_level(installed):
    """Packages named agents, allocator and learner beside mrta are theirs, untouched; no `sim` is installed."""
    bin_dir, env, cwd = installed
    code = (
        "import importlib.util, agents, allocator, learner; print(agents.WHO, allocator.WHO, learner.WHO, "
        "importlib.util.find_spec('sim'))"
    )
    assert _run([bin_dir / "python", "-c", code], cwd=cwd, env=env).stdout.split() == [*RIVALS, "None"]
    record = next((bin_dir.parent / "lib").glob("python*/site-packages/mrta-*.dist-info/RECORD")).read_text()
    tops = {line.split("/")[0] for line in record.splitlines() if line and not line.startswith("../")}
    assert {t for t in tops if not t.endswith(".dist-info")} == {"mrta"}


def test_mrta_scenarios_lists_every_shipped_scenario_from_another_directory(installed):
    bin_dir, env, cwd = installed
    listing = _run([bin_dir / "mrta", "scenarios"], cwd=cwd, env=env).stdout
    listed = [line.split()[0] for line in listing.splitlines() if line and not line.startswith("(")]
    assert listed == SHIPPED and "exp1" in listed and "exp2" in listed
    assert " error: " not in listing


def test_mrta_run_exp1_by_name_from_another_directory(installed):
    bin_dir, env, cwd = installed
    _run([bin_dir / "mrta", "run", "exp1", "--mode", "baseline", "--out", "out/exp1"], cwd=cwd, env=env)
    run_dir = cwd / "out" / "exp1"
    with open(run_dir / "trace.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    steps = round(120.0 / 0.033)  # exp1.toml: duration 120 s, dt 0.033 s
    assert {r["robot"] for r in rows} == {"r1", "r2", "r3", "r4"}
    assert len(rows) == 4 * steps
    summary = json.loads((run_dir / "summary.json").read_text())
    assert summary["scenario"] == "exp1" and summary["mode"] == "baseline"


def test_an_unknown_name_names_the_shipped_scenarios(installed):
    bin_dir, env, cwd = installed
    proc = subprocess.run(
        [str(bin_dir / "mrta"), "run", "no_such_scenario"],
        cwd=cwd,
        env=env,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 2
    assert f"known: {', '.join(SHIPPED)}" in proc.stderr and "Traceback" not in proc.stderr
