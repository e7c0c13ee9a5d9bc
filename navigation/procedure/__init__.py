"""The paper's procedure run on a case, driven by operator events and tracking results.

``events`` (the operator's typed vocabulary), ``session`` (:class:`ProcedureSession`, which
consumes events and frames and saves each completed step to the case), ``steps`` (what a
step does with its frames), ``calibration`` (pivot attempts, the drill axis), ``config``
(how strict the steps are) and ``runner`` (the chain of eq. 1 from a completed case).
Nothing here imports a simulator: :mod:`navigation.sim.operator` drives it from outside.
"""
