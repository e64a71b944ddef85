"""Simulated data for the pipeline: a ray-cast synthetic tabletop (here), the MuJoCo printer cell (later)."""
