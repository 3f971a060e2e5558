"""Shared node plumbing for the batwing packages (parameters, main loop, QoS)."""
