"""Vision: the stereo camera and its calibration, image pairs, blobs, stereo matching.

`camera` (pinhole + distortion, `StereoRig`), `rig_io` (OpenCV YAML), `frames` and `source`
(`StereoFrame`, `FrameSource`), `blobs` (threshold, morphology, labelling, sub-pixel
centroids), `stereo` (epipolar matching, triangulation), `stereo_calib` (chessboards → rig),
`video_source` (OpenCV cameras and files), `kernels` (the compiled hot path, numba optional).
"""
