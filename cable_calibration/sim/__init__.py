"""Simulated robots and sensor streams, and the pose accuracy a geometry gives against the
truth. Imports estimation (pose selection) and the model; the on-line loop never imports it."""
