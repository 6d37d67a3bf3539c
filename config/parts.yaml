# Parts library of cone_manipulator: name -> outline in the part frame (metres).
# vertices: a simple polygon, either orientation; only its convex hull touches the palms.
# center_of_gravity (optional): part frame, metres; default the area centroid of the outline.
parts:
  example:
    description: Irregular quadrilateral, 52 x 30 mm; the default part of the demos.
    vertices: [[0.0, 0.0], [0.045, 0.0], [0.052, 0.022], [0.012, 0.030]]
  rectangle_2to1:
    description: 2:1 rectangle, 60 x 30 mm (the conformance vectors' rectangle).
    vertices: [[0.0, 0.0], [0.06, 0.0], [0.06, 0.03], [0.0, 0.03]]
  right_triangle:
    description: Right triangle with legs 50 mm and 30 mm.
    vertices: [[0.0, 0.0], [0.05, 0.0], [0.0, 0.03]]
  pentagon:
    description: Irregular pentagon, about 65 x 37 mm (the conformance vectors' pentagon).
    vertices: [[0.0, 0.0], [0.05, 0.0], [0.058, 0.02], [0.025, 0.037], [-0.007, 0.017]]
  hex_nut:
    description: Hexagonal nut, 24 mm across flats (M16); its bore does not change the CG.
    vertices:
      - [0.013856406, 0.0]
      - [0.006928203, 0.012]
      - [-0.006928203, 0.012]
      - [-0.013856406, 0.0]
      - [-0.006928203, -0.012]
      - [0.006928203, -0.012]
  l_bracket:
    description: Non-convex L bracket, 50 x 40 mm, 12 mm thick legs; contacts use its hull.
    vertices: [[0.0, 0.0], [0.05, 0.0], [0.05, 0.012], [0.012, 0.012], [0.012, 0.04], [0.0, 0.04]]
