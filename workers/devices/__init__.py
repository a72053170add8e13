"""Recording devices: calibration from a video of the printed board, and its job."""
