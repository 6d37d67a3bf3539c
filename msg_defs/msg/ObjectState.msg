# State of the part in the manipulator, as predicted, simulated or sensed.
# Interface version 1. SI units, radians, world frame (gravity is -y).

# Time stamp and frame of the estimate.
std_msgs/Header header

# Where the state comes from.
uint8 SOURCE_MODEL=0
uint8 SOURCE_SIMULATION=1
uint8 SOURCE_SENSOR=2

# One of the SOURCE_* constants.
uint8 source

# Position of the part's centre of gravity in the world frame (origin at the
# hinge), metres. The model (SOURCE_MODEL) knows the pose only with a rest
# state: with has_rest_state false (nothing known, e.g. before the first
# execution, or lost) x, y and theta are 0 and the contacts false.
float64 x
float64 y

# World-frame orientation of the part frame, rad.
float64 theta

# True while the part touches the left palm.
bool left_palm_contact

# True while the part touches the right palm.
bool right_palm_contact

# True when the part is at rest (not moving).
bool at_rest

# True when rest_state holds the rest state the part is in. The model
# (SOURCE_MODEL) reports the state it tracks also while the palms move (then
# at_rest is false); the simulation (SOURCE_SIMULATION) reports one only while
# the part is at rest.
bool has_rest_state

# The rest state the part is in; valid only when has_rest_state is true.
RestState rest_state

# True when the part was dropped or is lost (not held by the palms).
bool lost
