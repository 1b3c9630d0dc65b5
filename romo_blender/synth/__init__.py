"""The generator the networks are trained and evaluated on. In: a layout, a seed, a noise
preset, optionally a BVH file. Out: motion (procedural or retargeted BVH), whole synthetic
takes (a Capture plus its ground truth) and batches of independent training frames."""
