"""Pure simulated soft robot: planar chain dynamics (3), qbmove springs, servo lag, sensors, obstacle."""
from soft_ilc_ros.sim.chain import PlanarChain, solve_small
from soft_ilc_ros.sim.robot import (QBMOVE_TICK, ROBOT_PRESETS, Measurement, ObstacleConfig, RobotConfig,
                                    SimulatedRobot, robot_config_from_dict, robot_preset, spring_energy)

__all__ = ['PlanarChain', 'solve_small', 'QBMOVE_TICK', 'ROBOT_PRESETS', 'Measurement', 'ObstacleConfig',
           'RobotConfig', 'SimulatedRobot', 'robot_config_from_dict', 'robot_preset', 'spring_energy']
