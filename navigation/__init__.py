"""Intraoperative navigation: camera and stereo rig, simulated IR camera, image processing,
stereo triangulation, markers and their identification, the tracker, calibrations,
registration, the transform chain (paper eq. 1) and guidance, the display.
Imports from ``planning`` only."""
