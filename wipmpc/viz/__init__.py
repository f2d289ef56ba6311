"""Plots, stroboscopic figures and animations of a :class:`wipmpc.log.SimulationLog`."""
