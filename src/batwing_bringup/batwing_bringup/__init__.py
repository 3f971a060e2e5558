"""batwing_bringup."""
