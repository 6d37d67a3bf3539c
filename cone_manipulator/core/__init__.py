"""The ROS-free core of cone_manipulator: the cone model, parts and their mechanics.

Modules (all angles in radians, lengths in metres; see ``docs/cone-model.md``):

- :mod:`.conventions`: frames and identities shared by everything: :class:`Palm`,
  :class:`StateId` (an edge, by its outward normal angle, on a palm), ``wrap_angle``,
  ``palm_direction``/``palm_normal`` (both palms' components: ``palm_frames``), ``gravity_weights``,
  ``catch_limit``/``is_caught``, ``flush_psi``/``flush_psis``/``flush_theta``.
- :mod:`.part`: :func:`make_part` validates an outline into a :class:`Part` (convex hull in
  canonical counter-clockwise order, CG, hull edges); :func:`load_parts_library`,
  :func:`resolve_part`.
- :mod:`.mechanics`: the quasi-static model. Placement and energy:
  ``cg_position(part, phi, psi)``, ``potential_energy(part, phi, beta, psi)``,
  ``support_vertices(part, phi, psi)``. States: ``all_states(part)``,
  ``state_id(part, edge_index, palm)``, ``rest_pose(part, state, phi, beta) -> RestPose``,
  ``check_state(part, state, phi, beta, palm_length) -> StateCheck``,
  ``stable_states(part, phi, beta, palm_length) -> list[RestPose]``,
  ``flush_slopes(part, edge_index, palm, phi)`` (condition 2 in closed form),
  ``stable_beta_intervals(part, state, phi, palm_length, beta_range)``. Falls:
  ``fall(part, phi, beta, theta_start, palm_length) -> FallResult`` and
  ``release_from_state(part, state, phi, beta, palm_length)``.
- :mod:`.conformance`: ``check_vectors(path)`` against ``shared/conformance/*.json``;
  ``cone-manipulator conformance FILE``.
"""

from .conventions import JOINT_NAMES, Palm, StateId, angle_difference, angles_close, catch_limit, is_caught, wrap_angle
from .mechanics import (Condition, Contact, FallResult, FlushPlacement, RestPose, StateCheck, all_states,
                        cg_position, check_state, fall, flush_slopes, potential_energy, release_from_state,
                        rest_pose, stable_beta_intervals, stable_states, state_id, support_vertices)
from .part import InvalidPartError, Part, load_parts_library, make_part, resolve_part

__all__ = [
    "JOINT_NAMES", "Palm", "StateId", "angle_difference", "angles_close", "catch_limit", "is_caught", "wrap_angle",
    "Condition", "Contact", "FallResult", "FlushPlacement", "RestPose", "StateCheck", "all_states", "cg_position",
    "check_state", "fall", "flush_slopes", "potential_energy", "release_from_state", "rest_pose",
    "stable_beta_intervals", "stable_states", "state_id", "support_vertices",
    "InvalidPartError", "Part", "load_parts_library", "make_part", "resolve_part",
]
