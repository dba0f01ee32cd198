"""Atomic writes leave either the old or the new content, never a partial file or a stray temp file."""
import os

import pytest

from soft_ilc_ros.atomic import atomic_write_bytes, atomic_write_text, atomic_writer


def test_replaces_content_and_leaves_no_temp(tmp_path):
    p = tmp_path / 'state.json'
    atomic_write_text(p, 'old')
    atomic_write_text(p, 'new')
    assert p.read_text() == 'new'
    assert sorted(os.listdir(tmp_path)) == ['state.json']
    assert (p.stat().st_mode & 0o777) == 0o666 & ~_umask()


def _umask():
    m = os.umask(0)
    os.umask(m)
    return m


def test_failure_mid_write_keeps_old_content(tmp_path):
    p = tmp_path / 'r.bin'
    atomic_write_bytes(p, b'good')
    with pytest.raises(RuntimeError):
        with atomic_writer(p, 'wb') as f:
            f.write(b'half')
            raise RuntimeError('killed')
    assert p.read_bytes() == b'good'
    assert sorted(os.listdir(tmp_path)) == ['r.bin']


def test_rejects_append_mode(tmp_path):
    with pytest.raises(ValueError, match='mode'):
        with atomic_writer(tmp_path / 'x', 'ab'):
            pass
