# Geometry of a planar part.
# Interface version 1. SI units (metres).

# Name of a part in the manipulator's part library. Empty: use outline.
string name

# Outline of the part: a simple polygon in the part frame, metres (z is
# ignored). Only its convex hull touches the palms.
geometry_msgs/Polygon outline

# True: center_of_gravity is given. False: the centre of gravity is the area
# centroid of the outline.
bool has_center_of_gravity

# Centre of gravity in the part frame, metres (z is ignored). Used only when
# has_center_of_gravity is true.
geometry_msgs/Point center_of_gravity
