"""Silhouette shapes: contours from binary masks, descriptors (height functions with dynamic-
programming matching, paper 15's symmetry-set strings, paper 12's attributed keypoints) and the
exemplar classifier the objects tracker names its tracks with."""
