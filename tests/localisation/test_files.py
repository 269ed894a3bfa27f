import os
import stat

import pytest

from localisation.files import atomic_write, write_atomic


def test_a_write_lands_whole_in_a_new_folder(tmp_path):
    path = tmp_path / "new" / "result.json"
    write_atomic(path, '{"ok": true}')
    assert path.read_text() == '{"ok": true}'
    assert [p.name for p in path.parent.iterdir()] == ["result.json"]


def test_a_write_that_fails_half_way_leaves_the_old_file_and_no_temporary_one(tmp_path):
    path = tmp_path / "clouds.npz"
    path.write_bytes(b"old")

    def half(f):
        f.write(b"half of the ")
        raise OSError("disk full")

    with pytest.raises(OSError, match="disk full"):
        atomic_write(path, half)
    assert path.read_bytes() == b"old"
    assert [p.name for p in tmp_path.iterdir()] == ["clouds.npz"]


def test_a_new_file_gets_the_umask_mode_and_a_replaced_one_keeps_its_own(tmp_path):
    old = os.umask(0o027)
    try:
        atomic_write(tmp_path / "new.bin", lambda f: f.write(b"x"))
        assert stat.S_IMODE((tmp_path / "new.bin").stat().st_mode) == 0o640
        kept = tmp_path / "kept.bin"
        kept.write_bytes(b"old")
        kept.chmod(0o604)
        atomic_write(kept, lambda f: f.write(b"new"))
        assert stat.S_IMODE(kept.stat().st_mode) == 0o604 and kept.read_bytes() == b"new"
    finally:
        os.umask(old)
