import pytest

from app.files import write_atomic
from localisation.dataset import atomic_write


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
