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
Teaching by demonstration on the MuJoCo qbdelta (issue 13, deliverable 4 / acceptance 4).

The simulated hand moves the end-effector along a Cartesian path through the Exp. 4 obstacles
(between O1's columns, over O2), solved by the Delta IK; the recording becomes the rest-to-rest
trajectory CSV and its d(t) template, which ``soft-ilc simulate`` then learns on the same scene.
"""
from pathlib import Path

import numpy as np
import pytest

from soft_ilc_ros import cli
from soft_ilc_ros.experiment.runner import run_experiment
from soft_ilc_ros.experiment.teach import cartesian_path, ScriptedHand, teach_in_simulation
from soft_ilc_ros.model.delta import forward_kinematics, inverse_kinematics
from soft_ilc_ros.params.configs import load_experiment
from soft_ilc_ros.sim.delta_task import EXP4, O1_GEOMS, O2_GEOMS

ROOT = Path(__file__).resolve().parents[2]
CONFIG = ROOT / 'config' / 'paper_exp4_delta.yaml'
#: Plate-centre waypoints of the hand (m): T1, in line with O1's gap, past the columns, 3 cm up
#: over O2, T2 (the tool tip clears the barricade's top by 10 mm on the straight segments).
WAYPOINTS = '0.03,-0.06,-0.16;0,-0.045,-0.16;0,-0.015,-0.16;0,0.018,-0.13;0,0.06,-0.16'


def _tip_crossing(p, y_line):
    """Return the plate position where the path ``p`` (N, 3) first crosses ``y = y_line``."""
    k = int(np.flatnonzero((p[:-1, 1] < y_line) & (p[1:, 1] >= y_line))[0])
    return p[k + 1]


def test_scripted_hand_moves_the_delta_through_the_obstacles():
    """The Exp. 4 hand path via the IK, motors following: the tool touches nothing."""
    _, sim = load_experiment(CONFIG)
    geometry = sim.robot.geometry
    path = cartesian_path(EXP4.hand_path(), lambda p: inverse_kinematics(p, geometry))
    stats = {}
    t, q = teach_in_simulation(sim, ScriptedHand(path, stiffness=100.0, damping=1.5),
                               mode='follow', rate=100.0, stats=stats)
    assert t[-1] == pytest.approx(EXP4.duration + 0.5)
    p = forward_kinematics(q, geometry)
    p_hand = EXP4.path(t)
    assert np.max(np.abs(p - p_hand)) < 1.5e-3                 # within 1.5 mm of the hand
    # between the columns, over the barricade, from T1 to T2; no obstacle force at all
    inner = 0.5 * EXP4.column_gap - EXP4.column_radius - EXP4.tool_radius
    assert abs(_tip_crossing(p, EXP4.y_O1)[0]) < inner
    assert _tip_crossing(p, EXP4.y_O2)[2] > EXP4.z_work + 0.02
    assert np.linalg.norm(p[0] - EXP4.T1) < 1e-3 and np.linalg.norm(p[-1] - EXP4.T2) < 1e-3
    assert stats['peak_contact_force'] == 0.0
    assert set(stats['peak_force_by_obstacle']) == set(O1_GEOMS + O2_GEOMS)
    assert not any(stats['peak_force_by_obstacle'].values())


def test_teach_on_the_delta_round_trip_learns(tmp_path, capsys):
    """``soft-ilc teach --sim`` on the Delta -> CSV + d(t) -> task.yaml -> simulate: E falls."""
    out = tmp_path / 'demo'
    code = cli.main(['teach', '--sim', str(CONFIG), '--cartesian', WAYPOINTS,
                     '--segment-time', '1.0', '--mode', 'follow', '--hand-stiffness', '100',
                     '--hand-damping', '1.5', '--d-rest', '0.45', '--d-move', '0',
                     '--ramp', '0.4', '--out', str(out)])
    assert code == 0, capsys.readouterr().err
    for name in ('recording.csv', 'trajectory.csv', 'stiffness.csv', 'task.yaml'):
        assert (out / name).is_file(), name
    exp = load_experiment(out / 'task.yaml')
    assert exp.controller.trajectory.kind == 'csv' and exp.controller.stiffness.kind == 'csv'
    assert exp.sim.robot.name == 'qbdelta_exp4'                 # the same scene, 12-bit encoders
    ref = exp.controller.reference()
    assert np.max(np.abs(ref.qd[[0, -1]])) < 1e-8               # rest-to-rest
    p = forward_kinematics(ref.q, exp.sim.robot.geometry)
    # the fitted trajectory starts over T1, ends over T2 and goes between and over the obstacles
    assert np.linalg.norm(p[0] - EXP4.T1) < 1e-3 and np.linalg.norm(p[-1] - EXP4.T2) < 1e-3
    inner = 0.5 * EXP4.column_gap - EXP4.column_radius - EXP4.tool_radius
    assert abs(_tip_crossing(p, EXP4.y_O1)[0]) < inner
    assert _tip_crossing(p, EXP4.y_O2)[2] > EXP4.z_work + 0.02
    # d(t) template: stiff (0.45 rad) at rest, soft (0) while moving: delta = 0.55 +- 0.05 at R = 3
    d = exp.controller.stiffness_samples(ref)
    assert d[0] == pytest.approx([0.45] * 3) and d[-1] == pytest.approx([0.45] * 3)
    assert np.min(d) == 0.0
    res = run_experiment(exp.controller, exp.sim, 5)
    assert all(0.5 <= x <= 0.6 for x in res.delta), res.delta
    E = res.E
    assert not any(it.aborted for it in res.iterations)
    assert np.all(np.diff(E) < 0), E
    assert E[-1] < 0.6 * E[0], E
    # the first trial (r0 of (11) with the soft feedback) runs into the obstacles; by the fifth
    # the tool passes between O1's columns and over O2 without touching
    assert res.task[0]['contact_count'] > 0
    assert res.task[-1]['passed_O1'] and res.task[-1]['cleared_O2']
