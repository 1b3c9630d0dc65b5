"""Labelled markers to a skeleton and its motion. In: a labelled Capture (layout marker
names) and SolveParams. Out: a SolveResult (root translation, local quaternions, the take's
skeleton), after gap filling, the solver networks, hybrid IK, flip repair and refinement."""
