# An arc of the transition graph: moving one joint across the boundary of
# from_node's shadow makes the part fall into to_node.
# Interface version 1. SI units, radians.

# Index of the start state in the graph's state list.
int32 from_node

# Index of the target state in the graph's state list.
int32 to_node

# Kinds of motion (the same constants as in PlanStep).
# TILT_UP: increase beta (joint "tilt").
uint8 TILT_UP=0
# TILT_DOWN: decrease beta.
uint8 TILT_DOWN=1
# OPEN: increase phi (joint "hinge").
uint8 OPEN=2
# CLOSE: decrease phi.
uint8 CLOSE=3
# STABLE_MOVE: a motion inside the shadow of from_node (no transition).
uint8 STABLE_MOVE=4

# One of the motion constants above.
uint8 motion

# Interval of the other joint (phi for a tilt, beta for a hinge motion) over
# which the arc holds, rad.
float64 other_joint_min
float64 other_joint_max

# Value of the moved joint at the shadow boundary, at the midpoint of the
# other joint's interval, rad.
float64 boundary_value

# Smallest and largest energy margin of the fall over the interval, metres
# of centre-of-gravity height.
float64 energy_margin_min
float64 energy_margin_max

# True when the arc was removed from the graph (e.g. by device limits).
bool removed

# Why the arc was removed; empty when removed is false.
string removed_reason
