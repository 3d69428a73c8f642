"""Software-in-the-loop quadrotor simulator: models, AHRS, disturbances, scenarios."""
