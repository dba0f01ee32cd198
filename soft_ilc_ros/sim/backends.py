# Copyright 2026 soft_ilc_ros maintainers
#
# Redistribution and use in source and binary forms, with or without
# modification, are permitted provided that the following conditions are met:
#
#    * Redistributions of source code must retain the above copyright
#      notice, this list of conditions and the following disclaimer.
#
#    * Redistributions in binary form must reproduce the above copyright
#      notice, this list of conditions and the following disclaimer in the
#      documentation and/or other materials provided with the distribution.
#
#    * Neither the name of the copyright holder nor the names of its
#      contributors may be used to endorse or promote products derived from
#      this software without specific prior written permission.
#
# THIS SOFTWARE IS PROVIDED BY THE COPYRIGHT HOLDERS AND CONTRIBUTORS "AS IS"
# AND ANY EXPRESS OR IMPLIED WARRANTIES, INCLUDING, BUT NOT LIMITED TO, THE
# IMPLIED WARRANTIES OF MERCHANTABILITY AND FITNESS FOR A PARTICULAR PURPOSE
# ARE DISCLAIMED. IN NO EVENT SHALL THE COPYRIGHT HOLDER OR CONTRIBUTORS BE
# LIABLE FOR ANY DIRECT, INDIRECT, INCIDENTAL, SPECIAL, EXEMPLARY, OR
# CONSEQUENTIAL DAMAGES (INCLUDING, BUT NOT LIMITED TO, PROCUREMENT OF
# SUBSTITUTE GOODS OR SERVICES; LOSS OF USE, DATA, OR PROFITS; OR BUSINESS
# INTERRUPTION) HOWEVER CAUSED AND ON ANY THEORY OF LIABILITY, WHETHER IN
# CONTRACT, STRICT LIABILITY, OR TORT (INCLUDING NEGLIGENCE OR OTHERWISE)
# ARISING IN ANY WAY OUT OF THE USE OF THIS SOFTWARE, EVEN IF ADVISED OF THE
# POSSIBILITY OF SUCH DAMAGE.


"""
Choose the physics of a simulated robot: the planar-chain simulator or MuJoCo.

``robot.backend`` ('planar' default, or 'mujoco') selects it for a serial chain; the qbdelta
(:class:`~soft_ilc_ros.sim.mujoco_robot.DeltaConfig`, presets ``qbdelta`` and ``qbdelta_exp4``)
exists only on MuJoCo.  Both backends have the interface of
:class:`~soft_ilc_ros.sim.robot.SimulatedRobot`; MuJoCo is imported only when used.
:func:`make_simulated_robot` builds the robot of ``sim_driver``, ``soft-ilc simulate`` /
``teach --sim`` and the firmware emulator's ``--robot PRESET`` (one device per joint: the
qbdelta's actuators A1-A3).
"""
from __future__ import annotations

from typing import Any

from soft_ilc_ros.errors import ConfigError

__all__ = ['BACKENDS', 'is_delta', 'make_simulated_robot', 'robot_backend']

#: The simulator backends (``robot.backend``).
BACKENDS = ('planar', 'mujoco')


def is_delta(config: Any) -> bool:
    """Tell whether a robot configuration is the qbdelta (a DeltaConfig)."""
    return type(config).__name__ == 'DeltaConfig'


def robot_backend(sim: Any) -> str:
    """
    Return the backend of a SimDriverConfig (its ``robot.backend``) or of a bare configuration.

    A DeltaConfig is always 'mujoco'; a bare RobotConfig 'planar'.
    """
    config = getattr(sim, 'robot', sim)
    if is_delta(config):
        return 'mujoco'
    params = getattr(sim, 'params', None) or {}
    backend = params.get('robot.backend') or 'planar'
    if backend not in BACKENDS:
        raise ConfigError(f'robot.backend: must be one of {list(BACKENDS)}, got {backend!r}')
    return backend


def make_simulated_robot(sim: Any, backend: str | None = None):
    """
    Build a fresh simulated robot of a SimDriverConfig or a RobotConfig / DeltaConfig.

    Parameters
    ----------
    sim : SimDriverConfig, RobotConfig or DeltaConfig
        The robot (``sim.robot`` when present).
    backend : {'planar', 'mujoco'}, optional
        Overrides :func:`robot_backend`.

    """
    config = getattr(sim, 'robot', sim)
    backend = robot_backend(sim) if backend is None else backend
    if backend not in BACKENDS:
        raise ConfigError(f'robot.backend: must be one of {list(BACKENDS)}, got {backend!r}')
    if is_delta(config) and backend != 'mujoco':
        raise ConfigError(f'robot.backend: the qbdelta ({config.name}) needs the mujoco backend, '
                          f'got {backend!r}')
    if backend == 'mujoco':
        from soft_ilc_ros.sim.mujoco_robot import MujocoRobot
        return MujocoRobot(config)
    from soft_ilc_ros.sim.robot import SimulatedRobot
    return SimulatedRobot(config)
