"""The learner in the team's live view (mrta.run.live.ProcessLog): Psi boxes and the GPs' mean fields."""

from __future__ import annotations


class LearnerView:
    """The learner in the team's live view: every robot's newest Psi box in one message every PSI_PERIOD seconds
    and, every FIELD_PERIOD seconds, each GP's mean disturbance over an arena grid at the robot's newest heading."""

    PSI_PERIOD = 0.5  # s
    FIELD_PERIOD = 5.0  # s
    GRID = (13, 9)  # points along x, y

    def __init__(self, plog, scenario, source):
        import numpy as np

        from mrta.run import viz_processes as vp

        self.plog, self.source, self.vp = plog, source, vp
        self.kinds = {r.id: r.kind for r in scenario.robots}
        from mrta.sim.world import Arena

        a = getattr(scenario, "arena", None) or Arena()
        gx, gy = np.meshgrid(
            np.linspace(a.x_min + 0.1, a.x_max - 0.1, self.GRID[0]),
            np.linspace(a.y_min + 0.1, a.y_max - 0.1, self.GRID[1]),
        )
        self.points = np.column_stack([gx.ravel(), gy.ravel()])
        self.newest: dict = {}  # robot -> (x, t)
        self.boxes: dict = {}  # robot -> its newest (step, t, x, vertices)
        self.next_field = self.next_psi = 0.0

    def on_psi(self, st, vertices) -> None:
        self.newest[st.robot] = (st.x, st.t)
        self.boxes[st.robot] = (st.step, st.t, st.x, vertices)

    def tick(self, now: float) -> None:
        """From the main loop: the Psi boxes and the mean fields, when due (a GP prediction per robot, off the
        callbacks)."""
        import numpy as np

        if now >= self.next_psi and self.boxes:
            self.next_psi = now + self.PSI_PERIOD
            boxes = dict(self.boxes)
            rows = list(boxes.values())
            step, t = max(r[0] for r in rows), max(r[1] for r in rows)
            self.plog.submit(self.vp.log_psi, step, t, list(boxes), [r[2] for r in rows], [r[3] for r in rows])
        if now < self.next_field or not self.newest:
            return
        self.next_field = now + self.FIELD_PERIOD
        for rid, (x, t) in list(self.newest.items()):
            try:
                gp = self.source.model(rid)[0]
            except (KeyError, AttributeError):
                continue
            states = np.tile(np.asarray(x, dtype=float), (len(self.points), 1))
            states[:, :2] = self.points  # the grid's positions, the robot's own heading (and the rest)
            mean, _ = gp.box(states)
            self.plog.submit(self.vp.log_field, rid, t, self.points, mean)
