"""The simulator: everything simulated on the navigation side (the robot's is in `robot.sim`).

Product code never imports this package (`tests/test_layering.py`).  `camera` +
`camera_config` + `spots` + `sensor` + `board` (the simulated IR stereo camera), `scene`,
`world` (the operating field with ground truth) and `error_model` (its named error sources),
`jaw_motion` + `patient_motion`, `motions` + `operator_hands` + `operator` (the simulated
operator, who performs the procedure from outside), `pivot`, `calibration`, `hand` +
`freehand` + `campaign` (simulated freehand drilling), `procedure_truth`, `bench_tracking`
and `bench_recognizer`.
"""
