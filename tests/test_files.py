"""File I/O of core/files.py: atomic writes honour the umask; corrupt files are CorruptFileError."""
import os
import stat

import pytest

from pe_mujoco.control.policy_files import PolicyFileError
from pe_mujoco.core.files import CorruptFileError, read_json, write_json, write_text


@pytest.mark.parametrize("umask", [0o022, 0o077, 0o002])
def test_atomic_writes_honour_the_umask(tmp_path, umask):
    previous = os.umask(umask)
    try:
        path = write_text(tmp_path / "out.txt", "x")
    finally:
        os.umask(previous)
    assert stat.S_IMODE(path.stat().st_mode) == 0o666 & ~umask


def test_a_corrupt_result_file_is_not_a_policy_error(tmp_path):
    path = write_json(tmp_path / "results.json", {"a": 1})
    path.write_text('{"a": ')
    with pytest.raises(CorruptFileError) as raised:
        read_json(path)
    assert not isinstance(raised.value, PolicyFileError)
