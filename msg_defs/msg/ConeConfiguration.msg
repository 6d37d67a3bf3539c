# A configuration of the cone (the two joints of the manipulator).
# Interface version 1. Radians.

# Hinge opening angle between the palms (joint "hinge"), rad, 0 < phi < pi.
float64 phi

# Tilt of the cone frame relative to the world frame (joint "tilt"), rad,
# counter-clockwise positive.
float64 beta
