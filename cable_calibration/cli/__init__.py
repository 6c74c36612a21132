"""The ``cable-calibration`` command line, its text reports and plots."""
