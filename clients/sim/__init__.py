"""The closed-loop simulator and what surrounds it: scenarios, the world's traffic, the
in-process transport, the audit, randomized sweeps, the paper's comparison, figures, and the
SUMO bridge."""
