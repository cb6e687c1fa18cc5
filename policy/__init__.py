"""Online 3D bin packing: environment, Placement Generator, heuristics, GOPT and PPO.

Free of MuJoCo and of the cell: it runs on grids of integers.
"""
