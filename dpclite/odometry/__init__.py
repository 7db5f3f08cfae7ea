"""Sparse stereo visual odometry, the estimator DPC-Net corrects (chapter 5)."""
