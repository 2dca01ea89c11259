"""The allocator process's timing defaults (seconds): one home, read by the node and by its command line."""

STATE_TIMEOUT = 5.0  # lock-step: wait this long for a member's state before leaving it out of a step
PSI_TIMEOUT = 2.0  # lock-step: wait this long for the learner's Psi of a step
PSI_DEGRADED_WAIT = 0.05  # lock-step, after a Psi timeout: wait only this long until the learner catches up
PSI_MAX_AGE = 1.0  # use a robot's last Psi up to this age, then the nominal model
RESEND = 0.5  # lock-step: re-send a command whose resulting state is late this often
START_TIMEOUT = 60.0  # wait this long for the whole team before step 0
LEARNER_START_WAIT = 10.0  # robust mode: then this long for a learner before starting without one
SCHEDULES = ("event", "free")
SCHEDULE = "event"  # real time: step when every member's fresh state is in (allocator/node/event_gate.py), or "free"
