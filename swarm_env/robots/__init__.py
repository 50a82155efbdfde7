"""Differential-drive robots: URDF model, PyBullet world, DFL tracker, the two-loop scheme.

:mod:`.world` is the only module of the package that imports PyBullet; :mod:`.model` and
:mod:`.tracking` are numpy only.
"""
