"""tripod_scenario: the paper's scenario, its disturbance and the sensor specification.

The bottom layer below the simulator, the estimator and the controller (DESIGN.md section 1):
one owner for each value of a run.
"""
from tripod_scenario.disturbance import DisturbanceSchedule
from tripod_scenario.scenario import PROFILES, ScenarioConfig, load_scenario
from tripod_scenario.sensors import (
    REGISTRY,
    SENSORS,
    BasePoseNoise,
    EncoderNoise,
    ImuNoise,
    SensorDef,
    SensorSpec,
)

__all__ = ["BasePoseNoise", "DisturbanceSchedule", "EncoderNoise", "ImuNoise", "PROFILES",
           "REGISTRY", "SENSORS", "ScenarioConfig", "SensorDef", "SensorSpec", "load_scenario"]
