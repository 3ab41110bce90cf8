"""Pupil tracking (paper 05): deformable template, active contour, gaze mapping, eye regions."""
