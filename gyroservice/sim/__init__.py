"""Simulated IMU data: the paper's error model and scenarios."""

from .imu import ImuErrors, Pose, effective_errors_ned, measure, simulate_static
from .scenarios import Scenario, paper_scenario, paper_scenarios

__all__ = [
    "ImuErrors",
    "Pose",
    "Scenario",
    "effective_errors_ned",
    "measure",
    "paper_scenario",
    "paper_scenarios",
    "simulate_static",
]
