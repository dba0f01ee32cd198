"""Shared test configuration.

Every test process talks DDS on loopback only and in its own domain, so parallel runs on one
machine never see each other.  ``ros_domain`` hands each ROS test a fresh domain id as well.
"""
import itertools
import os
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
CONFIG_DIR = ROOT / 'config'

os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
os.environ.setdefault('MPLBACKEND', 'Agg')
_BASE_DOMAIN = int(os.environ.get('ROS_DOMAIN_ID', '0') or 0) % 100
os.environ['ROS_DOMAIN_ID'] = str(_BASE_DOMAIN)
_domains = itertools.count(1)


@pytest.fixture
def ros_domain(monkeypatch):
    """A domain id of its own for this test (1..101), exported to child processes too."""
    domain = (_BASE_DOMAIN + next(_domains)) % 101 + 1
    monkeypatch.setenv('ROS_DOMAIN_ID', str(domain))
    monkeypatch.setenv('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    return domain


@pytest.fixture
def config_dir():
    return CONFIG_DIR


@pytest.fixture
def python_exe():
    return sys.executable
