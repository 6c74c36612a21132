"""The on-line loop, driven by sample stamps and never by a clock: rest-pose extraction, the
pose window, change detection and recovery from a change, the trial of one identification,
acceptance rules and the :class:`~cable_calibration.online.calibrator.Calibrator` that
replay and the node share. Imports estimation and the model."""
