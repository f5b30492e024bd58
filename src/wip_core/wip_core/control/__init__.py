"""Control: the discrete PID and the gain check on the linearised loop."""
