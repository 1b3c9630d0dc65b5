"""Labels over time, knowing nothing of the networks. In: positions [T, P, 3], per-point
features and per-frame label confidences. Out: tracklets (K-partite graph chains), one label
per tracklet from the L-q vote, and the rigid-pair check of the result."""
