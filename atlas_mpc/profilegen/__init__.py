"""Generators of the profiles in ``cueing_profiles/``.

``python -m atlas_mpc.profilegen [--out DIR]`` regenerates every profile
deterministically. The synthetic generators need only NumPy.
"""
