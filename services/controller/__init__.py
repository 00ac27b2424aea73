"""The controller service: MPC path tracking (OSQP), thrust mapping, evasive manoeuvre."""
