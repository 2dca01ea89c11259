"""The learner in the team's live view (mrta.run.live.ProcessLog): Psi boxes and the GPs' mean fields."""

from __future__ import annotations


class LearnerView:
    """The learner in the team's live view: each robot's Psi box (PSI_EVERY-th answer) and, every
    FIELD_PERIOD seconds, its GP's mean disturbance over an arena grid at the robot's newest heading."""

    PSI_EVERY = 3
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
        self.count: dict = {}
        self.newest: dict = {}  # robot -> (x, t)
        self.next_field = 0.0

    def on_psi(self, st, vertices) -> None:
        self.newest[st.robot] = (st.x, st.t)
        n = self.count[st.robot] = self.count.get(st.robot, 0) + 1
        if n % self.PSI_EVERY == 1:
            self.plog.submit(self.vp.log_psi, st.robot, st.step, st.t, st.x, vertices)

    def tick(self, now: float) -> None:
        """From the main loop: the mean fields, when due (a GP prediction per robot, off the callbacks)."""
        import numpy as np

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
