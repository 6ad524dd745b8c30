"""Throw control on the switch model: one closed-loop harness around the full plant
(harness.py, scenarios.py), the paper's open-loop baseline (openloop.py), a reduced design model
validated against the full one (reduced.py), cascade PID (pid.py), optimal voltage profiles
(optimal.py), nonlinear MPC with an EKF (mpc.py), and ``switch-casadi control`` (cli.py)."""
