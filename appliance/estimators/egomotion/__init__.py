"""Stereo egomotion: the rigid motion of a rectified stereo rig between frames (paper 10's
point-to-line solver in twist form, with RANSAC, key frames and KITTI I/O)."""

from enum import StrEnum


class Motion(StrEnum):
    """What one stereo step found (published as the ``motion`` label)."""

    START = "start"
    MOVED = "moved"
    STILL = "still"
    LOST = "lost"
