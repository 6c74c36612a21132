"""The on-line loop, driven by sample stamps and never by a clock: rest-pose extraction, the
pose window, acceptance rules and the :class:`~cable_calibration.online.calibrator.Calibrator`
that replay and the node share. Imports estimation and the model."""
