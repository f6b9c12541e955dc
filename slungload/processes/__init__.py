"""The processes of the SITL fleet as thin shells around the algorithms: ``physics_node`` (the
world as a MAVLink peer, with ``autopilot_standin``), ``onboard_node`` (one UAV's flight
control, with ``autopilot_link`` to a real autopilot), ``gcs_node`` (the ground station);
``commands`` registers them on the CLI (``slungload physics|onboard|gcs``)."""
