"""Atomic writes: complete files with ordinary permissions, nothing left on failure."""

import json
import os
import stat

import pytest

from nerfreach.io_utils import atomic_save, atomic_write_json, atomic_write_text


def test_atomic_write_replaces_and_keeps_ordinary_mode(tmp_path):
    target = tmp_path / "sub" / "out.json"
    atomic_write_json(target, {"a": 1})
    atomic_write_json(target, {"a": 2})
    assert json.loads(target.read_text()) == {"a": 2}
    umask = os.umask(0)
    os.umask(umask)
    assert stat.S_IMODE(target.stat().st_mode) == 0o666 & ~umask
    assert [p.name for p in target.parent.iterdir()] == ["out.json"]


def test_failed_save_keeps_the_old_file(tmp_path):
    target = tmp_path / "figure.png"
    atomic_write_text(target, "old")

    def failing_writer(temporary):
        with open(temporary, "w") as stream:
            stream.write("half")
        raise RuntimeError("disk full")

    with pytest.raises(RuntimeError):
        atomic_save(target, failing_writer)
    assert target.read_text() == "old"
    assert [p.name for p in tmp_path.iterdir()] == ["figure.png"]
