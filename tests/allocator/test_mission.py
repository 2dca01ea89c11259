"""The task lifecycle in the library (docs/missions.md): add, update, cancel, done by a completion rule, refusals."""

import copy

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from mrta.allocator import AdaptiveAllocator, TeamConfig
from mrta.allocator.mission import MissionError
from mrta.sim import SingleIntegrator, Unicycle

GOALS = [[1.0, 0.5], [-1.0, -0.5]]
TEAM = [Unicycle(), Unicycle(), SingleIntegrator()]
IDS = ["a", "b", "c"]
STATES = [np.array([0.0, 0.6, 0.0]), np.array([0.4, -0.6, 0.0]), np.array([-0.4, 0.0])]


def _alloc(**kw):
    return AdaptiveAllocator(TeamConfig.go_to_goal(GOALS, task_ids=["ne", "sw"], **kw))


def _step(alloc, states=STATES, t=0.0):
    d = alloc.step(IDS, TEAM, states, None, t)
    alloc.commit(IDS, d.u)
    return d


def _snapshot(alloc):
    return (
        copy.deepcopy(alloc.tasks()),
        alloc.config.task_ids,
        alloc.config.pi_star.tolist(),
        {r: (m.s.tolist(), m.top) for r, m in alloc.memory.items()},
        alloc.mission.version,
    )


def test_an_added_task_is_in_the_next_step_and_the_weights_are_normalised_over_the_active_tasks():
    alloc = _alloc()
    d0 = _step(alloc)
    assert d0.task_ids == ("ne", "sw") and alloc.config.pi_star.tolist() == [0.5, 0.5]  # sums to 1: unchanged
    info = alloc.add_task("mid", goal=[0.0, -0.8], pi_star=1.0, t=0.5)
    assert (
        info.state == "active" and info.added_at == 0.5 and info.holders == () and info.params == {"goal": [0.0, -0.8]}
    )
    # pi 0.5, 0.5, 1.0 over the active tasks: 0.25, 0.25, 0.5
    assert alloc.config.task_ids == ("ne", "sw", "mid") and alloc.config.pi_star.tolist() == [0.25, 0.25, 0.5]
    d1 = _step(alloc, t=0.033)
    assert d1.task_ids == ("ne", "sw", "mid") and d1.s.shape == (3, 3)
    assert "mid" in d1.tasks(d1.task_ids).values()  # half the weight: someone holds it at once


def test_cancel_re_allocates_its_holders_in_the_next_step_and_keeps_the_other_specializations():
    alloc = _alloc()
    d = _step(alloc)
    held = d.tasks(d.task_ids)
    victim = held["a"]
    for m in alloc.memory.values():
        m.s = np.array([0.3, 0.7])  # a learnt state, to be kept
    info = alloc.cancel_task(victim, t=1.0)
    assert info.state == "cancelled" and info.ended_at == 1.0 and info.holders == ()
    assert victim not in alloc.allocation().values()  # nobody holds it from now on
    other = next(t for t in ("ne", "sw") if t != victim)
    kept = 0.3 if other == "ne" else 0.7
    assert all(m.s.tolist() == [kept] for m in alloc.memory.values())
    d2 = _step(alloc, t=0.033)
    assert d2.task_ids == (other,) and set(d2.tasks(d2.task_ids).values()) == {other}
    assert alloc.config.pi_star.tolist() == [1.0]


def test_update_changes_a_tasks_parameters_and_weight_and_keeps_its_specializations():
    alloc = _alloc()
    _step(alloc)
    alloc.memory["a"].s = np.array([0.4, 0.9])
    info = alloc.update_task("sw", goal=[-1.2, 0.2], pi_star=1.5)
    assert info.params == {"goal": [-1.2, 0.2]} and info.pi_star == 1.5 and info.weight == 0.75
    assert alloc.config.tasks[1].goal == (-1.2, 0.2) and alloc.memory["a"].s.tolist() == [0.4, 0.9]
    d = _step(alloc, t=0.033)
    # the energy of the updated task is measured from the new goal (an independent reference: numpy here)
    p = d.points[2]
    assert -d.h[2, 1] == pytest.approx(float(np.sum((p - np.array([-1.2, 0.2])) ** 2)), abs=1e-12)


@pytest.mark.parametrize(
    "op, reason, match",
    [
        (lambda a: a.cancel_task("nope"), "unknown_task", "no task 'nope'"),
        (lambda a: a.update_task("nope", pi_star=1.0), "unknown_task", "nope"),
        (lambda a: a.add_task("ne", goal=[0.0, 0.0], pi_star=0.2), "duplicate_task", "exists already"),
        (lambda a: a.add_task("x", goal=[5.0, 0.0], pi_star=0.2), "bad_parameters", "goal: .* outside the arena"),
        (lambda a: a.add_task("x", goal=[float("nan"), 0.0]), "bad_parameters", "goal"),
        (lambda a: a.add_task("x", goal=[0.0, 0.0], pi_star=-1.0), "bad_parameters", "pi_star"),
        (lambda a: a.add_task("x", goal=[0.0, 0.0], colour="red"), "bad_parameters", "colour"),
        (lambda a: a.add_task("x", kind="fly", goal=[0.0, 0.0]), "bad_parameters", "kind"),
        (lambda a: a.add_task("bad id!", goal=[0.0, 0.0]), "bad_parameters", "id"),
        (lambda a: a.add_task("x"), "bad_parameters", "goal: missing"),
        (lambda a: a.add_task("x", goal=[0.0, 0.0], s={"a": 2.0}), "bad_parameters", "s.a"),
        (lambda a: a.add_task("x", goal=[0.0, 0.0], complete_when={"energy_below": 0}), "bad_parameters", "energy"),
        (lambda a: a.update_task("ne", goal=[9.0, 0.0]), "bad_parameters", "outside the arena"),
        (lambda a: a.update_task("ne", kind="track"), "bad_parameters", "kind"),
        (lambda a: a.cancel_task("sw"), "no_task_left", "last active task"),  # after "ne" was cancelled
        (lambda a: a.cancel_task("ne"), "not_active", "cancelled"),
        (lambda a: a.update_task("ne", pi_star=1.0), "not_active", "cancelled"),
    ],
)
def test_a_refused_operation_gives_its_reason_and_changes_nothing(op, reason, match):
    alloc = _alloc()
    _step(alloc)
    if reason in ("no_task_left", "not_active"):
        alloc.cancel_task("ne")
    before = _snapshot(alloc)
    with pytest.raises(MissionError, match=match) as err:
        op(alloc)
    assert err.value.reason == reason
    assert _snapshot(alloc) == before


def test_a_task_is_done_when_a_holder_stays_below_its_energy_for_hold_s():
    """The rule from the trace's own energies (an independent reading): the first run of steps whose held energy
    is below E that lasts hold_s marks it done at its last step; from the next step nobody holds it."""
    dt, E, hold = 0.033, 0.02, 0.5
    cfg = TeamConfig.go_to_goal([[0.3, 0.0], [-1.0, 0.5]], task_ids=["near", "far"], mode="baseline")
    alloc = AdaptiveAllocator(cfg)
    alloc.update_task("near", complete_when={"energy_below": E, "hold_s": hold})
    ids, team = ["q"], [SingleIntegrator()]
    x = np.array([0.0, 0.0])
    below_since, expect_done, k = None, None, 0
    while expect_done is None and k < 600:
        d = alloc.step(ids, team, [x], None, k * dt)
        alloc.commit(ids, d.u)
        held = d.task_ids[d.top[0]]
        if held == "near" and -d.h[0, 0] < E:
            below_since = k * dt if below_since is None else below_since
            if k * dt - below_since >= hold - 1e-9:
                expect_done = k * dt
        else:
            below_since = None
        x = x + dt * d.u[0]
        k += 1
    assert expect_done is not None, "never reached the goal"
    near = next(i for i in alloc.tasks() if i.id == "near")
    assert near.state == "done" and near.ended_at == expect_done
    d = alloc.step(ids, team, [x], None, k * dt)
    assert d.task_ids == ("far",) and d.top.tolist() == [0]


def test_when_every_task_is_done_the_team_stops_until_a_task_is_added():
    cfg = TeamConfig.go_to_goal([[0.0, 0.0]], task_ids=["here"], mode="baseline")
    alloc = AdaptiveAllocator(cfg)
    alloc.update_task("here", complete_when={"energy_below": 1.0})
    ids, team, x = ["q"], [SingleIntegrator()], [np.array([0.1, 0.0])]
    alloc.step(ids, team, x, None, 0.0)
    assert [i.state for i in alloc.tasks()] == ["done"]
    d = alloc.step(ids, team, x, None, 0.033)
    assert d.status == "no_task" and d.top.tolist() == [-1] and np.all(d.u == 0)
    with pytest.raises(MissionError, match="not_active|done"):
        alloc.cancel_task("here")
    alloc.add_task("there", goal=[0.5, 0.5], pi_star=1.0)
    d = alloc.step(ids, team, x, None, 0.066)
    assert d.status == "optimal" and d.task_ids == ("there",) and d.top.tolist() == [0] and np.any(d.u != 0)


def test_a_new_tasks_specialization_defaults_per_robot_then_per_kind_then_one():
    alloc = _alloc()
    _step(alloc)
    alloc.add_task("x", goal=[0.0, 0.0], s={"a": 0.2, "single_integrator": 0.6})
    assert [alloc.memory[r].s[2] for r in IDS] == [0.2, 1.0, 0.6]
    alloc.step(IDS + ["d"], TEAM + [SingleIntegrator()], STATES + [np.array([1.0, -0.5])], None, 0.033)
    assert alloc.memory["d"].s.tolist() == [1.0, 1.0, 0.6]  # a robot that joins after the task was added


OPS = st.lists(
    st.tuples(
        st.sampled_from(["add", "cancel", "update"]),
        st.sampled_from(["ne", "sw", "t3", "t4", "t5"]),
        st.floats(0.0, 2.0),
        st.floats(-1.5, 1.5),
    ),
    max_size=12,
)


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(OPS)
def test_any_sequence_of_operations_keeps_the_invariants(ops):
    """Whatever is asked: a refusal changes nothing; the config's tasks are the active ones in order of
    addition, their weights sum to 1 (when any is > 0); each robot's s for a task survives every operation."""
    alloc = _alloc()
    _step(alloc)
    s_of = {r: dict(zip(alloc.config.task_ids, m.s.tolist())) for r, m in alloc.memory.items()}
    for k, (op, tid, w, g) in enumerate(ops):
        before = _snapshot(alloc)
        try:
            if op == "add":
                alloc.add_task(tid, goal=[g, g / 2], pi_star=w)
            elif op == "cancel":
                alloc.cancel_task(tid)
            else:
                alloc.update_task(tid, pi_star=w)
        except MissionError:
            assert _snapshot(alloc) == before
        active = [i.id for i in alloc.tasks() if i.state == "active"]
        assert list(alloc.config.task_ids) == active and active
        pi = np.array([i.pi_star for i in alloc.tasks() if i.state == "active"])
        if pi.sum() > 0:
            assert alloc.config.pi_star.sum() == pytest.approx(1.0)
            assert np.allclose(alloc.config.pi_star, pi / pi.sum())
        for r, m in alloc.memory.items():
            for tid2, v in zip(alloc.config.task_ids, m.s.tolist()):
                assert v == s_of[r].setdefault(tid2, v)
        if k % 3 == 2:
            _step(alloc, t=0.033 * k)
            s_of = {r: dict(zip(alloc.config.task_ids, m.s.tolist())) for r, m in alloc.memory.items()}
