"""Live Rerun logging: the team's steps (LiveView) and any process's own entities (ProcessLog).

Every process of a launch logs into the same recording: application id "mrta" (viz.APP_ID) and the
recording id in MRTA_RECORDING_ID, streamed to each gRPC URL in MRTA_RERUN_URL (space separated: the
live viewer, and the launcher's recorder when it saves an .rrd). Each process logs under its own
entity paths (mrta.run.viz_processes). The logging runs on its own thread behind a bounded queue and
drops (and counts) what does not fit: a viewer never slows a robot, the allocator or the learner.

rerun is imported only when a process is asked to log (a robot process stays lean otherwise).
"""

from __future__ import annotations

import logging
import os
import queue
import threading
import time

log = logging.getLogger("mrta.live")

URL_ENV = "MRTA_RERUN_URL"  # one or more gRPC URLs, space separated
RECORDING_ENV = "MRTA_RECORDING_ID"
QUEUE_SIZE = 512


def urls_from_env() -> list[str]:
    return os.environ.get(URL_ENV, "").split()


class _LogThread:
    """A bounded queue drained by one thread: `submit(fn, *args)` runs fn(*args) there, or counts a drop.

    block: wait up to 1 s for room rather than drop (lock-step and embedded runs, where every step counts).
    """

    def __init__(self, name: str, maxsize: int, block: bool = False):
        self.block = block
        self.dropped = 0
        self._queue: queue.Queue = queue.Queue(maxsize=maxsize)
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)
        self._thread.start()

    def submit(self, fn, *args) -> None:
        try:
            self._queue.put((fn, args), block=self.block, timeout=1.0 if self.block else None)
        except queue.Full:
            self.dropped += 1

    def submit_last(self, fn, *args, timeout: float) -> None:
        """fn(*args) after what is queued, waiting up to `timeout` for room (the closing call, never dropped
        while there is time)."""
        try:
            self._queue.put((fn, args), timeout=timeout)
        except queue.Full:
            self.dropped += 1

    def _run(self) -> None:
        while True:
            item = self._queue.get()
            if item is None:
                return
            fn, args = item
            try:
                fn(*args)
            except Exception as exc:
                log.warning("rerun logging failed: %s", exc)

    def close(self, timeout: float) -> None:
        """Run what is queued (up to `timeout`), then end the thread."""
        try:
            self._queue.put(None, timeout=timeout)
        except queue.Full:
            pass
        self._thread.join(timeout)


class ProcessLog:
    """A recording stream owned by one thread; `submit(fn, *args)` runs fn(rec, *args) there, or drops it."""

    def __init__(self, urls, recording_id: str | None, save_path: str | None = None, maxsize: int = QUEUE_SIZE):
        import rerun as rr

        from mrta.run.viz import APP_ID
        from mrta.run.viz_sinks import _grpc_url, live_batcher

        self.rec = rr.RecordingStream(APP_ID, recording_id=recording_id, batcher_config=live_batcher())
        sinks = [rr.GrpcSink(_grpc_url(u)) for u in urls]
        if save_path:
            sinks.append(rr.FileSink(str(save_path)))
        if sinks:
            self.rec.set_sinks(*sinks)
        self._log = _LogThread("rerun-log", maxsize)

    @classmethod
    def from_env(cls, save_path: str | None = None) -> ProcessLog | None:
        """The launcher's recording (MRTA_RERUN_URL, MRTA_RECORDING_ID), or None when nothing asks for logging."""
        urls = urls_from_env()
        if not urls and not save_path:
            return None
        try:
            return cls(urls, os.environ.get(RECORDING_ENV) or None, save_path)
        except Exception as exc:
            log.warning("no live view: %s", exc)
            return None

    @property
    def dropped(self) -> int:
        return self._log.dropped

    def submit(self, fn, *args) -> None:
        """fn(rec, *args) on the logging thread, or dropped (counted) when its queue is full."""
        self._log.submit(fn, self.rec, *args)

    def close(self, timeout: float = 1.0) -> None:
        """Log what is queued (up to `timeout`), then flush and detach the sinks."""
        self._log.close(timeout)
        try:
            from mrta.run.viz import FLUSH_TIMEOUT

            self.rec.flush(timeout_sec=FLUSH_TIMEOUT)
            self.rec.disconnect()
        except Exception as exc:
            log.warning("closing the recording failed: %s", exc)


MISSION_TASKS = "world/mission_tasks"  # the active tasks, logged at every change of the task set (docs/missions.md)
MISSION_STATUS = "status/mission"


class LiveView:
    """The team's steps in Rerun (the allocator's, or an embedded run's): viz_live.log_step on its own thread
    (it costs a good part of a period: docs/performance.md sec. 3), fed by a bounded queue; `block` (lock-step,
    embedded) waits up to 1 s rather than drop a step."""

    def __init__(
        self,
        scenario,
        recording_id: str | None,
        connect_url: str | list[str] | None,
        record: str | None,
        block: bool = True,
    ):
        from mrta.run import viz, viz_live, viz_sinks

        self.viz, self.live, self.sinks, self.scenario = viz, viz_live, viz_sinks, scenario
        self.rec = viz_sinks.open_recording(
            recording_id=recording_id, save_path=record, connect_url=connect_url, scenario=scenario, live=True
        )
        viz.log_static(self.rec, scenario)
        self.task_ids, self.tasks = list(scenario.task_ids), scenario.task_set()
        self._log = _LogThread("rerun", 256, block=block)
        self._next_stamp = 0.0  # the next wall-clock second to stamp

    @property
    def dropped(self) -> int:
        return self._log.dropped

    def log(self, k: int, t: float, rows: list, solver: str, tasks=None) -> None:
        """Step k (time t, the trace rows of its robots, the solver's status) to the viewer thread; `tasks`: the
        step's TaskSet when the mission's tasks change while it runs (docs/missions.md), else the scenario's."""
        self._log.submit(self._log_step, k, t, rows, solver, tasks, time.time())

    def _log_step(self, k: int, t: float, rows: list, solver: str, tasks=None, wall: float | None = None) -> None:
        changed = tasks is not None and tasks is not self.tasks and tuple(tasks.ids) != tuple(self.task_ids)
        before = self.task_ids
        if tasks is not None:
            self.tasks, self.task_ids = tasks, list(tasks.ids)
        task_ids, nan = self.task_ids, float("nan")
        self.live.log_step(
            self.rec,
            k,
            t,
            [r["robot"] for r in rows],
            [r["kind"] for r in rows],
            [r["px"] for r in rows],
            [r["py"] for r in rows],
            [r["theta"] for r in rows],
            [r["task"] for r in rows],
            [r["energy"] for r in rows],
            [[r.get(f"s_{tid}", nan) for tid in task_ids] for r in rows],
            self.tasks,
            solver,
            focus=self.scenario.focus_robot,
            charges=[r.get("charge", nan) for r in rows] if any("charge" in r for r in rows) else None,
        )
        if changed:
            self._log_task_change(before)
        if wall is not None and wall >= self._next_stamp:
            self._log_clock(wall)

    def _log_clock(self, wall: float) -> None:
        """The wall-clock time the step was submitted at (viz.CLOCK), at the step's time: once a second."""
        import rerun as rr

        self.rec.log(self.viz.CLOCK, rr.Scalars(wall))
        self._next_stamp = float(int(wall) + 1)

    def _log_task_change(self, before: list) -> None:
        """The active tasks' goals (world/mission_tasks) and what changed (status/mission), at the step's time."""
        import rerun as rr

        fixed = [(task.id, task.marker(0.0)) for task in self.tasks if not task.moving]
        fixed = [(tid, g) for tid, g in fixed if g is not None]
        colors = self.viz._color_table(self.task_ids)
        self.rec.log(
            MISSION_TASKS,
            rr.Points2D(
                [g for _, g in fixed],
                radii=[1.4 * self.viz.GOAL_RADIUS],
                colors=[colors[tid][:3] + (90,) for tid, _ in fixed],
                labels=[tid for tid, _ in fixed],
                show_labels=True,
                draw_order=7.0,
            ),
        )
        added = [t for t in self.task_ids if t not in before]
        gone = [t for t in before if t not in self.task_ids]
        text = "; ".join(
            part
            for part in (f"added {', '.join(added)}" if added else "", f"ended {', '.join(gone)}" if gone else "")
            if part
        )
        self.rec.log(MISSION_STATUS, rr.TextLog(f"tasks: {text}", level="INFO"))

    def close(self, timeout: float = 1.0) -> None:
        """Log what is queued, the plot values not sent yet, and close the recording, all on the logging thread
        and in that order; waits `timeout` for it (plus the flush's own FLUSH_TIMEOUT at most), never longer."""
        self._log.submit_last(self._close_recording, timeout=timeout)
        self._log.close(timeout)

    def _close_recording(self) -> None:
        try:
            self.sinks.close_recording(self.rec)
        except Exception as exc:
            log.warning("closing the rerun recording failed: %s", exc)
