# A stable rest state of a part in the cone: one hull edge lies flush on one
# palm, a vertex touches the other palm (a three-point contact).
# Interface version 1. SI units, radians, angles counter-clockwise positive.

# Palm identifiers.
uint8 LEFT=0
uint8 RIGHT=1

# Index of the flush hull edge in the part's canonical convex-hull order
# (counter-clockwise from the vertex with the lowest x, then y).
# In requests: edge_index >= 0 selects the edge by index (edge_normal_angle
# is then ignored); edge_index = -1 (EDGE_BY_NORMAL) selects it by
# edge_normal_angle, the edge whose normal is within 1e-4 rad of it (as the
# nodes print states: e1/left (n=-0.3081)). In answers both are filled in.
int32 EDGE_BY_NORMAL=-1
int32 edge_index

# Outward normal angle of the flush hull edge in the part frame, rad, in
# (-pi, pi]. This is the edge's identity (compare modulo 2*pi); an index
# is not an identity across outlines.
float64 edge_normal_angle

# Palm the edge lies flush on: LEFT or RIGHT.
uint8 palm

# World-frame orientation of the part frame, rad (the rotation that maps
# part-frame coordinates to world directions).
float64 theta
