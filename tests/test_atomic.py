"""Atomic writes onto what is already at the target: a symlink is written through, a FIFO or a
character device is written into (never replaced by a plain file), a directory is refused."""

from __future__ import annotations

import json
import os
import stat
import tempfile
import threading
from pathlib import Path

import pytest
from typer.testing import CliRunner

from uamp.atomic import OutputPathError, write_atomic, write_json
from uamp.cli import app


@pytest.fixture
def char_device(tmp_path: Path) -> Path:
    """A character device that is safe to write to: a null device made in ``tmp_path`` (as root),
    else /dev/null, which an unprivileged process cannot replace (so a regression fails loudly
    without wrecking /dev). Never the real /dev/null as root."""
    path = tmp_path / "null"
    try:
        os.mknod(path, stat.S_IFCHR | 0o666, os.makedev(1, 3))
        with open(path, "w") as fh:  # a nodev mount refuses to open it
            fh.write("")
        return path
    except OSError:
        path.unlink(missing_ok=True)
    if os.access("/dev", os.W_OK):
        pytest.skip("privileged, and no null device can be made in the test folder")
    return Path("/dev/null")


def _fifo_reader(path: Path) -> tuple[threading.Thread, list[str]]:
    got: list[str] = []
    thread = threading.Thread(target=lambda: got.append(path.read_text()), daemon=True)
    thread.start()
    return thread, got


def test_a_symlink_is_written_through_its_target_replaced_and_the_link_kept(tmp_path):
    target = tmp_path / "results" / "run.json"
    target.parent.mkdir()
    target.write_text("old")
    os.chmod(target, 0o640)
    link = tmp_path / "latest.json"
    link.symlink_to(Path("results") / "run.json")
    write_json(link, {"V_avg": 1.5})
    assert link.is_symlink() and os.readlink(link) == str(Path("results") / "run.json")
    assert json.loads(target.read_text()) == {"V_avg": 1.5}
    assert stat.S_IMODE(target.stat().st_mode) == 0o640  # the replaced file keeps its permissions
    assert sorted(p.name for p in target.parent.iterdir()) == ["run.json"]  # no temporary file left
    # a link to nothing yet: the file it names is created, the link stays
    dangling = tmp_path / "next.json"
    dangling.symlink_to(tmp_path / "later" / "next-run.json")
    write_json(dangling, [1, 2])
    assert dangling.is_symlink() and json.loads((tmp_path / "later" / "next-run.json").read_text()) == [1, 2]


def test_a_fifo_is_written_into_not_replaced(tmp_path):
    fifo = tmp_path / "pipe"
    os.mkfifo(fifo)
    thread, got = _fifo_reader(fifo)
    write_json(fifo, {"R_success": 0.5})
    thread.join(timeout=10)
    assert stat.S_ISFIFO(os.lstat(fifo).st_mode)
    assert json.loads(got[0]) == {"R_success": 0.5}
    assert sorted(p.name for p in tmp_path.iterdir()) == ["pipe"]


def test_a_character_device_is_written_into_and_a_failed_write_leaves_no_spool(char_device, tmp_path,
                                                                              monkeypatch):
    before = os.lstat(char_device)
    spool = tmp_path / "spool"
    spool.mkdir()
    monkeypatch.setattr(tempfile, "tempdir", str(spool))
    write_json(char_device, {"x": 1})

    def failing(tmp: Path) -> None:
        tmp.write_text("half")
        raise RuntimeError("writer failed")

    with pytest.raises(RuntimeError, match="writer failed"):
        write_atomic(char_device, failing)
    after = os.lstat(char_device)
    assert stat.S_ISCHR(after.st_mode) and (after.st_ino, after.st_rdev) == (before.st_ino, before.st_rdev)
    assert list(spool.iterdir()) == []


def test_a_directory_is_refused_before_anything_is_written(tmp_path):
    folder = tmp_path / "out"
    folder.mkdir()
    (folder / "keep.txt").write_text("mine")
    with pytest.raises(OutputPathError, match=f"cannot write {folder}: it is a directory"):
        write_json(folder, {"a": 1})
    calls = []
    with pytest.raises(OutputPathError):
        write_atomic(folder, calls.append)
    assert calls == [] and sorted(p.name for p in folder.iterdir()) == ["keep.txt"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]


@pytest.mark.parametrize("kind", ["fifo", "symlink", "device", "directory"])
def test_json_output_onto_a_fifo_a_symlink_a_device_or_a_directory(kind, tmp_path, request):
    """`--json` onto what is not a plain file: the CLI writes through or into it, or refuses a
    directory in one line with exit code 2, and leaves the target as it was."""
    reader = None
    if kind == "fifo":
        target = tmp_path / "pipe"
        os.mkfifo(target)
        reader = _fifo_reader(target)
    elif kind == "symlink":
        (tmp_path / "real.json").write_text("old")
        target = tmp_path / "link.json"
        target.symlink_to("real.json")
    elif kind == "device":
        target = request.getfixturevalue("char_device")
    else:
        target = tmp_path / "folder"
        target.mkdir()
    before = os.lstat(target)
    result = CliRunner().invoke(app, ["scenario", "--length-m", "300", "--json", str(target)])
    after = os.lstat(target)
    assert stat.S_IFMT(after.st_mode) == stat.S_IFMT(before.st_mode) and after.st_ino == before.st_ino
    assert "Traceback" not in result.output
    if kind == "directory":
        assert result.exit_code == 2
        assert f"error: cannot write {target} (--json): it is a directory" in result.output  # refused before
        assert [line for line in result.output.splitlines() if "error" in line] == \
            [f"error: cannot write {target} (--json): it is a directory; give a file name inside it, e.g. "
             f"{target / 'out.json'}"]
        assert list(target.iterdir()) == []
        return
    assert result.exit_code == 0, result.output
    if kind == "fifo":
        reader[0].join(timeout=10)
        assert json.loads(reader[1][0])["length_m"] == 300.0
    elif kind == "symlink":
        assert os.readlink(target) == "real.json"
        assert json.loads((tmp_path / "real.json").read_text())["length_m"] == 300.0


def test_a_plain_file_is_replaced_by_a_rename_never_written_over_in_place(tmp_path):
    # a reader that opened the old file before the write still reads the old content, and the name points at
    # a new inode: the new content was written beside it and renamed over it, so no reader ever sees half of it
    target = tmp_path / "result.json"
    target.write_text('{"old": 1}')
    before = target.stat().st_ino
    with open(target) as held:
        write_json(target, {"new": 2})
        assert held.read() == '{"old": 1}'
    assert target.stat().st_ino != before and json.loads(target.read_text()) == {"new": 2}
    assert [p.name for p in tmp_path.iterdir()] == ["result.json"]  # no spool left beside it
