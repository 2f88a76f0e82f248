"""scripts/inflight.sh: a store's unfinished cells carried to a fresh checkout, and nothing else."""

from __future__ import annotations

import subprocess
import tarfile
from pathlib import Path

SCRIPT = Path(__file__).resolve().parents[1] / "scripts" / "inflight.sh"


def _run(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(["bash", str(SCRIPT), *args], capture_output=True, text=True, timeout=60)


def _cell(store: Path, key: str, *, finished: bool, checkpoint: bool) -> None:
    run = store / "cells" / key / "run"
    (run / "checkpoints").mkdir(parents=True)
    (run / "config.json").write_text(f'{{"cell": "{key}"}}')
    (run / "metrics.jsonl").write_text(f'{{"iteration": 1, "cell": "{key}"}}\n')
    (run / "lock").write_text("12345")
    (run / "tb").mkdir()
    (run / "tb" / "events").write_text("tensorboard")
    (store / "cells" / key / "lock").write_text("12345")
    if checkpoint:
        (run / "checkpoints" / "latest.pt").write_bytes(key.encode() * 100)
    if finished:
        (store / "cells" / key / "result.json").write_text("{}")


def test_pack_takes_only_what_an_unfinished_cell_resumes_from_and_unpack_restores_it(tmp_path):
    old = tmp_path / "old"
    _cell(old, "aaaa", finished=False, checkpoint=True)  # in flight: packed
    _cell(old, "bbbb", finished=True, checkpoint=True)  # finished: its result is committed anyway
    _cell(old, "cccc", finished=False, checkpoint=False)  # not one iteration done: nothing to resume
    out = _run("pack", str(old))
    assert out.returncode == 0 and out.stdout.strip() == f"{old}/inflight.tar: 1 unfinished cells"
    with tarfile.open(old / "inflight.tar") as tar:
        assert sorted(tar.getnames()) == ["cells/aaaa/run/checkpoints/latest.pt", "cells/aaaa/run/config.json",
                                          "cells/aaaa/run/metrics.jsonl"]
    # a fresh checkout: the committed results and the tar, no run folders
    new = tmp_path / "new"
    (new / "cells" / "bbbb").mkdir(parents=True)
    (new / "cells" / "bbbb" / "result.json").write_text("{}")
    (new / "inflight.tar").write_bytes((old / "inflight.tar").read_bytes())
    out = _run("unpack", str(new))
    assert out.returncode == 0 and out.stdout.strip() == f"restored 1 unfinished cells into {new}"
    run = new / "cells" / "aaaa" / "run"
    assert (run / "checkpoints" / "latest.pt").read_bytes() == b"aaaa" * 100
    assert (run / "config.json").read_text() == '{"cell": "aaaa"}'
    assert sorted(p.relative_to(new).as_posix() for p in new.rglob("*") if p.is_file()) == [
        "cells/aaaa/run/checkpoints/latest.pt", "cells/aaaa/run/config.json", "cells/aaaa/run/metrics.jsonl",
        "cells/bbbb/result.json"]  # no lock, no TensorBoard, and the tar is gone


def test_unpack_never_overwrites_a_cell_that_went_on_and_bad_calls_are_refused(tmp_path):
    old = tmp_path / "old"
    _cell(old, "aaaa", finished=False, checkpoint=True)
    assert _run("pack", str(old)).returncode == 0
    new = tmp_path / "new"
    _cell(new, "aaaa", finished=False, checkpoint=True)  # this checkout trained further meanwhile
    (new / "cells" / "aaaa" / "run" / "checkpoints" / "latest.pt").write_bytes(b"newer")
    (new / "inflight.tar").write_bytes((old / "inflight.tar").read_bytes())
    out = _run("unpack", str(new))
    assert out.returncode == 0 and "restored 0 unfinished cells" in out.stdout
    assert (new / "cells" / "aaaa" / "run" / "checkpoints" / "latest.pt").read_bytes() == b"newer"
    assert _run("pack", str(tmp_path / "nowhere")).stderr.strip() == \
        f"error: {tmp_path / 'nowhere'} is not a results store (no cells/ folder)"
    bad = _run("push", str(old))
    assert bad.returncode == 2 and bad.stderr.strip() == "usage: scripts/inflight.sh pack|unpack STORE"
