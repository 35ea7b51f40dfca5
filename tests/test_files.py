"""Writing files atomically (dgmp.files): the destination is the old file or the new one, never a part."""

import os
import stat

import numpy as np
import pytest

from dgmp import files


def test_text_is_written_and_replaced_with_no_leftovers(tmp_path):
    path = files.atomic_write_text(tmp_path / "sub" / "a.txt", "one\n")
    assert path.read_text() == "one\n"
    files.atomic_write_text(path, "two\r\n", newline="")
    assert path.read_bytes() == b"two\r\n"
    files.atomic_write_bytes(path, b"\x00three")
    assert path.read_bytes() == b"\x00three"
    assert sorted(p.name for p in path.parent.iterdir()) == ["a.txt"]


def test_permissions_follow_the_umask_not_the_temporary_file(tmp_path):
    old = os.umask(0o022)
    try:
        path = files.atomic_write_text(tmp_path / "r.json", "{}")
    finally:
        os.umask(old)
    assert stat.S_IMODE(path.stat().st_mode) == 0o644


def test_a_failing_writer_leaves_the_old_file_and_no_temporary_one(tmp_path):
    path = files.atomic_write_text(tmp_path / "plan.npz", "old")
    with pytest.raises(RuntimeError):
        with files.atomic_path(path, ".npz") as tmp, open(tmp, "wb") as fh:
            np.savez(fh, q=np.zeros(3))
            raise RuntimeError("interrupted")
    assert path.read_text() == "old"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["plan.npz"]
    with files.atomic_path(path, ".npz") as tmp, open(tmp, "wb") as fh:
        np.savez(fh, q=np.arange(3.0))
    assert np.array_equal(np.load(path)["q"], [0.0, 1.0, 2.0])
