"""The closed-loop harness: the loop in Python and compiled, wip-simulate."""
