"""Layer 1: the MAVLink contract of the fleet.

    contract   who sends which message to whom, at what rate; ids, ports, names; the one place
               where our dataclasses are packed into and parsed from MAVLink
    codec      the per-step messages packed and parsed by precompiled structs (pymavlink's bytes)
    events     the one decoder of incoming telemetry: decode(msg, n_uavs) -> a typed event or
               None, every guard (sources, names, finite numbers, ranges) in one place
    transport  the UDP socket (Link), the .tlog writer, the boot beacon
"""
