"""Data: KITTI I/O and subsampling (chapter 3), the synthetic stereo world and radial distortion (chapter 4)."""
