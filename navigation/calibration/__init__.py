"""Parameter operation: pivot calibration (eq. 3), digitization (eq. 2), registration.

`pivot` + `pivot_quality` + `pose_stack`, `digitize`, `registration` (paired points, FRE, TRE).
"""
