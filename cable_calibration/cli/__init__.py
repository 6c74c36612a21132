"""The ``cable-calibration`` command line and its text reports."""
