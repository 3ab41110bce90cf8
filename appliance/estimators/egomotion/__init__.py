"""Stereo egomotion: the rigid motion of a rectified stereo rig between frames (paper 10's
point-to-line solver in twist form, with RANSAC, key frames and KITTI I/O)."""
