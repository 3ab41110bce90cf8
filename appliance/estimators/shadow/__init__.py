"""Cast shadows told apart from moving objects (paper 02): foreground, Javed's colour-region
classification, the physics-based similarity feature CS, evaluation, the CLI and the estimator.

Label codes follow CDnet: 0 background, 50 cast shadow, 255 moving object.
"""

BACKGROUND, SHADOW, OBJECT = 0, 50, 255
