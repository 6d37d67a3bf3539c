# Limits of the manipulator's joints and palms.
# Interface version 1. SI units, radians.

# True: ignore the other fields and use the device's configured limits.
# False by default: limits left unset (all 0) are refused (OUT_OF_LIMITS).
bool use_defaults

# Range of the hinge opening phi (joint "hinge"), rad.
float64 phi_min
float64 phi_max

# Range of the tilt beta (joint "tilt"), rad.
float64 beta_min
float64 beta_max

# Length of each palm from the hinge, metres.
float64 palm_length

# True: the plan must not cross the hinge, i.e. a contact may not pass
# through the hinge point from one palm to the other.
bool forbid_hinge_crossing
