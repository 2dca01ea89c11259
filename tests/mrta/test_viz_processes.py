"""What the robot processes and the learner send the live view (mrta.run.viz_processes, learner/node/view.py): a
fixed, small number of entities whatever the team, each carrying what was measured."""

from __future__ import annotations

import numpy as np
import pytest

from mrta.learner.node.view import LearnerView
from mrta.run import viz_processes as vp

rerun = pytest.importorskip("rerun")
from rerun.chunk import RrdReader  # noqa: E402 (after the importorskip)


def _read(path) -> dict:
    """{entity path: [its temporal rows as dicts]}."""
    out: dict = {}
    for chunk in RrdReader(str(path)).stream().to_chunks():
        if not chunk.is_static:
            batch = chunk.to_record_batch()
            cols = [n for n in batch.schema.names if ":" in n]  # the components (not the time columns)
            out.setdefault(chunk.entity_path.lstrip("/"), []).extend(batch.select(cols).to_pylist())
    return out


def test_an_agent_sends_its_pose_and_heading_as_one_entity_and_its_inputs_as_another(tmp_path):
    rec = rerun.RecordingStream("mrta")
    rec.save(str(tmp_path / "a.rrd"))
    vp.log_agent_style(rec, "r1", "unicycle")
    vp.log_agent_state(rec, "r1", 3, 0.1, "unicycle", [0.5, -0.25, np.pi / 2], [0.1, -0.2])
    rec.flush()
    rec.disconnect()
    ents = _read(tmp_path / "a.rrd")
    assert sorted(ents) == [vp.agent_input_path("r1"), f"{vp.agent_path('r1')}/pose"]
    (pose,) = ents[f"{vp.agent_path('r1')}/pose"]
    np.testing.assert_allclose(pose["Points2D:positions"], [[0.5, -0.25]])
    np.testing.assert_allclose(pose["Arrows2D:vectors"], [[0.0, 0.12]], atol=1e-7)  # pi/2: straight up
    (inputs,) = ents[vp.agent_input_path("r1")]
    np.testing.assert_allclose(inputs["Scalars:scalars"], [0.1, -0.2])


class _Plog:
    def __init__(self, rec):
        self.rec = rec

    def submit(self, fn, *args):
        fn(self.rec, *args)


class _State:
    def __init__(self, robot, x, t):
        self.robot, self.x, self.t, self.step = robot, x, t, -1


def test_the_learner_sends_every_robots_psi_box_in_one_message_a_period(tmp_path):
    from mrta.config import load_scenario

    rec = rerun.RecordingStream("mrta")
    rec.save(str(tmp_path / "l.rrd"))
    view = LearnerView(_Plog(rec), load_scenario("team4"), source=None)
    box = np.array([[-0.01, -0.02, 0.0], [0.01, 0.02, 0.0]])
    for k in range(12):  # three answers per robot between two ticks
        view.on_psi(_State(f"r{k % 4 + 1}", [0.1 * (k % 4), 0.2, 0.0], 0.01 * k), box + 0.001 * k)
    view.tick(100.0)
    view.tick(100.0 + view.PSI_PERIOD / 2)  # not due: nothing more
    rec.flush()
    rec.disconnect()
    rows = _read(tmp_path / "l.rrd")[vp.PSI]
    assert len(rows) == 1
    (row,) = rows
    assert row["Points2D:labels"] == ["Psi r1", "Psi r2", "Psi r3", "Psi r4"]
    # each robot's newest box (answer 8 + k for robot k + 1), centred at its position plus PSI_SCALE x its centre
    centres = [[0.1 * i + vp.PSI_SCALE * 0.001 * (8 + i), 0.2 + vp.PSI_SCALE * 0.001 * (8 + i)] for i in range(4)]
    np.testing.assert_allclose(row["Boxes2D:centers"], centres, atol=1e-6)
    np.testing.assert_allclose(row["Boxes2D:half_sizes"], [[0.03, 0.06]] * 4, atol=1e-6)


def test_an_agents_events_reach_the_view_at_most_once_a_period_with_the_count(monkeypatch):
    from mrta.agents import live_view

    sent: list = []
    plog = type("P", (), {"submit": lambda self, fn, *a: sent.append((fn, a))})()
    monkeypatch.setattr(live_view.ProcessLog, "from_env", classmethod(lambda cls: plog))
    clock = [1000.0]
    monkeypatch.setattr(live_view.time, "monotonic", lambda: clock[0])
    _, moments = live_view.agent_view("r1", "unicycle")
    on_event, gone = moments["event"][0], moments["allocator_gone"][0]
    for k in range(5):  # five trips within one period: the first is shown, the others counted
        clock[0] = 1000.0 + 0.1 * k
        on_event(f"watchdog {k}")
    clock[0] = 1000.0 + live_view.EVENT_PERIOD
    on_event("watchdog 5")
    gone()
    texts = [a[-1] for fn, a in sent if fn is vp.log_agent_event]
    assert texts == ["watchdog 0", "watchdog 5 (and 4 more events since the last line)", "the allocator is gone"]
