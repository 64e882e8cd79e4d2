"""The experiment side: a MuJoCo world from the robot's own URDF, its sensors and motors, pushes, trials."""

from wbc_push.sim.simulation import Simulation

__all__ = ["Simulation"]
