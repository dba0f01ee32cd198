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

"""ROS 2 parameters files, schema validation and typed configs (soft_ilc_ros.params)."""
import dataclasses
import math
from pathlib import Path
import textwrap

import numpy as np
import pytest

from soft_ilc_ros.errors import ConfigError
from soft_ilc_ros.params import configs, ros_yaml, schema

ROOT = Path(__file__).resolve().parents[2]
CONFIG = ROOT / 'config'
SHIPPED = sorted(CONFIG.glob('*.yaml'))


def write(tmp_path, text, name='p.yaml'):
    f = tmp_path / name
    f.write_text(textwrap.dedent(text))
    return f


# ------------------------------------------------------------------ flattening like ROS 2
def test_nested_and_dotted_spellings_flatten_to_the_same_names():
    nested = ros_yaml.flatten({'model': {'inertia': [0.005], 'qbmove': {'a': 6.7}}, 'R': 1.0})
    dotted = ros_yaml.flatten({'model.inertia': [0.005], 'model.qbmove.a': 6.7, 'R': 1.0})
    mixed = ros_yaml.flatten({'model': {'inertia': [0.005], 'qbmove.a': 6.7}, 'R': 1.0})
    assert nested == dotted == mixed == {'model.inertia': [0.005], 'model.qbmove.a': 6.7, 'R': 1.0}


def test_name_given_nested_and_dotted_is_an_error():
    with pytest.raises(ConfigError, match=r'model\.inertia: given twice'):
        ros_yaml.flatten({'model': {'inertia': [1.0]}, 'model.inertia': [2.0]})


def test_parse_params_nodes_namespaces_and_wildcard(tmp_path):
    f = write(tmp_path, """
        /**:
          ros__parameters:
            joints: [a, b]
            rate: 100.0
        controller:
          ros__parameters:
            R: 3.0
        /robots:
          sim_driver:
            ros__parameters:
              rate: 500.0
        """)
    nodes = ros_yaml.load_params_file(f)
    assert set(nodes) == {'**', 'controller', 'robots/sim_driver'}
    ctrl = ros_yaml.node_params(nodes, 'controller')
    assert ctrl == {'joints': ['a', 'b'], 'rate': 100.0, 'R': 3.0}
    sim = ros_yaml.node_params(nodes, '/robots/sim_driver')
    assert sim['rate'] == 500.0 and sim['joints'] == ['a', 'b']   # named section overrides /**
    assert ros_yaml.node_params(nodes, 'sim_driver') == {'joints': ['a', 'b'], 'rate': 100.0}


@pytest.mark.parametrize('pattern,node,ok', [
    ('/**', '/x', True), ('/**', '/ns/x', True), ('/*/x', '/ns/x', True), ('/*/x', '/x', False),
    ('/**/x', '/x', True), ('/**/x', '/a/b/x', True), ('x', '/x', True), ('/y', '/x', False)])
def test_node_name_wildcards(pattern, node, ok):
    assert ros_yaml.match_node(pattern, node) is ok


@pytest.mark.parametrize('text,match', [
    ('controller:\n  R: 1.0\n', r'did you forget "ros__parameters:"'),
    ('controller:\n  ros__parameters: [1, 2]\n', r'must be a mapping'),
    ('', r'empty file'),
    ('controller:\n  ros__parameters:\n    Q: [1, 0.01]\n',
     r'controller\.Q: ROS 2 arrays must be homogeneous.*1\.0'),
    ('controller:\n  ros__parameters:\n    Q: []\n', r'controller\.Q: empty array'),
    ('controller:\n  ros__parameters:\n    R: null\n', r'controller\.R: no value given'),
    ('controller:\n  ros__parameters:\n    Q: [[1.0], [2.0]]\n',
     r'controller\.Q: array elements must be'),
    ('controller:\n  ros__parameters:\n    R: 1.0\n   bad: [\n', r'invalid YAML at line'),
])
def test_structure_errors_are_precise(tmp_path, text, match):
    f = write(tmp_path, text)
    with pytest.raises(ConfigError, match=match):
        ros_yaml.load_params_file(f)


def test_missing_file():
    with pytest.raises(ConfigError, match='parameters file not found'):
        ros_yaml.load_params_file('/nonexistent/x.yaml')


# ------------------------------------------------------------------ validation against the schema
BASE = {'joints': ['qbmove1']}


def test_defaults_fill_in_and_per_joint_arrays_broadcast():
    v = schema.validate_params('controller', {'joints': ['j1', 'j2', 'j3']})
    assert v['model.inertia'] == [0.005] * 3 and v['model.damping'] == [0.02] * 3
    assert v['Q'] == [1.0, 0.01] and v['epsilon'] == 0.9 and v['alpha'] == 1.0 and v['R'] == 1.0
    # optional: left unset
    assert set(v) == {s.name for s in schema.CONTROLLER_SCHEMA if not s.optional}


def test_int_accepted_for_double_but_not_in_strict_mode():
    v = schema.validate_params('controller', {**BASE, 'R': 3})
    assert v['R'] == 3.0 and isinstance(v['R'], float)
    with pytest.raises(ConfigError,
                       match=r'controller\.R: ROS 2 reads 3 as an integer.*write 3\.0'):
        schema.validate_params('controller', {**BASE, 'R': 3}, strict=True)


@pytest.mark.parametrize('name,value,match', [
    ('R', -1.0, r'controller\.R: must be in \(0\.0, 1000000\.0\], got -1\.0'),
    ('R', 0.0, r'controller\.R: must be in \(0\.0'),
    ('R', 'big', r"controller\.R: expected a double, got string 'big'"),
    ('R', 1e-3 * 0 + math.inf, r'controller\.R: must be finite'),
    ('epsilon', 1.0, r'controller\.epsilon: must be in \[0\.0, 1\.0\), got 1\.0'),
    ('alpha', 0.0, r'controller\.alpha: must be in \(0\.0, 1\.0\]'),
    ('model.inertia', [0.005, 0.006],
     r'controller\.model\.inertia: must have one entry per joint \(1: qbmove1\)'),
    ('model.inertia', [-0.1],
     r'controller\.model\.inertia\[0\]: must be in \(0\.0, 100\.0\], got -0\.1'),
    ('model.spring', 'qbmov',
     r"controller\.model\.spring: must be one of qbmove\|linear, got 'qbmov' "
     r"\(did you mean 'qbmove'\?\)"),
    ('max_iterations', 2.5, r'controller\.max_iterations: expected an integer, got double 2\.5'),
    ('auto_update', 'yes please', r'controller\.auto_update: expected a bool'),
    ('Q', [1.0, 2.0, 3.0], r'controller\.Q: must have 2 or 4 elements, got 3'),
    ('R', [1.0], r'controller\.R: expected a single double, got an array'),
    ('joints', ['a', 'a'], r"controller\.joints: joint names must be unique, 'a' given twice"),
    ('joints', ['1bad'], r'controller\.joints: joint names must be ROS names'),
    ('control_rate', '1e3', r'YAML read it as a string'),
])
def test_bad_values_name_parameter_and_range(name, value, match):
    with pytest.raises(ConfigError, match=match):
        schema.validate_params('controller', {**BASE, name: value})


def test_scalar_for_per_joint_array():
    v = schema.validate_params('controller', {'joints': ['a', 'b'], 'model.inertia': 0.01})
    assert v['model.inertia'] == [0.01] * 2
    with pytest.raises(ConfigError,
                       match=r'controller\.model\.inertia: ROS 2 declares an array here; '
                             r'write \[0\.01\]'):
        schema.validate_params('controller', {'joints': ['a'], 'model.inertia': 0.01}, strict=True)


def test_unknown_parameter_lists_its_group():
    with pytest.raises(ConfigError,
                       match=r'controller\.pii\.zzzz: unknown parameter '
                             r'\(known: pii\.ki, pii\.kii, pii\.kp\)'):
        schema.validate_params('controller', {**BASE, 'pii.zzzz': 1.0})


def test_unknown_parameter_suggests_the_right_name():
    with pytest.raises(ConfigError, match=r'controller\.trajectory\.durtion: unknown parameter; '
                                          r'did you mean controller\.trajectory\.duration\?'):
        schema.validate_params('controller', {**BASE, 'trajectory.durtion': 2.0})


def test_required_joints_missing():
    with pytest.raises(ConfigError, match=r'controller\.joints: required parameter missing'):
        schema.validate_params('controller', {'R': 1.0})


def test_ros_builtin_parameters_are_tolerated():
    v = schema.validate_params('controller',
                               {**BASE, 'use_sim_time': False, 'qos_overrides./x.depth': 5})
    assert 'use_sim_time' not in v


def test_q_must_be_positive_definite():
    assert np.allclose(configs._q_matrix([1.0, 0.01]), np.diag([1.0, 0.01]))
    assert np.allclose(configs._q_matrix([2.0, 0.5, 0.5, 1.0]), [[2.0, 0.5], [0.5, 1.0]])
    not_pd = r'controller\.Q: must be symmetric positive definite.*eigenvalues'
    with pytest.raises(ConfigError, match=not_pd):
        configs._q_matrix([1.0, 0.0])
    with pytest.raises(ConfigError, match=not_pd):
        configs._q_matrix([1.0, -0.5])
    with pytest.raises(ConfigError, match=r'non-symmetric'):
        configs._q_matrix([1.0, 0.3, 0.0, 1.0])


def test_override_parsing():
    assert ros_yaml.parse_override('controller.stiffness.value=[0.17]') == (
        'controller', 'stiffness.value', [0.17])
    assert ros_yaml.parse_override('controller.R=3.0') == ('controller', 'R', 3.0)
    with pytest.raises(ConfigError, match='expected NODE.NAME=VALUE'):
        ros_yaml.parse_override('controller.R')
    with pytest.raises(ConfigError, match='must start with one of controller., sim_driver.'):
        ros_yaml.parse_override('robot.R=1.0')


# ------------------------------------------------------------------ schema consistency
def test_schema_defaults_are_valid_and_ros_typed():
    for node, specs in schema.SCHEMAS.items():
        names = [s.name for s in specs]
        assert len(names) == len(set(names)), node
        for s in specs:
            assert s.type in schema.ROS_TYPE_IDS, s.name
            assert s.description, s.name
            if s.default is None:
                continue
            # defaults pass their own validation in strict ROS typing
            schema.validate_params(node, {'joints': ['j'], s.name: s.default}, schema=specs,
                                   strict=True)
            f = schema.descriptor_fields(s)
            assert f['type'] == schema.ROS_TYPE_IDS[s.type] and f['read_only'] == s.read_only


def test_robust_defaults_match_the_learner():
    from soft_ilc_ros.ilc.learner import RobustOptions
    d = RobustOptions()
    v = schema.validate_params('controller', BASE)
    assert v['robust.q_filter_cutoff'] == d.q_filter_cutoff_hz
    assert v['robust.keep_best'] == d.keep_best
    for f in ('rollback_tolerance', 'gain', 'gain_shrink', 'min_gain', 'dead_zone', 'leak',
              'offline_velocity'):
        assert v[f'robust.{f}'] == getattr(d, f), f
    assert (v['robust.offline_velocity_cutoff'] or None) == d.offline_velocity_cutoff_hz
    covered = {'q_filter_cutoff_hz', 'offline_velocity_cutoff_hz'} | {
        s.name.split('.', 1)[1] for s in schema.CONTROLLER_SCHEMA if s.name.startswith('robust.')}
    assert {f.name for f in dataclasses.fields(RobustOptions)} <= covered


def test_descriptor_ranges():
    spec = next(s for s in schema.CONTROLLER_SCHEMA if s.name == 'epsilon')
    f = schema.descriptor_fields(spec)
    assert f['floating_point_range'] == (0.0, 1.0, 0.0)
    assert '[0.0, 1.0)' in f['additional_constraints']
    spec = next(s for s in schema.CONTROLLER_SCHEMA if s.name == 'max_iterations')
    assert schema.descriptor_fields(spec)['integer_range'] == (1, 1000000, 1)


# ------------------------------------------------------------------ shipped configs
@pytest.mark.parametrize('path', SHIPPED, ids=lambda p: p.name)
def test_shipped_configs_load_in_strict_ros_typing(path):
    exp = configs.load_experiment(path, strict=True)          # every double written as a double
    ctrl, sim = exp
    assert ctrl.joints == sim.joints and ctrl.n_joints == sim.robot.n_joints
    assert np.allclose(ctrl.Q, np.diag([1.0, 0.01])) and ctrl.epsilon == 0.9 and ctrl.alpha == 1.0
    assert ctrl.control_rate == 200.0
    # lab imperfections are on: encoder quantization (the paper configs: the preset's 12-bit
    # encoders, 2 pi/4096, no override), servo lag, friction, model mismatch
    assert sim.robot.quantization > 0
    if path.name.startswith('paper_exp'):
        assert sim.robot.quantization == pytest.approx(2.0 * math.pi / 4096)
        assert 'quantization' not in path.read_text()
    assert sim.robot.servo_time_constant > 0 and min(sim.robot.coulomb) > 0
    beta_true = np.array(sim.robot.damping)
    beta_model = np.array([m.damping for m in ctrl.models])
    assert np.all(np.abs(beta_model / beta_true - 1) >= 0.2)   # beta wrong by tens of percent
    # the same file starts the nodes: only ROS-representable values, doubles written with a dot
    for node, flat in ros_yaml.load_params_file(path).items():
        for name, value in flat.items():
            specs = schema.SCHEMAS[node.rsplit('/', 1)[-1]]
            spec = next((s for s in specs if s.name == name), None)
            assert spec is not None, f'{node}.{name}'
            if spec.scalar_type == 'double':
                vals = value if isinstance(value, list) else [value]
                assert all(isinstance(v, float) for v in vals), f'{node}.{name}'


def test_exp1_config_matches_the_paper():
    ctrl, sim = configs.load_experiment(CONFIG / 'paper_exp1.yaml')
    assert ctrl.R == 1.0 and ctrl.delta is None
    m = ctrl.models[0]
    assert (m.inertia, m.damping, m.load_torque) == (0.005, 0.02, 0.0)
    ref = ctrl.reference()
    # (27) as printed ends at 0.792 rad (the text says 0.7854: the coefficients are rounded)
    assert ref.t[-1] == pytest.approx(2.0) and ref.q[-1, 0] == pytest.approx(0.792, abs=1e-3)
    assert np.all(ctrl.stiffness_samples(ref) == 0.0)
    assert not sim.robot.gravity and sim.robot.obstacle is None


def test_exp2_and_exp3_configs():
    for n in (1, 2, 3):
        ctrl, sim = configs.load_experiment(CONFIG / f'paper_exp2_{n}dof.yaml')
        ref = ctrl.reference()
        # the paper's R = 3 on every joint; 3 dof with gains for the sampled, delayed loop
        assert ctrl.n_joints == n and ctrl.R == 3.0
        if n == 3:
            assert ctrl.synthesis == 'sampled' and ctrl.loop_delay_samples == 1
        assert ref.t[-1] == pytest.approx(20.0, abs=0.01)
        assert np.allclose(ref.q[0], [(-1) ** (i + 1) * math.pi / 12 for i in range(n)])  # (29)
        d = ctrl.stiffness_samples(ref)
        assert d.shape == (len(ref.t), n) and np.ptp(d, axis=0).min() > 0.05   # time-varying d
    assert sim.robot.parallel_stiffness[0] > 0 and sim.robot.gravity   # 3-dof base spring
    for d in (0.0, 0.17, 0.44):
        ctrl, sim = configs.load_experiment(CONFIG / 'paper_exp3.yaml',
                                            overrides=[f'controller.stiffness.value=[{d}]'])
        assert ctrl.stiffness_samples()[0, 0] == d and sim.robot.gravity
        assert ctrl.reference().q[-1, 0] == pytest.approx(0.0, abs=1e-3)   # (30)
        assert ctrl.R == 1.0


def test_impact_config_has_bar_and_pii_gains():
    ctrl, sim = configs.load_experiment(CONFIG / 'paper_exp1_impact.yaml')
    assert sim.robot.obstacle is not None and ctrl.pii_gains == (2.0, 2.0, 0.3)


def test_overrides_and_fingerprint_change():
    a = configs.load_experiment(CONFIG / 'paper_exp1.yaml')
    b = configs.load_experiment(CONFIG / 'paper_exp1.yaml', overrides=[('controller', 'R', 3.0)])
    c = configs.load_experiment(CONFIG / 'paper_exp1.yaml', overrides=['controller.delta=0.1'])
    assert b.controller.R == 3.0 and c.controller.R is None and c.controller.delta == 0.1
    assert len({a.fingerprint, b.fingerprint, c.fingerprint}) == 3
    assert a.fingerprint == configs.load_experiment(CONFIG / 'paper_exp1.yaml').fingerprint


def test_wildcard_section_shares_joints(tmp_path):
    text = (CONFIG / 'paper_exp1.yaml').read_text().replace('    joints: [qbmove1]\n', '')
    text += '/**:\n  ros__parameters:\n    joints: [qbmove1]\n'
    f = tmp_path / 'w.yaml'
    f.write_text(text)
    ctrl, sim = configs.load_experiment(f)
    assert ctrl.joints == sim.joints == ['qbmove1']


def test_sim_params_pass_through_to_robot_config():
    ctrl, sim = configs.load_experiment(CONFIG / 'paper_exp2_2dof.yaml', overrides=[
        'sim_driver.robot.noise_std=0.001', 'sim_driver.robot.damping=[0.03, 0.01]',
        "sim_driver.velocity_source='true'"])
    assert sim.robot.noise_std == 0.001 and tuple(sim.robot.damping) == (0.03, 0.01)
    assert sim.velocity_source == 'true'


def test_schema_and_yaml_modules_load_neither_the_learner_nor_scipy():
    import subprocess
    import sys
    code = ('import sys\n'
            'import soft_ilc_ros.params.schema, soft_ilc_ros.params.ros_yaml\n'
            'import soft_ilc_ros.params.configs\n'
            'bad = sorted(m for m in sys.modules if m.startswith(("scipy", "soft_ilc_ros.ilc",'
            ' "soft_ilc_ros.sim", "rclpy")))\n'
            'print(bad); sys.exit(1 if bad else 0)\n')
    proc = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True, cwd=ROOT)
    assert proc.returncode == 0, proc.stdout + proc.stderr


def test_unknown_names_are_refused_with_the_closest_known_one():
    names = ['joints', 'use_sim_time', 'qos_overrides./x.publisher.depth', 'abort_eror']
    with pytest.raises(ConfigError, match=r'^controller\.abort_eror: unknown parameter; did you '
                                          r'mean controller\.abort_error\?$'):
        schema.check_unknown('controller', names, schema.CONTROLLER_SCHEMA)
    schema.check_unknown('controller', names[:3], schema.CONTROLLER_SCHEMA)   # ROS's own pass


def test_every_writable_controller_parameter_says_when_it_takes_effect():
    writable = {s.name for s in schema.CONTROLLER_SCHEMA if not s.read_only}
    assert writable == {'homing_time', 'settle_time', 'auto_update', 'max_iterations',
                        'error_threshold', 'abort_error', 'state_timeout', 'record'}
    for s in schema.CONTROLLER_SCHEMA:
        if not s.read_only:
            assert 'takes effect at the next trial' in s.description, s.name
