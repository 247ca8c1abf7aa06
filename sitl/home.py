"""Where the simulated vehicles boot unless told otherwise."""

DEFAULT_HOME = (47.397742, 8.545594, 488.0)   # PX4 SITL's default home (Zurich): lat deg, lon deg, alt AMSL m
