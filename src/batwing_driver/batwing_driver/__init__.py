"""batwing_driver."""
