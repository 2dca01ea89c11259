"""Bad files and flags: one line naming the key, exit status 2, no traceback, nothing started, nothing written.

Each row is a command line over a file it writes (scenario files, fault plans, instance files, team directories)
or a bad flag. The commands run in this process (mrta.cli.main) with process and session starts replaced by a
failure, so "nothing started" is checked, not assumed; an exception other than the one-line error fails the row.
"""

from __future__ import annotations

import json
import re
import shutil
import subprocess
import threading
from pathlib import Path

import pytest

from mrta import cli
from mrta.config import SCENARIO_DIR

EXP1 = (SCENARIO_DIR / "exp1.toml").read_text(encoding="utf-8")
TRACK = (SCENARIO_DIR / "track.toml").read_text(encoding="utf-8")
PERSISTENT = (SCENARIO_DIR / "persistent.toml").read_text(encoding="utf-8")
DEEP = 2000  # nesting levels: tomllib and json recursed into a RecursionError at ~300-1000
HUGE = "9" * 5000  # int() refuses more than 4300 digits: a ValueError


def scenario(section: str = "", **values: str) -> str:
    """exp1 with `key = value` set in `section` (top level: ""), replacing the key's line or added at the top."""
    text = EXP1
    if section and f"[{section}]\n" not in text:
        text += f"\n[{section}]\n"
    for key, value in values.items():
        start = 0 if not section else text.index(f"[{section}]\n") + len(section) + 3
        end = text.find("\n[", start)
        end = len(text) if end < 0 else end
        body, n = re.subn(rf"(?m)^{key} *=.*$", f"{key} = {value}", text[start:end], count=1)
        text = text[:start] + (body if n else f"{key} = {value}\n" + body) + text[end:]
    return text


INSTANCE = {
    "C": 1.0,
    "l": 1.0,
    "kappa": 2.0,
    "delta_max": 1.0,
    "pi_star": [0.5, 0.5],
    "robots": [{"s": [1, 1], "u_max": [0.2, 0.2], "Lg": [[1, 0], [0, 1]], "r": [0.1, 0.2]}],
}


def instance(**fields) -> str:
    return json.dumps({**INSTANCE, **fields})


def fault(**fields: str) -> str:
    table = {"t": "1.0", "process": '"allocator"', "action": '"stop"', "duration": "1.0", **fields}
    return "[[faults]]\n" + "".join(f"{k} = {v}\n" for k, v in table.items() if v is not None)


# (row id, files {name: text}, argv with {name} for a file's path and {team} for a team directory, key named)
ROWS = [
    # scenario files
    ("toml-deep-array", {"s.toml": scenario(duration="[" * DEEP + "]" * DEEP)}, "run {s.toml}", "duration"),
    ("toml-deep-table", {"s.toml": scenario(duration="{a=" * DEEP + "1" + "}" * DEEP)}, "run {s.toml}", "duration"),
    ("toml-5000-digits", {"s.toml": scenario(duration=HUGE)}, "run {s.toml}", "duration"),
    ("duration-1e300", {"s.toml": scenario(duration="1e300")}, "run {s.toml}", "duration"),
    ("duration-1e20", {"s.toml": scenario(duration="1e20")}, "run {s.toml}", "duration"),
    ("duration-1e9-dt-1e-6", {"s.toml": scenario(duration="1e9", dt="1e-6")}, "run {s.toml}", "duration"),
    ("steps-1e7", {"s.toml": scenario(duration="80000.0", dt="0.005")}, "run {s.toml}", "duration"),
    ("dt-1e308", {"s.toml": scenario(dt="1e308")}, "run {s.toml}", "dt"),
    ("dt-zero", {"s.toml": scenario(dt="0.0")}, "run {s.toml}", "dt"),
    ("dt-nan", {"s.toml": scenario(dt="nan")}, "run {s.toml}", "dt"),
    ("duration-negative", {"s.toml": scenario(duration="-1.0")}, "run {s.toml}", "duration"),
    ("duration-string", {"s.toml": scenario(duration='"60"')}, "run {s.toml}", "duration"),
    ("beta-1e9", {"s.toml": scenario(beta="1e9")}, "run {s.toml}", "beta"),
    ("capacity-1e18", {"s.toml": scenario("learner", capacity="1000000000000000000")}, "run {s.toml}", "capacity"),
    ("collect-1e9", {"s.toml": scenario("learner", collect_steps="1000000000")}, "run {s.toml}", "collect_steps"),
    ("refit-delay-1e6", {"s.toml": scenario("learner", refit_delay="1000000")}, "run {s.toml}", "refit_delay"),
    ("miqp-C-1e300", {"s.toml": scenario("miqp", C="1e300")}, "run {s.toml}", "miqp.C"),
    ("gamma-gain-inf", {"s.toml": scenario("gamma", gain="inf")}, "run {s.toml}", "gamma.gain"),
    ("safety-radius-1e10", {"s.toml": scenario("safety", radius="1e10")}, "run {s.toml}", "safety.radius"),
    ("track-phase-1e300", {"s.toml": TRACK.replace("phase = 0.0", "phase = 1e300")}, "run {s.toml}", "phase"),
    ("track-period-1e300", {"s.toml": TRACK.replace("period = 50.0", "period = 1e300")}, "run {s.toml}", "period"),
    ("name-a-path", {"s.toml": scenario(name='"/tmp/elsewhere"')}, "run {s.toml}", "name"),  # out/NAME: no path
    ("name-empty", {"s.toml": scenario(name='""')}, "run {s.toml}", "name"),
    (
        "battery-kind-nan",
        {"s.toml": PERSISTENT + "[battery.unicycle]\ncapacity = nan\n"},
        "run {s.toml}",
        "battery.unicycle",
    ),
    ("unknown-top-key", {"s.toml": scenario(steps_per_second="3")}, "run {s.toml}", "steps_per_second"),
    ("toml-cut-short", {"s.toml": EXP1[: EXP1.index('"', EXP1.index("[[robots]]")) + 2]}, "run {s.toml}", "line"),
    ("launch-deep", {"s.toml": scenario(dt="[" * DEEP + "]" * DEEP)}, "launch {s.toml}", "dt"),
    ("launch-5000-digits", {"s.toml": scenario(dt=HUGE)}, "launch {s.toml}", "dt"),
    ("launch-duration-1e300", {"s.toml": scenario(duration="1e300")}, "launch {s.toml}", "duration"),
    (
        "init-deep",
        {"s.toml": scenario(beta="[" * DEEP + "]" * DEEP)},
        "secure init {tmp}/t --scenario {s.toml}",
        "beta",
    ),
    # fault plans
    ("fault-duration-1e308", {"f.toml": fault(duration="1e308")}, "launch exp1 --faults {f.toml}", "duration"),
    ("fault-t-1e300", {"f.toml": fault(t="1e300")}, "launch exp1 --faults {f.toml}", "faults[0].t"),
    ("fault-t-negative", {"f.toml": fault(t="-1.0")}, "launch exp1 --faults {f.toml}", "faults[0].t"),
    ("fault-5000-digits", {"f.toml": fault(t=HUGE)}, "launch exp1 --faults {f.toml}", "key t"),
    ("fault-deep", {"f.toml": fault(t="[" * DEEP + "]" * DEEP)}, "launch exp1 --faults {f.toml}", "key t"),
    ("fault-process", {"f.toml": fault(process='"nobody"')}, "launch exp1 --faults {f.toml}", "faults[0].process"),
    ("fault-action", {"f.toml": fault(action='"explode"')}, "launch exp1 --faults {f.toml}", "faults[0].action"),
    ("fault-unknown-key", {"f.toml": fault(when="2.0")}, "launch exp1 --faults {f.toml}", "faults[0].when"),
    ("fault-kill-duration", {"f.toml": fault(action='"kill"')}, "launch exp1 --faults {f.toml}", "duration"),
    # instance files
    ("json-deep", {"i.json": '{"C": ' + "[" * 100_000 + "]" * 100_000 + "}"}, "solve {i.json}", "key C"),
    ("json-5000-digits", {"i.json": instance().replace('"C": 1.0', '"C": ' + HUGE)}, "solve {i.json}", "key C"),
    ("json-C-1e300", {"i.json": instance(C=1e300)}, "solve {i.json}", "C"),
    ("json-kappa-inf", {"i.json": instance().replace('"kappa": 2.0', '"kappa": 1e400')}, "solve {i.json}", "kappa"),
    ("json-robots-1001", {"i.json": instance(robots=INSTANCE["robots"] * 1001)}, "solve {i.json}", "robots"),
    (
        "json-u-max-zero",
        {"i.json": instance(robots=[{**INSTANCE["robots"][0], "u_max": [0, 1]}])},
        "solve {i.json}",
        "u_max",
    ),
    (
        "json-Lg-1e300",
        {"i.json": instance(robots=[{**INSTANCE["robots"][0], "Lg": [[1e300, 0], [0, 1]]}])},
        "solve {i.json}",
        "Lg",
    ),
    ("json-cut-short", {"i.json": instance()[:40]}, "solve {i.json}", "line"),
    # team directories
    ("identity-0644", {}, "agent --id r1 --scenario exp1 --secure {team:r1.json5=644}", "chmod 600"),
    ("team-dir-0777", {}, "agent --id r1 --scenario exp1 --secure {team:.=777}", "chmod go-w"),
    ("router-0666", {}, "router --secure {team:router.json5=666}", "chmod 600"),
    ("launch-identity-0644", {}, "launch exp1 --secure {team:r3.json5=644}", "r3.json5"),
    ("key-cut-short", {}, "agent --id r1 --scenario exp1 --secure {team:r1.json5=cutkey}", "connect_private_key"),
    ("cert-cut-short", {}, "agent --id r1 --scenario exp1 --secure {team:r1.json5=cutcert}", "connect_certificate"),
    ("json5-cut-short", {}, "agent --id r1 --scenario exp1 --secure {team:r1.json5=cut}", "line"),
    ("identity-missing", {}, "launch exp1 --secure {team:r2.json5=gone}", "r2"),
    # flags
    ("router-host-space", {}, "secure init {tmp}/t --scenario exp1 --router-host a<sp>b/c", "--router-host"),
    ("router-host-empty", {}, "secure init {tmp}/t --scenario exp1 --router-host=", "--router-host"),
    ("port-70000", {}, "secure init {tmp}/t --scenario exp1 --port 70000", "--port"),
    ("router-budgets-missing", {}, "router --budgets {tmp}/none.toml", "none.toml"),
    ("router-budgets-team", {}, "router --budgets exp1 --team a<sp>b", "--team"),
    ("router-budgets-linked", {}, "router --budgets exp1 --connect tcp/127.0.0.1:9", "--budgets: this router links"),
    ("out-under-a-file", {"f": "x"}, "run exp1 --out {f}/out", "--out"),
    ("out-in-proc", {}, "launch exp1 --out /proc/1/out", "--out"),
    ("out-proc-dir", {}, "allocator --scenario exp1 --out /proc/1", "--out"),
    ("steps-zero", {}, "launch exp1 --steps 0", "--steps"),
    ("steps-1e7", {}, "allocator --scenario exp1 --steps 10000000", "--steps"),
    ("seed-negative", {}, "run exp1 --seed -1", "--seed"),
    ("watchdog-nan", {}, "agent --id r1 --scenario exp1 --watchdog nan", "--watchdog"),
    ("start-timeout-1e300", {}, "allocator --scenario exp1 --start-timeout 1e300", "--start-timeout"),
    ("refit-delay-zero", {}, "run exp1 --online --refit-delay 0", "--refit-delay"),
    ("grace-inf", {}, "launch exp1 --grace inf", "--grace"),
    ("task-team-slash", {}, "task list --team a/b", "--team"),  # a WireError traceback
    ("task-name-slash", {}, "task cancel t1 --name a/b", "--name"),
    ("task-timeout-nan", {}, "task list --timeout nan", "--timeout"),
    ("task-pi-star-nan", {}, "task add t5 --goal 0,0 --pi-star nan", "--pi-star"),  # was named values[1][0]
    ("task-goal-one-number", {}, "task add t5 --goal 1", "--goal"),
    ("task-param-inf", {}, "task update t1 --param n_min=inf", "--param n_min"),
    ("team-wait-inf", {}, "team status --wait inf", "--wait"),
    ("bench-json-a-dir", {}, "bench solver --quick --json {tmp}", "--json"),  # failed after the bench
    ("bench-view-replay-missing", {}, "bench view --replay {tmp}/none.rrd", "--replay"),  # started the viewer
    ("bench-json-under-a-file", {"f": "x"}, "bench run --quick --json {f}/b.json", "--json"),
]


@pytest.fixture(scope="module")
def team_template(tmp_path_factory) -> Path:
    d = tmp_path_factory.mktemp("team") / "team"
    assert cli.main(["secure", "init", str(d), "--scenario", "exp1"]) == 0
    return d


def _damage(team: Path, name: str, how: str) -> None:
    path = team / name
    if how.isdigit():
        path.chmod(int(how, 8))
    elif how == "gone":
        path.unlink()
    elif how == "cut":
        path.write_text(path.read_text()[: len(path.read_text()) // 2])
    else:  # cutkey, cutcert: the PEM inside the file cut in half
        import base64

        key = "connect_private_key_base64" if how == "cutkey" else "connect_certificate_base64"
        text = path.read_text()
        b64 = re.search(rf'"{key}": "([^"]*)"', text).group(1)
        pem = base64.b64decode(b64)
        path.write_text(text.replace(b64, base64.b64encode(pem[: len(pem) // 2]).decode()))


def _argv(template: str, tmp: Path, team_template: Path) -> list[str]:
    def team(m: re.Match) -> str:
        d = tmp / "team"
        if not d.exists():
            shutil.copytree(team_template, d)
        name, how = m.group(1), m.group(2)
        _damage(d, name, how) if name != "." else d.chmod(int(how, 8))
        return str(d)

    text = re.sub(r"\{team:([^=}]+)=([^}]+)\}", team, template)
    text = re.sub(r"\{(\w+\.?\w*)\}", lambda m: str(tmp) if m.group(1) == "tmp" else str(tmp / m.group(1)), text)
    return [a.replace("<sp>", " ") for a in text.split(" ")]


class Started(AssertionError):
    """A row started a process or a session: the bad input was not caught before any work."""


@pytest.fixture
def nothing_starts(monkeypatch):
    import zenoh

    import mrta.wire.process

    def refuse(*args, **kwargs):
        raise Started(f"started: {args[:2]}")

    monkeypatch.setattr(subprocess.Popen, "__init__", refuse)
    monkeypatch.setattr(zenoh, "open", refuse)
    monkeypatch.setattr(mrta.wire.process, "stop_event", lambda *a, **k: threading.Event())  # no signal handlers here


def test_the_table_has_every_kind_of_input():
    kinds = {row[2].split(" ")[0] for row in ROWS}
    assert len(ROWS) >= 40 and {"run", "launch", "solve", "agent", "router", "secure", "allocator"} <= kinds


@pytest.mark.parametrize("rid, files, argv, key", ROWS, ids=[r[0] for r in ROWS])
def test_a_bad_input_is_one_line_naming_the_key_and_nothing_starts(
    rid, files, argv, key, tmp_path, team_template, nothing_starts, capsys, monkeypatch
):
    for name, text in files.items():
        (tmp_path / name).write_text(text, encoding="utf-8")
    args = _argv(argv, tmp_path, team_template)
    work = tmp_path / "cwd"
    work.mkdir()
    monkeypatch.chdir(work)  # a default out/ would appear here
    try:
        status = cli.main(args)
    except SystemExit as exc:  # argparse's own exit
        status = exc.code
    err = capsys.readouterr().err
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert status == 2, err
    assert "Traceback" not in err
    assert len(lines) == 1, err
    assert f"mrta {args[0]}" in lines[0] and "error:" in lines[0], lines[0]
    assert key in lines[0], lines[0]
    assert not any(work.iterdir()) and not (tmp_path / "t").exists(), list(work.iterdir())  # nothing written
    if (tmp_path / "team").exists():
        (tmp_path / "team").chmod(0o700)  # for the clean-up


def test_outputs_that_fail_at_the_end_are_written_elsewhere_and_said_where(tmp_path, caplog):
    """mrta.run.outputs.save: the directory checked before the run fails at its end (removed, full, unmounted):
    the same outputs go to a new temporary directory, logged, and the caller is told where."""
    from types import SimpleNamespace

    from mrta.run.outputs import save

    gone = tmp_path / "gone"
    written = []

    def write(result, out_dir, wall):
        if out_dir == gone:
            raise OSError(28, "No space left on device")
        (out_dir / "trace.csv").write_text("t\n0\n")
        written.append(out_dir)
        return {"wall": wall}

    result = SimpleNamespace(scenario=SimpleNamespace(name="exp1"))
    summary, where = save(write, result, gone, 1.5)
    try:
        assert summary == {"wall": 1.5} and written == [where] and where != gone
        assert (where / "trace.csv").read_text() == "t\n0\n"
        assert str(where) in caplog.text and "No space left" in caplog.text
        assert save(write, result, tmp_path, 2.0) == ({"wall": 2.0}, tmp_path)  # a good directory is used as is
    finally:
        shutil.rmtree(where, ignore_errors=True)
