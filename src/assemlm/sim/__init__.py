"""Physical verification in pybullet (DESIGN 12): scenes of assembly steps, convex
decompositions, the checks of a placement, and the ``verify`` stage."""
