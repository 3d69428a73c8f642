"""The autopilot: the bounded attitude law (Guerrero-Castellanos et al., 2011) and its loop."""
