"""The model and its integrator: the paper's equations, the stick-slip RK4."""
