"""The three layers stay apart: pure packages never import rclpy (nor the ROS node adapters)."""
import ast
import subprocess
import sys
from pathlib import Path

import pytest

PKG = Path(__file__).resolve().parents[2] / 'soft_ilc_ros'
PURE = ['model', 'ilc', 'sim', 'qbmove', 'driver', 'recording', 'experiment']
PURE_MODULES = ['errors', 'params', 'cli', 'atomic']
FORBIDDEN = ('rclpy', 'soft_ilc_ros.nodes', 'sensor_msgs', 'std_msgs', 'std_srvs',
             'geometry_msgs', 'diagnostic_msgs', 'lifecycle_msgs', 'rosidl_runtime_py')


def _pure_files():
    files = [p for d in PURE for p in sorted((PKG / d).rglob('*.py'))]
    files += [PKG / f'{m}.py' for m in PURE_MODULES if (PKG / f'{m}.py').exists()]
    return files


def _imports(path: Path):
    tree = ast.parse(path.read_text(), filename=str(path))
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for alias in node.names:
                yield alias.name
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            yield node.module
        elif isinstance(node, ast.ImportFrom) and node.level and node.module == 'nodes':
            yield 'soft_ilc_ros.nodes'


@pytest.mark.parametrize('path', _pure_files(), ids=lambda p: str(p.relative_to(PKG)))
def test_pure_module_imports_no_ros(path):
    bad = [m for m in _imports(path) if m.split('.')[0] in FORBIDDEN or m.startswith(FORBIDDEN)]
    assert not bad, f'{path.relative_to(PKG)} imports ROS modules {bad}; keep the pure layer pure'


def test_importing_every_pure_module_loads_no_rclpy():
    mods = []
    for path in _pure_files():
        rel = path.relative_to(PKG.parent).with_suffix('')
        parts = list(rel.parts)
        if parts[-1] == '__init__':
            parts = parts[:-1]
        mods.append('.'.join(parts))
    code = ('import importlib, sys\n'
            f'for m in {mods!r}:\n'
            '    importlib.import_module(m)\n'
            'bad = sorted(m for m in sys.modules if m.split(".")[0] in '
            f'{FORBIDDEN!r})\n'
            'print(bad); sys.exit(1 if bad else 0)\n')
    proc = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                          cwd=PKG.parent)
    assert proc.returncode == 0, proc.stdout + proc.stderr
