"""Atomic writes (planning.atomic): all or nothing, with ordinary file permissions."""

import os
import stat

import pytest

from planning.atomic import atomic_path, write_text_atomic


def test_write_replaces_atomically_with_umask_permissions(tmp_path):
    target = tmp_path / "sub" / "report.json"
    write_text_atomic(target, "one")
    write_text_atomic(target, "two")
    assert target.read_text() == "two"
    umask = os.umask(0)
    os.umask(umask)
    assert stat.S_IMODE(target.stat().st_mode) == 0o666 & ~umask
    assert [p.name for p in target.parent.iterdir()] == ["report.json"]


def test_failed_write_leaves_the_old_file_and_no_temporary(tmp_path):
    target = tmp_path / "a.txt"
    target.write_text("keep")
    with pytest.raises(RuntimeError):
        with atomic_path(target) as tmp:
            tmp.write_text("half")
            raise RuntimeError("interrupted")
    assert target.read_text() == "keep"
    assert [p.name for p in tmp_path.iterdir()] == ["a.txt"]
