# One step of a reorientation plan: a transition between two rest states.
# Interface version 1. SI units, radians, seconds.

# Rest state at the start of the step.
RestState from_state

# Rest state the step leads to.
RestState to_state

# Kinds of motion.
# TILT_UP: increase beta (joint "tilt").
uint8 TILT_UP=0
# TILT_DOWN: decrease beta.
uint8 TILT_DOWN=1
# OPEN: increase phi (joint "hinge").
uint8 OPEN=2
# CLOSE: decrease phi.
uint8 CLOSE=3
# STABLE_MOVE: a motion inside the shadow of from_state (no transition).
uint8 STABLE_MOVE=4

# One of the motion constants above.
uint8 motion

# Cone configuration at the end of the step.
ConeConfiguration configuration

# Energy margin of the fall, metres of centre-of-gravity height (positive:
# the part cannot roll past the target state even without dissipation);
# 0 for a STABLE_MOVE (no fall).
float64 energy_margin

# Time from the start of the trajectory at which the step begins, s.
float64 start_time
