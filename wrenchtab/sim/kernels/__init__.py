"""Numba kernels of the simulator: the rigid mover's equations of motion. They trust their inputs
(see ``wrenchtab.physics.kernels``)."""
