"""The IS-MPC controller (Sect. IV): prediction, stability constraint, cost, constraints, QP."""
