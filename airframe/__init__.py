"""The airframe: the vehicle description (TOML), its geometry and the mixer of eq. (42).

Below ``autopilot`` and ``sitl``, which both fly it; imports only the MAVLink layer (nothing).
"""
