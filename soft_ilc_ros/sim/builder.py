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

"""Build a validated :class:`RobotConfig` from flat or nested parameters (``robot.*``)."""
from __future__ import annotations

import dataclasses
import math
from typing import Any, Mapping

import numpy as np

from soft_ilc_ros.errors import ConfigError
from soft_ilc_ros.model.spring import make_spring
from soft_ilc_ros.params.schema import check_element, check_value, ROBOT_SCHEMA
from soft_ilc_ros.sim.config import ObstacleConfig, robot_spec, RobotConfig
from soft_ilc_ros.sim.presets import robot_preset

__all__ = ['robot_config_from_dict']

#: Every key the builder accepts: the names of ROBOT_SCHEMA.
_KNOWN = tuple(s.name for s in ROBOT_SCHEMA)
_SCALAR_FIELDS = {f.name for f in dataclasses.fields(RobotConfig)} & set(_KNOWN)
_OBSTACLE_KEYS = {k[9:] for k in _KNOWN if k.startswith('obstacle.')}
_SPRING_PARAMS = tuple(k[7:] for k in _KNOWN if k.startswith('spring.'))


def _flatten(data: Mapping, prefix: str = '') -> dict:
    out = {}
    for k, v in data.items():
        if isinstance(v, Mapping):
            out.update(_flatten(v, f'{prefix}{k}.'))
        else:
            out[f'{prefix}{k}'] = v
    return out


def _as_bool(name: str, v: Any) -> bool:
    if isinstance(v, (bool, np.bool_)):
        return bool(v)
    if isinstance(v, str) and v.lower() in ('true', 'false'):
        return v.lower() == 'true'
    raise ConfigError(f'{name}: must be true or false, got {v!r}')


def _as_int(name: str, v: Any) -> int:
    integral = isinstance(v, (int, np.integer)) or (isinstance(v, float) and v.is_integer())
    if isinstance(v, bool) or not integral:
        raise ConfigError(f'{name}: must be an integer, got {v!r}')
    return int(v)


#: robot.* keys that apply to the qbdelta presets (DeltaConfig fields of the same meaning).
_DELTA_KEYS = ('gravity', 'g', 'damping', 'coulomb', 'coulomb_velocity', 'servo_time_constant',
               'servo_velocity_limit', 'motor_current_limit', 'position_limits', 'd_max',
               'quantization', 'noise_std', 'seed', 'sim_dt', 'motor_torque_constant')


def _delta_from_flat(base, flat: dict, backend: str, pre: str):
    """Apply robot.* parameters to a qbdelta preset (a DeltaConfig; MuJoCo only)."""
    if backend != 'mujoco':
        raise ConfigError(f'{pre}backend: the qbdelta preset {base.name!r} needs backend mujoco, '
                          f'got {backend!r}')
    kw: dict = {}
    for key, v in sorted(flat.items()):
        if key == 'n_joints':
            if _as_int(pre + key, v) != 3:
                raise ConfigError(f'{pre}n_joints: the qbdelta has 3 joints, got {v!r}')
        elif key == 'obstacle.enabled':
            if not _as_bool(pre + key, v):
                kw['obstacles'] = ()
        elif key in _DELTA_KEYS:
            if robot_spec(key).type == 'bool':
                v = _as_bool(pre + key, v)
            elif robot_spec(key).type == 'integer' and v is not None:
                v = _as_int(pre + key, v)
            kw[key] = v
        else:
            raise ConfigError(f'{pre}{key}: not a parameter of the qbdelta (allowed: '
                              f'{", ".join(_DELTA_KEYS + ("obstacle.enabled",))})')
    try:
        return dataclasses.replace(base, **kw)
    except ConfigError as exc:
        msg = str(exc)
        raise ConfigError(pre + msg[len('delta.'):] if msg.startswith('delta.') else msg) from exc


def robot_config_from_dict(data: Mapping[str, Any], prefix: str = 'robot.') -> RobotConfig:
    """
    Build and validate a :class:`RobotConfig` from parameters.

    Parameters
    ----------
    data : mapping
        Nested (``{'obstacle': {'enabled': True}}``) or flat dotted
        (``{'obstacle.enabled': True}``) parameters, with or without ``prefix`` in front of the
        names.  Keys: ``preset`` (start from :func:`robot_preset`, default 'custom'), every
        scalar/per-joint field of :class:`RobotConfig`, ``spring`` ('qbmove' | 'linear') with
        ``spring.a``, ``spring.k``, ``spring.m``, ``spring.stiffness``, ``spring.max_deflection``
        (scalar or one per joint), ``obstacle.enabled`` and ``obstacle.<field>`` of
        :class:`ObstacleConfig`, or ``obstacle.angle`` (+ optional ``obstacle.radius``) for a bar
        along a ray from the base.
    prefix : str
        Prefix stripped from the keys and used in error messages.

    Returns
    -------
    RobotConfig

    Raises
    ------
    ConfigError
        Unknown key or bad value; the message names ``<prefix><key>``, the allowed range and what
        came.

    """
    flat = _flatten(data)
    pre = prefix.rstrip('.') + '.' if prefix else ''
    flat = {(k[len(pre):] if pre and k.startswith(pre) else k): v for k, v in flat.items()}
    name = flat.pop('preset', 'custom')
    if not isinstance(name, str):
        raise ConfigError(f'{pre}preset: must be a preset name, got {name!r}')
    backend = flat.pop('backend', None)
    backend = 'planar' if backend is None else check_value(robot_spec('backend'), backend, pre)
    base = robot_preset(name)
    if not isinstance(base, RobotConfig):
        return _delta_from_flat(base, flat, backend, pre)
    kw: dict = {}
    spring_kind = None
    spring_params: dict = {}
    ob_kw: dict = {}
    for key, v in sorted(flat.items()):
        full = pre + key
        if key in _SCALAR_FIELDS:
            if robot_spec(key).type == 'bool':
                v = _as_bool(full, v)
            elif robot_spec(key).type == 'integer' and not (key == 'seed' and v is None):
                v = _as_int(full, v)
            kw[key] = v
        elif key == 'spring':
            spring_kind = v
        elif key.startswith('spring.') and key[7:] in _SPRING_PARAMS:
            spring_params[key[7:]] = v
        elif key.startswith('obstacle.') and key[9:] in _OBSTACLE_KEYS:
            ob_kw[key[9:]] = v
        else:
            allowed = sorted(_KNOWN)
            raise ConfigError(f'{full}: unknown robot parameter (allowed: {", ".join(allowed)})')
    n = check_value(robot_spec('n_joints'), kw.get('n_joints', base.n_joints), pre)
    if n != base.n_joints:
        # per-joint fields of the base that the user did not give are broadcast from its first
        # joint
        for f in ('link_mass', 'link_length', 'link_com', 'link_inertia', 'damping', 'coulomb',
                  'static_friction', 'parallel_stiffness', 'parallel_rest'):
            kw.setdefault(f, [getattr(base, f)[0]])
        kw.setdefault('springs', (base.springs[0],))
    if spring_kind is not None or spring_params:
        kind = spring_kind if spring_kind is not None else base.springs[0].kind
        kind = check_value(robot_spec('spring'), kind, pre)
        per = {}
        for p, v in spring_params.items():
            vals = list(v) if isinstance(v, (list, tuple)) else [v]
            if len(vals) == 1:
                vals = vals * n
            if len(vals) != n:
                raise ConfigError(f'{pre}spring.{p}: expected 1 or {n} values, got {len(vals)}')
            spec = robot_spec('spring.' + p)
            per[p] = [check_element(spec, x, f'{pre}spring.{p}' + (f'[{j}]' if n > 1 else ''))
                      for j, x in enumerate(vals)]
        springs = []
        for j in range(n):
            try:
                springs.append(make_spring(kind, **{p: vals[j] for p, vals in per.items()}))
            except ConfigError as exc:
                msg = str(exc)
                raise ConfigError(f'{pre}{msg}' if msg.startswith('spring') else f'{pre}spring: '
                                                                                 f'{msg}') from exc
        kw['springs'] = tuple(springs)
    if ob_kw:
        enabled = _as_bool(pre + 'obstacle.enabled', ob_kw.pop('enabled', True))
        if not enabled:
            kw['obstacle'] = None
        else:
            if 'link' in ob_kw:
                ob_kw['link'] = _as_int(pre + 'obstacle.link', ob_kw['link'])
            base_ob = base.obstacle
            if 'angle' in ob_kw:
                clash = sorted({'x', 'y', 'normal_angle'} & set(ob_kw))
                if clash:
                    raise ConfigError(f'{pre}obstacle.angle: give either angle (+ radius) or x, '
                                      f'y, normal_angle, not both (also got {", ".join(clash)})')
                angle = check_value(robot_spec('obstacle.angle'), ob_kw.pop('angle'), pre)
                radius = check_value(robot_spec('obstacle.radius'), ob_kw.pop('radius', 0.1), pre)
                ob_kw.update(x=radius * math.cos(angle), y=radius * math.sin(angle),
                             normal_angle=angle - math.pi / 2)
            elif 'radius' in ob_kw:
                raise ConfigError(f'{pre}obstacle.radius: only meaningful together with '
                                  'obstacle.angle')
            start = dataclasses.asdict(base_ob) if base_ob is not None else {}
            start.update(ob_kw)
            start['enabled'] = True
            kw['obstacle'] = ObstacleConfig(**start)
    kw['name'] = name
    try:
        return dataclasses.replace(base, **kw)
    except ConfigError as exc:
        msg = str(exc)
        if pre and msg.startswith('robot.') and pre != 'robot.':
            raise ConfigError(pre + msg[len('robot.'):]) from exc
        raise
