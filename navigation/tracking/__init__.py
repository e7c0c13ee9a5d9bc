"""Tracking: frames → marker poses, and the seams to the IGT world.

`tracker` (`Tracker`), `pose_refine` (stereo-noise weighted refit), `pose_source` (the
pose-source seam), `recording` + `replay` (`.dnrec`), `igtl_server` (OpenIGTLink),
`ndi_source` (NDI trackers).
"""
