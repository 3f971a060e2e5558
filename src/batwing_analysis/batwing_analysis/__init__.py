"""batwing_analysis."""
