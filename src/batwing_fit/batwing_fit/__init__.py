"""batwing_fit: the twin's parameters identified from rig bags (README.md)."""
