"""batwing_sim."""
