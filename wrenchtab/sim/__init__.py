"""Closed-loop simulation: the seeds' experiments flown with a decoupling under test against the
exact physics (``simulate``); the plant, controller, trajectories and experiments it is made of."""
from .controller import NOISE_PRESETS, PAPER_GAINS, THESIS_GAINS, Gains, PIDController, design_gains
from .experiments import EXPERIMENTS, PAPER_EXPERIMENTS, Experiment, get_experiment
from .fleet import FLEET_EXPERIMENTS, FleetResult, simulate_fleet
from .linear import LinearPlant, closed_loop_step, linearize, magnetic_stiffness
from .plant import Amplifier, Plant, RigidBody
from .run import CONTROL_RATE, DEFAULT_SUBSTEPS, LOSS_LIMITS, SimulationResult, simulate
from .trajectory import Trajectory, TrajectoryBuilder, read_trajectory_csv


__all__ = ["Gains", "PIDController", "design_gains", "NOISE_PRESETS", "PAPER_GAINS", "THESIS_GAINS",
           "EXPERIMENTS", "PAPER_EXPERIMENTS", "Experiment", "get_experiment", "Amplifier", "Plant", "RigidBody",
           "CONTROL_RATE", "DEFAULT_SUBSTEPS", "LOSS_LIMITS", "SimulationResult", "simulate", "Trajectory",
           "TrajectoryBuilder", "read_trajectory_csv", "LinearPlant", "closed_loop_step", "linearize",
           "magnetic_stiffness", "FLEET_EXPERIMENTS", "FleetResult", "simulate_fleet"]
