"""The allocator's live Rerun view: every step logged on its own thread, so the viewer never slows the team."""
from __future__ import annotations

import logging
import queue
import threading

log = logging.getLogger("mrta.allocator")


class LiveView:
    """Rerun logging of every step on its own thread (viz.log_step costs ~4 ms), fed by a bounded queue."""

    def __init__(self, scenario, recording_id: str | None, connect_url: str | None, record: str | None,
                 block: bool = True):
        from mrta.run import viz

        self.viz, self.scenario = viz, scenario
        self.rec = viz.open_recording(recording_id=recording_id, save_path=record, connect_url=connect_url,
                                      scenario=scenario)
        viz.log_static(self.rec, scenario)
        self.queue: queue.Queue = queue.Queue(maxsize=256)
        self.block = block  # lock-step: wait (up to 1 s) for the viewer thread rather than drop a step
        self.dropped = 0
        self.thread = threading.Thread(target=self._run, name="rerun", daemon=True)
        self.thread.start()

    def log(self, k: int, t: float, rows: list, solver: str) -> None:
        try:
            self.queue.put((k, t, rows, solver), block=self.block, timeout=1.0 if self.block else None)
        except queue.Full:
            self.dropped += 1

    def _run(self) -> None:
        sc = self.scenario
        task_ids, goals = list(sc.task_ids), sc.goals()
        while True:
            item = self.queue.get()
            if item is None:
                return
            k, t, rows, solver = item
            try:
                self.viz.log_step(self.rec, k, t, [r["robot"] for r in rows], [r["kind"] for r in rows],
                                  [r["px"] for r in rows], [r["py"] for r in rows], [r["theta"] for r in rows],
                                  [r["task"] for r in rows], [r["energy"] for r in rows],
                                  [[r[f"s_{tid}"] for tid in task_ids] for r in rows], task_ids, goals, solver)
            except Exception as exc:  # noqa: BLE001 - the viewer must never stop the team
                log.warning("rerun logging failed: %s", exc)

    def close(self, timeout: float = 1.0) -> None:
        try:
            self.queue.put(None, timeout=timeout)
        except queue.Full:
            pass
        self.thread.join(timeout)
        try:
            self.viz.close_recording(self.rec)
        except Exception as exc:  # noqa: BLE001
            log.warning("closing the rerun recording failed: %s", exc)
