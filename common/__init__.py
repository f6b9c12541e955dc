"""Layer 1, shared by every package: frames and quaternions (``frames``, NED/FRD, the one place
of conversions), input validation with messages naming the field and its range
(``validation``), the airframe's parameters (``airframe``)."""
