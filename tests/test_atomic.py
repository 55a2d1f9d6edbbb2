"""emrec.atomic: the one way emrec writes a file."""

from __future__ import annotations

import pytest

from emrec.atomic import TMP_PREFIX, write_atomically


@pytest.mark.parametrize("durable", [False, True])
def test_a_failed_write_keeps_the_old_file_and_leaves_nothing(tmp_path, durable):
    target = tmp_path / "out.json"
    write_atomically(target, lambda tmp: tmp.write_text("old"), durable=durable)

    def half_then_fail(tmp):
        tmp.write_text("ne")  # part of the new file reached the disk
        raise OSError("disk full")

    with pytest.raises(OSError, match="disk full"):
        write_atomically(target, half_then_fail, durable=durable)
    assert target.read_text() == "old"
    assert [p.name for p in tmp_path.iterdir()] == ["out.json"]


def test_the_new_file_replaces_the_old_one_in_a_folder_made_for_it(tmp_path):
    target = tmp_path / "a" / "b" / "plot.png"
    seen = []

    def write(tmp):
        # Beside the target, hidden, and with its suffix (matplotlib and OpenCV read the format from it).
        seen.append(tmp)
        tmp.write_bytes(b"new")

    assert write_atomically(target, write) == target
    assert target.read_bytes() == b"new"
    assert seen[0].parent == target.parent and seen[0].name.startswith(TMP_PREFIX) and seen[0].suffix == ".png"
    assert not seen[0].exists()
