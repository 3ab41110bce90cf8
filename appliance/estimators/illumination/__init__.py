"""Illumination estimation with the scene as its own light probe (paper 01).

Direct-sun and sky RGB intensities, and the sun's direction, from a fixed outdoor camera and a
3D model of the scene's diffuse surfaces: ``P_jl = k_jl (C_j A_l + S_j D_l max(0, N_j . L))``
plus the first bounce of interreflection.
"""
