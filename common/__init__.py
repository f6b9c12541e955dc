"""Layer 1, shared by every package: frames and quaternions (``frames``, NED/FRD, the one place
of conversions), input validation with messages naming the field and its range
(``validation``), the airframe's parameters (``airframe``), the MPC step's outcome code
(``mpc_status``: the solver sets it, the wire carries it, the ground station and the view
read it)."""
